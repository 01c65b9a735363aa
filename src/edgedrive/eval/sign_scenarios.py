"""Closed-loop sign scenarios (seed 002): simulator + detector + collision monitor + sign controller.

One *scenario* is a world, a start pose, what the robot is expected to do and how long to
drive. Every simulated step the runner

1. feeds a new lidar scan (when one is due) to the :class:`~edgedrive.control.collision.
   CollisionMonitor` — unless the scenario makes the scan go stale at ``stale_scan_after_s``;
2. runs the detector on the camera frame every ``detect_every`` frames: the :class:`OracleDetector`
   (ground-truth labels as detections, confidence 1.0, for fast tests independent of a trained
   model) or anything with ``detect(bgr) -> list[Detection]`` such as
   :class:`~edgedrive.perception.detector.OnnxSignDetector`;
3. ticks the :class:`~edgedrive.control.collision.SignController` with the detections and the
   odometry (no base command: the seed drives straight and reacts to signs) and sends its Twist.

The simulator's lidar is mounted as the collision profile says (the seed's profile: yaw -90 deg),
so the monitor's angle arithmetic is exercised, never a beam index.

Scoring (:class:`ScenarioResult`): checkpoints passed in order (within ``checkpoint_radius_m``),
course completed (all of them), collisions and minimum clearance (simulator ground truth), the
controller's sign events compared with the expected signs in order (correct, wrong, missed), and
per-action checks measured on the ground truth:

* ``turn``: the yaw change over the TURNING state, from the simulator's pose, within
  ``turn_tolerance_deg`` of the sign's angle;
* ``speed``: the commanded speed until the next sign event equals the sign's speed, and the
  measured ground speed, once settled (1.5-2.5 s after the sign, cut at the next sign event,
  in CRUISE or APPROACH), is within 0.02 m/s of it (capped at the robot's top speed; the
  TurtleBot 4 tops out at 0.306 m/s, below speed_30's 0.35); when the next sign comes before
  the speed settles, only the command is checked, and the check says so;
* ``slow`` (bump): the ground speed while slowed is the bump speed;
* ``stop``: the robot stands still for the hold time within ``stop_near_m`` of the sign's post,
  then drives on;
* ``go`` (straight): no turn, and the robot drives past the sign.

Robot-side code only (no torch).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from edgedrive.control.collision import CollisionMonitor, Verdict, load_collision_config
from edgedrive.control.sign_controller import (
    SignController,
    SignState,
    load_sign_config,
)
from edgedrive.data.sign_data import DETECTABLE_MIN_HEIGHT_PX, in_label_view
from edgedrive.signs import SIGN_CLASSES
from edgedrive.sim.lidar import LidarSpec
from edgedrive.sim.objects import SignTruth
from edgedrive.sim.world import (
    BoxObstacleSpec,
    FloorSpec,
    LineSpec,
    MotionSpec,
    SignSpec,
    WorldSpec,
    load_world,
)
from edgedrive.types import Detection, Twist

ROBOT = "turtlebot4"
CAMERA = "turtlebot4_yolo"
COURSE_WORLD = "signs_route"
SIGN_LATERAL_M = -0.3  # signs stand 0.3 m to the right of the robot's path
SPEED_TOL_MPS = 0.02
SPEED_SETTLE_S = 1.5  # s after a speed sign before its ground speed is measured
OBSTACLE_HOLD = "OBSTACLE_HOLD"  # the pipeline's state while the safety stage holds the robot
_DRIVING = (SignState.CRUISE.value, SignState.SLOW.value, OBSTACLE_HOLD)


class PipelineLog:
    """The state and transitions of the whole robot: the sign controller's, plus
    ``OBSTACLE_HOLD`` while the safety stage holds it (the controller is then paused in the
    state it was in). Call :meth:`record` once per step, after the controller was told the
    verdict; transitions are dicts (``time`` s, ``from``, ``to``, ``reason``)."""

    def __init__(self, ctrl: SignController):
        self.ctrl = ctrl
        self.transitions: list[dict[str, Any]] = []
        self._seen = 0
        self._held = False

    @property
    def state(self) -> str:
        return OBSTACLE_HOLD if self._held else self.ctrl.state.value

    def record(self, now: float, verdict: Verdict) -> None:
        """Log this step's changes; ``verdict`` is the safety stage's for this step's command."""
        for x in self.ctrl.transitions[self._seen :]:
            # Only a safe stop can happen while held (the state machine waits); it ends the hold.
            src = OBSTACLE_HOLD if self._held else x.from_state.value
            self.transitions.append(
                {"time": x.time, "from": src, "to": x.to_state.value, "reason": x.reason}
            )
            self._held = False
        self._seen = len(self.ctrl.transitions)
        mode = self.ctrl.state.value
        if self.ctrl.held and not self._held:
            reason = verdict.reason or verdict.action
            self.transitions.append(
                {"time": now, "from": mode, "to": OBSTACLE_HOLD, "reason": reason}
            )
        elif self._held and not self.ctrl.held:
            self.transitions.append(
                {"time": now, "from": OBSTACLE_HOLD, "to": mode, "reason": "obstacle cleared"}
            )
        self._held = self.ctrl.held


