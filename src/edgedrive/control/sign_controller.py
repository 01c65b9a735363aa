"""Sign-driven behaviour as a ROS-free state machine: detections and odometry to a Twist.

Per frame the caller calls :meth:`SignController.step` with

* ``detections``: the detector's result for a new frame, a list of
  :class:`~edgedrive.types.Detection` in the detector's image px (``[]``: a frame with no signs;
  None: no new frame since the last step), taken at ``detections_stamp`` (s, default ``now``);
* ``odom``: a new :class:`~edgedrive.types.Odometry` (world frame, m, rad) or None;
* ``base``: optionally, a line follower's command for this step;
* ``now``: the time in s (the clock of the stamps),

and gets back a :class:`~edgedrive.types.Twist` (m/s, rad/s; REP 103): the command it wants,
``cmd_vel_in`` for the safety stage. Without a base command it drives straight at the cruise
speed; with one it keeps the base command's arc and sets its speed (``base_speed_mode``), and
turns replace it while they run.

Sign selection: only detections with confidence >= ``min_confidence`` count; a class counts
once it has been detected in ``confirm_frames`` consecutive detector results; among the
confirmed classes the largest box (by area) wins, and nothing happens while it is latched.

What each action does (the table of ``configs/signs_turtlebot4_yolo.yaml``):

* ``speed``: the cruise speed becomes ``speed_mps`` as soon as the sign is seen (speed_10/20/30).
* ``slow``: the speed is capped at ``speed_mps`` from the sighting until the sign has been out of
  view for ``hold_after_lost_s`` (bump), then the cruise speed returns. A turn or stop sign
  seen meanwhile does not end it: the robot stays SLOW and acts on that sign once it is close.
* ``go``: the cruise speed returns to ``default_speed_mps`` and any slow cap ends (straight).
* ``turn``: the robot keeps driving towards the sign (APPROACH) until it is close, then rotates
  in place by ``angle_deg`` (left positive) on odometry feedback: the yaw change is accumulated
  step by step (wrapped to [-pi, pi), so odometry must come faster than half a turn per
  message), the rate slows linearly inside ``slow_zone_deg`` of the target down to
  ``min_angular_speed_radps``, and the turn ends within ``tolerance_deg`` (or, as a fault,
  after ``timeout_s``).
* ``stop``: APPROACH, then stand still for ``hold_s`` and resume cruising.

"Close" is decided by the proximity profile: ``box_width`` (box width >= ``close_width_px``) or
``pinhole`` (distance ~= fy * sign_height_m / box_height_px <= trigger distance), which carries
over to another camera by changing fy. While approaching, only the approached sign is tracked
(other signs wait until CRUISE), and any bump slow cap ends.

De-duplication: a sign class that was acted on is latched and ignored until no detection of
that class has been seen for ``rearm_after_s``. An APPROACH whose sign has not been seen for
``lost_timeout_s`` gives up and returns to CRUISE. Under the pinhole profile a sign that leaves
the image while nearly close (at the side, as the robot drifts past a sign beside the path) is
still acted on: from its last distance estimate, the odometry says when the robot has driven
the rest of the way to the trigger distance (a sign lost farther off than the robot drives in
``lost_timeout_s`` is given up as before).

Safety is a separate stage. Every command goes through the collision monitor
(:class:`~edgedrive.control.collision.CollisionMonitor`, ``cmd_vel_in -> cmd_vel``) after this
controller, in the simulator's loops as on the robot; this controller neither owns it nor has
a state for it. It is told the stage's verdict on its last command with
:meth:`SignController.safety_feedback` (``Verdict.stopped``; on the robot, the monitor's state
topic). When a moving command is stopped the controller is *held*: :meth:`step` proposes that
command again, the state machine does not advance and its state timer pauses (a turn does not
time out while an obstacle blocks it), until the stage lets the command through; then the
interrupted state goes on where it was. Being told the verdict is what the hold needs: the
controller cannot tell an obstacle from a slow robot by itself (docs/control.md).

Non-finite inputs, odometry older than ``odometry_timeout_s``, or no detector result for
``detections_timeout_s`` move it to SAFE_STOP (zero output) until the inputs are good again.
Rejected detections are counted in :attr:`SignController.stats`, never dropped silently.

Every state change is logged (``logging``) and appended to :attr:`SignController.transitions`;
every sign acted on is appended to :attr:`SignController.events`. Configuration:
:mod:`edgedrive.control.sign_config`. Robot-side: no torch, no simulator.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Integral

from edgedrive.compat import StrEnum
from edgedrive.control.sign_config import (
    SIGN_PROFILE_ALIASES,
    SIGN_PROFILES,
    BoxWidthProximity,
    GoAction,
    PinholeProximity,
    SignControllerConfig,
    SlowAction,
    SpeedAction,
    StopAction,
    TurnAction,
    load_sign_config,
)
from edgedrive.geometry import wrap_angle
from edgedrive.signs import NUM_SIGN_CLASSES, SIGN_CLASSES
from edgedrive.types import STOP, Detection, Odometry, Pose2D, Twist

log = logging.getLogger(__name__)

__all__ = [  # the configuration is re-exported: callers import it from here too
    "SIGN_PROFILES",
    "SIGN_PROFILE_ALIASES",
    "SignController",
    "SignControllerConfig",
    "SignEvent",
    "SignState",
    "Transition",
    "load_sign_config",
]

# ----------------------------------------------------------------------------- state machine


class SignState(StrEnum):
    CRUISE = "CRUISE"  # driving at the cruise speed
    SLOW = "SLOW"  # driving under a slow cap (bump)
    APPROACH = "APPROACH"  # driving towards a turn/stop sign until it is close
    TURNING = "TURNING"  # closed-loop rotation in place
    STOPPED_AT_SIGN = "STOPPED_AT_SIGN"  # standing at a stop sign for hold_s
    SAFE_STOP = "SAFE_STOP"  # stale or non-finite inputs


@dataclass(frozen=True, slots=True)
class Transition:
    """A state change: time in s, from and to states, and why."""

    time: float
    from_state: SignState
    to_state: SignState
    reason: str


@dataclass(frozen=True, slots=True)
class SignEvent:
    """A sign acted on: time in s, class name, action type and what it did."""

    time: float
    sign: str
    action: str
    detail: str


def _odom_finite(o: Odometry) -> bool:
    vals = (o.stamp, o.pose.x, o.pose.y, o.pose.yaw, o.linear_x, o.angular_z)
    return all(math.isfinite(v) for v in vals)


def _det_finite(d: Detection) -> bool:
    return all(math.isfinite(v) for v in (d.confidence, d.x1, d.y1, d.x2, d.y2))


class SignController:
    """The sign behaviour: detections and odometry in, a velocity command out (``cmd_vel_in``)."""

    def __init__(self, config: SignControllerConfig):
        self.config = config
        self._actions = tuple(config.actions[name] for name in SIGN_CLASSES)
        self.reset()

    def reset(self) -> None:
        """Back to CRUISE at the default speed, forgetting inputs, latches and history."""
        self._mode = SignState.CRUISE
        self._override: SignState | None = None
        self._held = False  # the safety stage stopped the last command: paused
        self._mode_since = 0.0
        self._paused_since = 0.0  # start of the current SAFE_STOP or safety hold
        self.cruise_speed = self.config.default_speed_mps
        self._slow_cap: float | None = None
        self._slow_class: int | None = None
        self._target: int | None = None
        # APPROACH: the target's last distance estimate (m) and the pose it was seen from.
        self._fix: tuple[float, Pose2D] | None = None
        self._turn_goal = 0.0
        self._turn_done = 0.0
        self._turn_prev_yaw = 0.0
        self._held_cmd = STOP
        self._last_cmd = STOP
        self._odom: Odometry | None = None
        self._dets: list[Detection] = []
        self._det_time: float | None = None
        self._last_seen: dict[int, float] = {}
        self._streak: Counter[int] = Counter()  # consecutive detector results with the class
        self._latched: set[int] = set()
        self.transitions: list[Transition] = []
        self.events: list[SignEvent] = []
        self.stats: Counter[str] = Counter()

    # -- public read-outs

    @property
    def state(self) -> SignState:
        return self._override or self._mode

    @property
    def held(self) -> bool:
        """The safety stage stopped this controller's command and it waits (see the module
        docstring): its state and timers are paused until the command is let through."""
        return self._held

    @property
    def target(self) -> str | None:
        """The sign being approached or turned for, if any."""
        return None if self._target is None else SIGN_CLASSES[self._target]

    @property
    def latched(self) -> frozenset[str]:
        return frozenset(SIGN_CLASSES[c] for c in self._latched)

    @property
    def turned_rad(self) -> float:
        """Yaw accumulated in the current (or last) turn, rad."""
        return self._turn_done

    def estimate_distance_m(self, det: Detection) -> float | None:
        """Pinhole distance to a sign (m), or None under the box_width profile."""
        p = self.config.proximity
        if not isinstance(p, PinholeProximity) or det.height <= 0:
            return None
        return p.fy_px * p.sign_height_m / det.height

    def _trigger_m(self, cls: int) -> float:
        """The pinhole profile's trigger distance for a class, m."""
        p = self.config.proximity
        assert isinstance(p, PinholeProximity)
        return getattr(self._actions[cls], "trigger_distance_m", None) or p.trigger_distance_m

    def is_close(self, det: Detection) -> bool:
        """Whether the sign is close enough for its turn/stop to start."""
        p = self.config.proximity
        if isinstance(p, BoxWidthProximity):
            limit = getattr(self._actions[det.class_id], "close_width_px", None)
            return det.width >= (limit or p.close_width_px)
        dist = self.estimate_distance_m(det)
        return dist is not None and dist <= self._trigger_m(det.class_id)

    def _left_to_go_m(self) -> float | None:
        """APPROACH with the target out of view: its distance now (m), dead-reckoned from the
        last estimate along the heading it was seen from; None without an estimate."""
        if self._fix is None or self._odom is None:
            return None
        dist, seen_from = self._fix
        dx, dy = self._odom.pose.x - seen_from.x, self._odom.pose.y - seen_from.y
        return dist - (dx * math.cos(seen_from.yaw) + dy * math.sin(seen_from.yaw))

    # -- transitions

    def _set(self, now: float, new: SignState, reason: str) -> None:
        old = self.state
        if new == SignState.SAFE_STOP:
            if self._override is None and not self._held:
                self._paused_since = now
            self._override = new
            self._held = False  # a safe stop replaces a safety hold (its output is STOP)
        else:
            if self._override is not None:
                # Time spent stopped does not count towards the interrupted state's timers.
                self._mode_since += now - self._paused_since
                self._override = None
            if new != self._mode:
                self._mode = new
                self._mode_since = now
        if new != old:
            self.transitions.append(Transition(now, old, new, reason))
            log.info("t=%.3f s: %s -> %s (%s)", now, old.value, new.value, reason)

    def _event(self, now: float, cls: int, detail: str) -> None:
        name = SIGN_CLASSES[cls]
        ev = SignEvent(now, name, self._actions[cls].type, detail)
        self.events.append(ev)
        log.info("t=%.3f s: sign %s: %s", now, name, detail)

    # -- inputs

    def _ingest(
        self,
        now: float,
        detections: Sequence[Detection] | None,
        odom: Odometry | None,
        base: Twist | None,
        detections_stamp: float | None,
    ) -> str | None:
        """Take this tick's inputs; return a fault reason, or None if all is well."""
        fault = None
        if odom is not None:
            if not _odom_finite(odom):
                self.stats["odometry_nonfinite"] += 1
                fault = "non-finite odometry"
            elif self._odom is None or odom.stamp >= self._odom.stamp:
                if self._odom is not None and self._mode == SignState.TURNING:
                    self._turn_done += wrap_angle(odom.pose.yaw - self._turn_prev_yaw)
                self._turn_prev_yaw = odom.pose.yaw
                self._odom = odom
            else:
                self.stats["odometry_out_of_order"] += 1
        if detections is not None:
            stamp = now if detections_stamp is None else detections_stamp
            if not math.isfinite(stamp):
                self.stats["detections_nonfinite_stamp"] += 1
                fault = "non-finite detections stamp"
            elif any(not _det_finite(d) for d in detections):
                self.stats["detections_nonfinite"] += 1
                fault = "non-finite detection"
            else:
                self._dets = self._accept(detections, stamp)
                self._det_time = stamp
                seen = {d.class_id for d in self._dets}
                self._streak = Counter({c: self._streak[c] + 1 for c in seen})
        if base is not None and not base.is_finite():
            self.stats["base_nonfinite"] += 1
            fault = "non-finite base command"
        if fault:
            return fault
        if self._odom is None:
            return "no odometry yet"
        if now - self._odom.stamp > self.config.odometry_timeout_s:
            self.stats["odometry_stale"] += 1
            return f"odometry {now - self._odom.stamp:.3f} s old"
        if self._det_time is None:
            return "no detector result yet"
        if now - self._det_time > self.config.detections_timeout_s:
            self.stats["detections_stale"] += 1
            return f"detections {now - self._det_time:.3f} s old"
        return None

    def _accept(self, detections: Sequence[Detection], stamp: float) -> list[Detection]:
        out = []
        for d in detections:
            self.stats["detections_seen"] += 1
            if not isinstance(d.class_id, Integral) or not 0 <= d.class_id < NUM_SIGN_CLASSES:
                self.stats["rejected_class_id"] += 1
            elif d.label and d.label != SIGN_CLASSES[d.class_id]:
                self.stats["rejected_label_mismatch"] += 1
            elif d.width <= 0 or d.height <= 0:
                self.stats["rejected_degenerate_box"] += 1
            elif d.confidence < self.config.min_confidence:
                self.stats["rejected_low_confidence"] += 1
            else:
                out.append(d)
                self._last_seen[d.class_id] = stamp
        self.stats["detections_accepted"] += len(out)
        return out

    # -- behaviour

    def _rearm(self, now: float) -> None:
        for c in list(self._latched):
            if now - self._last_seen.get(c, -math.inf) >= self.config.rearm_after_s:
                self._latched.discard(c)
                log.debug("t=%.3f s: sign %s re-armed", now, SIGN_CLASSES[c])

    def _select(self) -> Detection | None:
        need = self.config.confirm_frames
        cands = [d for d in self._dets if self._streak[d.class_id] >= need]
        if not cands:
            return None
        # The largest box wins, latched or not: while the nearest sign is one
        # already acted on, a farther one waits, so that it cannot undo the nearer one's action
        # a tick later (a straight sign behind a speed sign resetting the speed).
        best = max(cands, key=lambda d: d.area)
        return None if best.class_id in self._latched else best

    def _drive(self, speed: float, base: Twist | None) -> Twist:
        if base is None:
            return Twist(speed, 0.0)
        if base.linear_x <= 1e-6:
            # The line follower is stopped, reversing or rotating in place: its call.
            return base
        if self.config.base_speed_mode == "scale":
            k = speed / self.config.default_speed_mps if self.config.default_speed_mps else 0.0
        else:
            k = speed / base.linear_x
        return Twist(base.linear_x * k, base.angular_z * k)

    def _turn_cmd(self) -> Twist:
        t = self.config.turn
        rem = self._turn_goal - self._turn_done
        slow = math.radians(t.slow_zone_deg)
        rate = t.angular_speed_radps
        if slow > 0 and abs(rem) < slow:
            rate = max(t.min_angular_speed_radps, rate * abs(rem) / slow)
        return Twist(0.0, math.copysign(rate, rem))

    def _how_close(self, det: Detection) -> str:
        dist = self.estimate_distance_m(det)
        return f"width {det.width:.0f} px" if dist is None else f"distance {dist:.2f} m"

    def _start_close_action(self, now: float, cls: int, how: str) -> None:
        a = self._actions[cls]
        self._latched.add(cls)
        self._fix = None
        if isinstance(a, TurnAction):
            self._turn_goal = math.radians(a.angle_deg)
            self._turn_done = 0.0
            assert self._odom is not None  # _ingest guarantees fresh odometry
            self._turn_prev_yaw = self._odom.pose.yaw
            self._event(now, cls, f"turn {a.angle_deg:+.0f} deg ({how})")
            self._set(now, SignState.TURNING, f"{SIGN_CLASSES[cls]} close ({how})")
        else:
            self._event(now, cls, f"stop for {a.hold_s:.1f} s ({how})")
            self._set(now, SignState.STOPPED_AT_SIGN, f"{SIGN_CLASSES[cls]} close ({how})")

    def _step(self, now: float, base: Twist | None) -> Twist:
        cfg = self.config
        self._rearm(now)
        mode = self._mode

        if mode == SignState.SLOW:
            assert self._slow_class is not None
            lost = now - self._last_seen.get(self._slow_class, -math.inf)
            slow = self._actions[self._slow_class]
            assert isinstance(slow, SlowAction)
            if lost >= slow.hold_after_lost_s:
                self._slow_cap = None
                self._set(now, SignState.CRUISE, f"{SIGN_CLASSES[self._slow_class]} passed")

        if self._mode in (SignState.CRUISE, SignState.SLOW):
            det = self._select()
            if det is not None:
                cls, a = det.class_id, self._actions[det.class_id]
                name = SIGN_CLASSES[cls]
                if isinstance(a, SpeedAction):
                    self._latched.add(cls)
                    self.cruise_speed = a.speed_mps
                    self._event(now, cls, f"cruise speed {a.speed_mps:.2f} m/s")
                elif isinstance(a, GoAction):
                    self._latched.add(cls)
                    self.cruise_speed = cfg.default_speed_mps
                    self._slow_cap = None
                    self._event(now, cls, f"go at {cfg.default_speed_mps:.2f} m/s")
                    self._set(now, SignState.CRUISE, f"{name} seen")
                elif isinstance(a, SlowAction):
                    self._latched.add(cls)
                    self._slow_cap, self._slow_class = a.speed_mps, cls
                    self._event(now, cls, f"slow to {a.speed_mps:.2f} m/s")
                    self._set(now, SignState.SLOW, f"{name} seen")
                elif self._mode == SignState.SLOW:
                    # Slowed for a bump: a turn or stop sign ahead does not end the slow speed
                    # (an early sighting would speed the robot over the bump). Act when close.
                    if self.is_close(det):
                        self._target = cls
                        self._slow_cap = None
                        self._start_close_action(now, cls, self._how_close(det))
                else:
                    self._target, self._fix = cls, None
                    self._slow_cap = None
                    self._set(now, SignState.APPROACH, f"{name} seen")

        if self._mode == SignState.APPROACH:
            tgt = self._target
            assert tgt is not None
            seen = [d for d in self._dets if d.class_id == tgt]
            if seen:
                det = max(seen, key=lambda d: d.area)
                if self.is_close(det):
                    self._start_close_action(now, det.class_id, self._how_close(det))
                elif (dist := self.estimate_distance_m(det)) is not None:
                    assert self._odom is not None  # _ingest guarantees fresh odometry
                    self._fix = (dist, self._odom.pose)
            elif (left := self._left_to_go_m()) is not None and left <= self._trigger_m(tgt):
                self._start_close_action(
                    now, tgt, f"distance {left:.2f} m by odometry, out of view"
                )
            elif now - self._last_seen.get(tgt, -math.inf) > cfg.lost_timeout_s:
                self._set(now, SignState.CRUISE, f"{SIGN_CLASSES[tgt]} lost")
                self._target, self._fix = None, None

        if self._mode == SignState.TURNING:
            rem = self._turn_goal - self._turn_done
            if abs(rem) <= math.radians(cfg.turn.tolerance_deg):
                self._set(
                    now, SignState.CRUISE, f"turn done at {math.degrees(self._turn_done):.1f} deg"
                )
                self._target = None
            elif now - self._mode_since > cfg.turn.timeout_s:
                log.warning("turn timed out after %.1f s", now - self._mode_since)
                self.stats["turn_timeouts"] += 1
                self._set(
                    now,
                    SignState.CRUISE,
                    f"turn timed out at {math.degrees(self._turn_done):.1f} deg",
                )
                self._target = None

        if self._mode == SignState.STOPPED_AT_SIGN:
            assert self._target is not None
            a = self._actions[self._target]
            assert isinstance(a, StopAction)
            if now - self._mode_since >= a.hold_s:
                self._set(now, SignState.CRUISE, f"held {a.hold_s:.1f} s at stop")
                self._target = None

        if self._mode == SignState.TURNING:
            return self._turn_cmd()
        if self._mode == SignState.STOPPED_AT_SIGN:
            return STOP
        speed = self.cruise_speed
        if self._mode == SignState.SLOW and self._slow_cap is not None:
            speed = min(speed, self._slow_cap)
        return self._drive(speed, base)

    # -- the step

    def step(
        self,
        detections: Sequence[Detection] | None = None,
        odom: Odometry | None = None,
        base: Twist | None = None,
        *,
        now: float,
        detections_stamp: float | None = None,
    ) -> Twist:
        """One control step at time ``now`` (s); returns the command for the safety stage.

        ``detections`` is the detector's result for a new frame (``[]``: a frame with no
        signs; None: no new frame since the last step) taken at ``detections_stamp`` (s,
        default ``now``). ``odom`` is a new odometry message or None. ``base`` is the line
        follower's command for this step, or None to drive straight.
        """
        cmd = self._step_once(now, detections, odom, base, detections_stamp)
        self._last_cmd = cmd
        return cmd

    def safety_feedback(self, stopped: bool, now: float) -> None:
        """The safety stage's verdict on the command :meth:`step` returned last, at ``now`` (s).

        ``stopped``: it let none of the command through (``Verdict.stopped``). A moving command
        stopped starts a hold; while held, :meth:`step` proposes that command again and the
        state machine waits; the first one let through ends the hold.
        """
        if self._held:
            if not stopped:
                # Time spent held does not count towards the interrupted state's timers.
                self._mode_since += now - self._paused_since
                self._held = False
                log.info("t=%.3f s: released by the safety stage", now)
        elif stopped and self._override is None and self._last_cmd != STOP:
            self._held = True
            self._held_cmd = self._last_cmd
            self._paused_since = now
            log.info("t=%.3f s: held by the safety stage in %s", now, self._mode.value)

    def _step_once(
        self,
        now: float,
        detections: Sequence[Detection] | None,
        odom: Odometry | None,
        base: Twist | None,
        detections_stamp: float | None,
    ) -> Twist:
        if not math.isfinite(now):
            self.stats["time_nonfinite"] += 1
            return STOP
        fault = self._ingest(now, detections, odom, base, detections_stamp)
        if fault is not None:
            self.stats["safe_stop_ticks"] += 1
            self._set(now, SignState.SAFE_STOP, fault)
            return STOP
        if self._override == SignState.SAFE_STOP:
            self._set(now, self._mode, "inputs valid again")
        if self._held:
            return self._held_cmd
        return self._step(now, base)