class Detector(Protocol):
    def detect(self, bgr: np.ndarray) -> list[Detection]: ...


class OracleDetector:
    """Ground-truth sign labels as detections (confidence 1.0), for tests without a model.

    Takes the simulator's :class:`SignTruth` list; keeps the signs in label view
    (:func:`~edgedrive.data.sign_data.in_label_view`) with a box at least ``min_height_px``
    tall (default :data:`~edgedrive.data.sign_data.DETECTABLE_MIN_HEIGHT_PX`).
    """

    def __init__(self, min_height_px: float = DETECTABLE_MIN_HEIGHT_PX):
        self.min_height_px = min_height_px

    def from_truth(self, signs: Sequence[SignTruth]) -> list[Detection]:
        out = []
        for t in signs:
            if in_label_view(t, self.min_height_px):
                x1, y1, x2, y2 = t.box_xyxy
                out.append(Detection(t.class_id, 1.0, x1, y1, x2, y2, SIGN_CLASSES[t.class_id]))
        return out


# ----------------------------------------------------------------------------- scenarios


@dataclass
class Scenario:
    """A world, a start pose (x, y m; yaw rad) and what should happen."""

    name: str
    world: WorldSpec
    start: tuple[float, float, float]
    duration_s: float
    expected_signs: list[str] = field(default_factory=list)  # in the order they should act
    checkpoints: list[tuple[float, float]] = field(default_factory=list)
    checkpoint_radius_m: float = 0.3
    stale_scan_after_s: float | None = None
    expect_obstacle_stop: bool = False
    # Stop early once every checkpoint is passed, every expected sign acted on and the robot has
    # been driving on (not approaching, turning or stopped at a sign) for this long (s).
    end_after_done_s: float | None = None
    condition: str = "nominal"
    description: str = ""


def _straight_world(name: str, signs: list[SignSpec], obstacles: list | None = None) -> WorldSpec:
    """A 5 x 3.4 m grey floor with a tape line along x (y = 0), arena walls."""
    return WorldSpec(
        name=name,
        floor=FloorSpec(size=(5.0, 3.4), texture="noise", color=(172, 172, 168)),  # type: ignore[arg-type]
        line=LineSpec(waypoints=[(-2.4, 0.0), (2.4, 0.0)], closed=False),
        signs=signs,
        obstacles=obstacles or [],
    )


def _sign_at(cls: str, x: float, y: float = SIGN_LATERAL_M, facing_deg: float = 180.0) -> SignSpec:
    return SignSpec(class_name=cls, x=x, y=y, yaw_deg=facing_deg)  # type: ignore[arg-type]


_SIGN_X = 0.0
_START = (-1.5, 0.0, 0.0)


def sign_scenario(cls: str) -> Scenario:
    """One sign of class ``cls`` on a straight, 0.3 m right of the path, 1.5 m ahead."""
    if cls not in SIGN_CLASSES:
        raise ValueError(f"unknown sign class {cls!r}; expected one of {list(SIGN_CLASSES)}")
    world = _straight_world(f"sign_{cls}", [_sign_at(cls, _SIGN_X)])
    duration = {"bump": 34.0, "stop": 14.0}.get(cls, 16.0)
    return Scenario(
        f"sign_{cls}",
        world,
        _START,
        duration,
        expected_signs=[cls],
        description=f"{cls} sign 1.5 m ahead, 0.3 m right of the path",
    )


def obstacle_scenario(leave_at_s: float = 10.0) -> Scenario:
    """A box on the path 1.3 m ahead that slides out of the way at ``leave_at_s``."""
    box = BoxObstacleSpec(
        type="box",
        center=(-0.2, 0.0),
        size=(0.14, 0.14, 0.15),
        motion=MotionSpec(waypoints=[(-0.2, 1.0)], speed=0.4, mode="once", start_time=leave_at_s),
    )
    world = _straight_world("static_obstacle", [], [box])
    return Scenario(
        "static_obstacle",
        world,
        _START,
        leave_at_s + 8.0,
        checkpoints=[(1.0, 0.0)],
        expect_obstacle_stop=True,
        description=f"box on the path 1.3 m ahead; it moves away at t = {leave_at_s:.0f} s",
    )


def crossing_scenario() -> Scenario:
    """A box crossing the path ahead once (right to left) at 0.15 m/s."""
    box = BoxObstacleSpec(
        type="box",
        center=(-0.2, -1.0),
        size=(0.12, 0.12, 0.15),
        color=(200, 60, 50),
        motion=MotionSpec(waypoints=[(-0.2, 1.2)], speed=0.15, mode="once"),
    )
    world = _straight_world("crossing_obstacle", [], [box])
    return Scenario(
        "crossing_obstacle",
        world,
        _START,
        20.0,
        checkpoints=[(0.5, 0.0), (1.5, 0.0)],
        description="a box crosses the path 1.3 m ahead at 0.15 m/s",
    )


def stale_scan_scenario(stale_after_s: float = 3.0) -> Scenario:
    """Scans stop reaching the monitor at ``stale_after_s``: the robot must stop."""
    world = _straight_world("stale_scan", [])
    return Scenario(
        "stale_scan",
        world,
        _START,
        stale_after_s + 4.0,
        stale_scan_after_s=stale_after_s,
        description=f"no scans reach the collision monitor after t = {stale_after_s:.0f} s",
    )


# Checkpoints of the built-in course (sim/worlds/signs_route.yaml), in driving order.
COURSE_START = (-2.8, -2.2, 0.0)
COURSE_SIGNS = [
    "speed_30",
    "left_turn",
    "bump",
    "right_turn",
    "speed_10",
    "straight",
    "left_turn",
    "stop",
]
COURSE_CHECKPOINTS = [
    (-1.6, -2.2),
    (-0.4, -2.2),
    (-0.4, -0.9),
    (-0.4, 0.5),
    (1.1, 0.5),
    (2.6, 0.5),
    (2.6, 1.7),
]


def course_scenario(world: str | WorldSpec = COURSE_WORLD) -> Scenario:
    """The sign course: four straights, three turns, speed, bump and straight signs, a stop."""
    w = load_world(world) if isinstance(world, str) else world
    return Scenario(
        "sign_course",
        w,
        COURSE_START,
        150.0,
        expected_signs=list(COURSE_SIGNS),
        checkpoints=list(COURSE_CHECKPOINTS),
        end_after_done_s=1.5,
        description="east, left, north, right, east, left, north to a stop sign",
    )


def all_scenarios() -> list[Scenario]:
    """Every scenario the demo drives: one per sign class, the obstacles, stale scan, course."""
    return [
        *(sign_scenario(c) for c in SIGN_CLASSES),
        obstacle_scenario(),
        crossing_scenario(),
        stale_scan_scenario(),
        course_scenario(),
    ]


# ----------------------------------------------------------------------------- results


@dataclass
class Check:
    """One measured check: what was expected, what was measured, and whether it holds."""

    name: str
    ok: bool
    expected: str
    measured: str


@dataclass
class ScenarioResult:
    """One scenario's figures. Lengths in m, times in s (simulated unless ``wall_s``)."""

    name: str
    detector: str
    passed: bool
    completed: bool
    checkpoints_passed: int
    checkpoints_total: int
    collisions: int
    min_clearance_m: float
    actions_correct: int
    actions_wrong: int
    actions_missed: int
    time_s: float
    wall_s: float
    events: list[dict[str, Any]]
    transitions: list[dict[str, Any]]
    checks: list[Check]
    detector_stats: dict[str, int]
    stuck: bool = False  # ended early: the robot stood still for stuck_timeout_s
    trace: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    snapshot: np.ndarray | None = field(default=None, repr=False)  # a frame with detections

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("trace")
        d.pop("snapshot")
        d["min_clearance_m"] = (
            None if not math.isfinite(self.min_clearance_m) else round(self.min_clearance_m, 3)
        )
        return d


def _match_events(expected: Sequence[str], acted: Sequence[str]) -> tuple[int, int, int]:
    """(correct, wrong, missed): expected signs acted on in order; other events are wrong."""
    i = correct = wrong = 0
    for a in acted:
        if i < len(expected) and a == expected[i]:
            correct += 1
            i += 1
        elif a in expected[i:]:
            # An expected sign acted on early: the ones skipped are missed, this one counts.
            j = expected.index(a, i)
            correct += 1
            i = j + 1
        else:
            wrong += 1
    return correct, wrong, len(expected) - correct


def draw_detections(bgr: np.ndarray, dets: Sequence[Detection]) -> np.ndarray:
    """A copy of the frame with boxes and class names drawn (for reports)."""
    img = bgr.copy()
    for d in dets:
        p1, p2 = (int(d.x1), int(d.y1)), (int(math.ceil(d.x2)) - 1, int(math.ceil(d.y2)) - 1)
        cv2.rectangle(img, p1, p2, (0, 255, 0), 1)
        txt = f"{d.label or SIGN_CLASSES[d.class_id]} {d.confidence:.2f}"
        cv2.putText(
            img, txt, (p1[0], max(p1[1] - 3, 9)), cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 255, 0), 1
        )
    return img


# ----------------------------------------------------------------------------- runner


def run_scenario(
    sc: Scenario,
    detector: Detector | None = None,
    sign_profile: str | Path = "camera",
    collision_profile: str | Path = "front_sector",
    detect_every: int = 1,
    seed: int = 0,
    render: bool | None = None,
    turn_tolerance_deg: float = 5.0,
    stop_near_m: float = 0.8,
    stuck_timeout_s: float = 20.0,
) -> ScenarioResult:
    """Drive ``sc`` in closed loop and score it (see the module docstring).

    ``detector`` None uses the :class:`OracleDetector`. ``render`` defaults to True only when
    a real detector needs the pixels (the oracle reads the sign ground truth). A run ends early
    when the robot has not moved 1 cm for ``stuck_timeout_s`` (e.g. held for good by a sign
    post in front of it); the result says so in ``stuck``.
    """
    from edgedrive.sim.simulator import Simulator

    oracle = OracleDetector() if detector is None else None
    render = detector is not None if render is None else render
    ccfg = load_collision_config(collision_profile)
    monitor = CollisionMonitor(ccfg)
    scfg = load_sign_config(sign_profile)
    ctrl = SignController(scfg)
    log = PipelineLog(ctrl)
    m = ccfg.lidar
    lidar = LidarSpec(x_m=m.x_m, y_m=m.y_m, yaw_deg=m.yaw_deg)
    sim = Simulator(
        sc.world, robot=ROBOT, camera=CAMERA, lidar=lidar, condition=sc.condition, seed=seed,
        render=render,
    )  # fmt: skip
    obs = sim.reset(pose=sc.start)
    n = int(round(sc.duration_s / sim.dt))
    t_l, xs, ys, yaws, cmd_v, states = [], [], [], [], [], []
    cp = 0
    done_since: float | None = None
    min_clear = math.inf
    snapshot = None
    best_snap = -1.0
    det_frames = 0
    stuck = False
    anchor, anchor_t = (sc.start[0], sc.start[1]), 0.0
    wall0 = time.perf_counter()
    for k in range(n + 1):
        t = obs.stamp
        if obs.scan is not None and (sc.stale_scan_after_s is None or t < sc.stale_scan_after_s):
            monitor.update_scan(obs.scan)
        dets = None
        if k % detect_every == 0:
            if oracle is not None:
                dets = oracle.from_truth(obs.signs)
            else:
                assert obs.image is not None
                dets = detector.detect(obs.image.data)  # type: ignore[union-attr]
            det_frames += 1
            if obs.image is not None and dets:
                big = max(d.area for d in dets)
                if big > best_snap and big < 3000:
                    best_snap, snapshot = big, draw_detections(obs.image.data, dets)
        # The safety stage after the controller, as on the robot: cmd_vel_in -> cmd_vel.
        cmd_in = ctrl.step(dets, obs.odom, now=t)
        verdict = monitor.step(cmd_in, t)
        ctrl.safety_feedback(verdict.stopped, t)
        log.record(t, verdict)
        cmd = verdict.cmd
        p = obs.truth.pose
        t_l.append(t)
        xs.append(p.x)
        ys.append(p.y)
        yaws.append(p.yaw)
        cmd_v.append(cmd.linear_x)
        states.append(log.state)
        min_clear = min(min_clear, obs.truth.clearance_m)
        if cp < len(sc.checkpoints):
            cx, cy = sc.checkpoints[cp]
            if math.hypot(p.x - cx, p.y - cy) <= sc.checkpoint_radius_m:
                cp += 1
        if math.hypot(p.x - anchor[0], p.y - anchor[1]) > 0.01:
            anchor, anchor_t = (p.x, p.y), t
        elif t - anchor_t >= stuck_timeout_s:
            stuck = True
            break
        if sc.end_after_done_s is not None:
            # Done once driving on after the last action; a sign post the robot then stops
            # for (OBSTACLE_HOLD) comes after the course.
            done = (
                cp == len(sc.checkpoints)
                and len(ctrl.events) >= len(sc.expected_signs)
                and log.state in _DRIVING
            )
            done_since = (done_since if done_since is not None else t) if done else None
            if done_since is not None and t - done_since >= sc.end_after_done_s:
                break
        if k < n:
            obs = sim.step(cmd if isinstance(cmd, Twist) else Twist())
    wall = time.perf_counter() - wall0
    tr = {
        "t": np.array(t_l),
        "x": np.array(xs),
        "y": np.array(ys),
        "yaw": np.unwrap(np.array(yaws)),
        "cmd_v": np.array(cmd_v),
        "state": np.array(states),
    }
    dt = sim.dt
    tr["v"] = np.concatenate([[0.0], np.hypot(np.diff(tr["x"]), np.diff(tr["y"])) / dt])
    acted = [e.sign for e in ctrl.events]
    correct, wrong, missed = _match_events(sc.expected_signs, acted)
    checks = _checks(sc, sim, ctrl, tr, turn_tolerance_deg, stop_near_m)
    completed = cp == len(sc.checkpoints)
    collisions = int(obs.truth.collisions)
    passed = (
        completed and collisions == 0 and wrong == 0 and missed == 0 and all(c.ok for c in checks)
    )
    return ScenarioResult(
        name=sc.name,
        detector="oracle" if oracle is not None else type(detector).__name__,
        passed=passed,
        completed=completed,
        checkpoints_passed=cp,
        checkpoints_total=len(sc.checkpoints),
        collisions=collisions,
        min_clearance_m=float(min_clear),
        actions_correct=correct,
        actions_wrong=wrong,
        actions_missed=missed,
        time_s=round(float(tr["t"][-1]), 2),
        wall_s=round(wall, 2),
        events=[asdict(e) for e in ctrl.events],
        transitions=log.transitions,
        checks=checks,
        detector_stats={**dict(ctrl.stats), "frames_detected": det_frames},
        stuck=stuck,
        trace=tr,
        snapshot=snapshot,
    )


def _windows(states: np.ndarray, name: str) -> list[tuple[int, int]]:
    """Index ranges [i, j) where ``states == name``."""
    on = np.concatenate([[False], states == name, [False]])
    edges = np.flatnonzero(np.diff(on.astype(np.int8)))
    return list(zip(edges[::2], edges[1::2], strict=True))


def _after(tr: dict[str, np.ndarray], t0: float) -> int:
    return int(np.searchsorted(tr["t"], t0))


def _checks(sc, sim, ctrl, tr, turn_tol_deg: float, stop_near_m: float) -> list[Check]:
    cfg = ctrl.config
    v_max = float(sim.robot_spec.max_wheel_speed)
    checks: list[Check] = []
    states = tr["state"]
    turns = _windows(states, SignState.TURNING.value)
    stops = _windows(states, SignState.STOPPED_AT_SIGN.value)
    for ev in ctrl.events:
        a = cfg.actions[ev.sign]
        i0 = _after(tr, ev.time)
        if a.type == "turn":
            w = next(((i, j) for i, j in turns if i >= i0 - 1), None)
            if w is None:
                checks.append(Check(f"{ev.sign} turn", False, f"{a.angle_deg:+.0f} deg", "none"))
                continue
            i, j = w
            dyaw = math.degrees(tr["yaw"][min(j, len(tr["yaw"]) - 1)] - tr["yaw"][max(i - 1, 0)])
            ok = abs(dyaw - a.angle_deg) <= turn_tol_deg
            checks.append(
                Check(
                    f"{ev.sign} turn",
                    ok,
                    f"{a.angle_deg:+.0f} +- {turn_tol_deg:.0f} deg",
                    f"{dyaw:+.1f} deg",
                )
            )
        elif a.type == "speed":
            target = min(a.speed_mps, v_max)
            # The command right after the sign, until the next sign event.
            t_next = next((e.time for e in ctrl.events if e.time > ev.time), math.inf)
            k0, k1 = _after(tr, ev.time + 0.05), _after(tr, t_next)
            c = float(np.max(tr["cmd_v"][k0:k1])) if k1 > k0 else float("nan")
            # Ground speed once settled: 1.5 s after the sign, over 1 s, cut at the next sign
            # event; APPROACH (towards a turn or stop sign) drives at the cruise speed too.
            j0, j1 = _after(tr, ev.time + SPEED_SETTLE_S), _after(tr, min(ev.time + 2.5, t_next))
            seg = slice(j0, max(j1, j0))
            cruise = np.isin(states[seg], [SignState.CRUISE.value, SignState.APPROACH.value])
            cmd_ok = abs(c - a.speed_mps) < 1e-6
            if cruise.any():
                v = float(np.mean(tr["v"][seg][cruise]))
                ok = cmd_ok and abs(v - target) <= SPEED_TOL_MPS
                got = f"cmd {c:.2f}, ground {v:.3f} m/s"
            else:
                # The next sign came before the speed settled: only the command is checked.
                ok = cmd_ok
                got = f"cmd {c:.2f}; next sign after {t_next - ev.time:.1f} s, before settling"
            checks.append(
                Check(
                    f"{ev.sign} speed", ok, f"cmd {a.speed_mps:.2f}, ground {target:.3f} m/s", got
                )
            )
        elif a.type == "slow":
            slow = _windows(states, SignState.SLOW.value)
            w = next(((i, j) for i, j in slow if i >= i0 - 1), None)
            if w is None or w[1] - w[0] < 60:
                checks.append(Check(f"{ev.sign} slow", False, f"{a.speed_mps:.2f} m/s", "no slow"))
                continue
            i, j = w
            v = float(np.mean(tr["v"][i + 45 : j]))  # after the deceleration (1.5 s)
            resumed = j < len(states) and float(np.max(tr["v"][j:], initial=0.0)) > 0.15
            ok = abs(v - a.speed_mps) <= SPEED_TOL_MPS
            checks.append(
                Check(
                    f"{ev.sign} slow",
                    ok,
                    f"{a.speed_mps:.2f} m/s while slowed",
                    f"{v:.3f} m/s; resumed: {resumed}",
                )
            )
        elif a.type == "stop":
            w = next(((i, j) for i, j in stops if i >= i0 - 1), None)
            if w is None:
                checks.append(Check(f"{ev.sign} stop", False, "stopped", "no stop"))
                continue
            i, j = w
            still = tr["v"][i + 15 : j]  # 0.5 s to brake
            held = (j - i) * sim.dt
            post = next(s for s in sim.objects.signs if s.spec.class_name == ev.sign)
            near = math.hypot(tr["x"][i] - post.x, tr["y"][i] - post.y)
            resumed = float(np.max(tr["v"][j:], initial=0.0)) > 0.1
            ok = (
                still.size > 0
                and float(np.max(still)) < 0.01
                and held >= a.hold_s - 0.1
                and near <= stop_near_m
                and resumed
            )
            checks.append(
                Check(
                    f"{ev.sign} stop",
                    ok,
                    f"still {a.hold_s:.1f} s within {stop_near_m} m of the post, then resume",
                    f"still {held:.1f} s at {near:.2f} m (max {float(np.max(still, initial=0)):.3f}"
                    f" m/s); resumed: {resumed}",
                )
            )
        elif a.type == "go":
            post = next(s for s in sim.objects.signs if s.spec.class_name == ev.sign)
            dyaw = math.degrees(float(np.ptp(tr["yaw"][i0:]))) if i0 < len(tr["yaw"]) else 0.0
            fwd = np.cos(tr["yaw"][i0:]) * (tr["x"][i0:] - post.x) + np.sin(tr["yaw"][i0:]) * (
                tr["y"][i0:] - post.y
            )
            passed = bool(fwd.size and fwd.max() > 0.2)
            ok = dyaw < 3.0 or sc.name == "sign_course"  # on the course later turns are due
            ok = ok and passed
            checks.append(
                Check(
                    f"{ev.sign} go",
                    ok,
                    "no turn, drives past the sign",
                    f"yaw change {dyaw:.1f} deg; passed: {passed}",
                )
            )
    if sc.expect_obstacle_stop:
        checks.append(_obstacle_check(sc, sim, tr))
    if sc.stale_scan_after_s is not None:
        i = _after(tr, sc.stale_scan_after_s + 1.0)
        v_after = float(np.max(tr["v"][i:], initial=0.0))
        v_before = float(np.max(tr["v"][: _after(tr, sc.stale_scan_after_s)], initial=0.0))
        ok = v_before > 0.1 and v_after < 0.005
        checks.append(
            Check(
                "stale scan stop",
                ok,
                "moving before, still from 1 s after the scans stop",
                f"max {v_before:.2f} m/s before, {v_after:.3f} m/s after",
            )
        )
    return checks


def _obstacle_check(sc: Scenario, sim, tr) -> Check:
    ob = sim.world.obstacles[0]
    leave = ob.motion.start_time if ob.motion is not None else math.inf
    i_leave = _after(tr, leave)
    v = tr["v"][:i_leave]
    moving = np.flatnonzero(v > 0.05)
    still = np.flatnonzero(v < 0.002)
    still = still[still > moving[0]] if moving.size else still[:0]
    if not still.size:
        return Check("obstacle stop", False, "stops before the box", "never stopped")
    i = int(still[0])
    ox, oy = ob.center
    # Base origin (where the seed's lidar sits) to the box's near face, m.
    face = math.hypot(tr["x"][i] - ox, tr["y"][i] - oy) - max(ob.size[0], ob.size[1]) / 2
    gap = face - sim.robot_spec.footprint_radius
    waited = (i_leave - i) * sim.dt
    moved_after = float(tr["x"][-1] - tr["x"][min(i_leave, len(tr["x"]) - 1)])
    ok = gap > 0.05 and face <= 0.45 and waited > 2.0 and moved_after > 0.3
    return Check(
        "obstacle stop",
        ok,
        "stops within 0.45 m of the box (stop zone 0.4 m) without touching it, waits, "
        "resumes after the box leaves",
        f"base {face:.2f} m from the box (footprint gap {gap:.2f} m), waited {waited:.1f} s, "
        f"then drove {moved_after:.2f} m",
    )


def run_all(
    scenarios: Sequence[Scenario] | None = None,
    detector: Detector | None = None,
    **kw: Any,
) -> list[ScenarioResult]:
    """Run several scenarios with one detector (oracle by default)."""
    return [run_scenario(sc, detector, **kw) for sc in (scenarios or all_scenarios())]


def summarize(results: Sequence[ScenarioResult]) -> dict[str, Any]:
    """Totals over scenarios: passed, courses completed, collisions, sign actions."""
    return {
        "scenarios": len(results),
        "passed": sum(r.passed for r in results),
        "courses_completed": sum(r.completed for r in results if r.name == "sign_course"),
        "collisions": sum(r.collisions for r in results),
        "stuck": sum(r.stuck for r in results),
        "min_clearance_m": round(min((r.min_clearance_m for r in results), default=math.inf), 3),
        "actions_correct": sum(r.actions_correct for r in results),
        "actions_wrong": sum(r.actions_wrong for r in results),
        "actions_missed": sum(r.actions_missed for r in results),
        "checks_ok": sum(c.ok for r in results for c in r.checks),
        "checks": sum(len(r.checks) for r in results),
    }
