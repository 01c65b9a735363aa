"""Closed-loop sign runs: simulator -> detector -> sign controller -> collision monitor -> robot.

:func:`run_scenario` drives one :class:`~edgedrive.sim.sign_scenario_defs.Scenario`. Every
simulated step the runner

1. feeds a new lidar scan (when one is due) to the
   :class:`~edgedrive.control.collision.CollisionMonitor`, unless the scenario makes the scan
   go stale at ``stale_scan_after_s``;
2. runs the detector on the camera frame every ``detect_every`` frames: the
   :class:`OracleDetector` (ground-truth signs as detections, confidence 1.0, for fast tests
   independent of a trained model) or anything with ``detect(bgr) -> list[Detection]`` such
   as :class:`~edgedrive.perception.detector.OnnxSignDetector`;
3. steps the :class:`~edgedrive.control.sign_controller.SignController` with the detections
   and the odometry (no base command: the robot drives straight and reacts to signs), passes
   its command through the monitor (``cmd_vel_in -> cmd_vel``, as on the robot), tells the
   controller the monitor's verdict and sends the monitor's command to the robot.

The simulator's lidar is mounted as the collision profile says (``front_sector``: yaw -90 deg),
so the monitor's angle arithmetic is exercised, never a beam index. The run's state trace is
the pipeline's (:class:`PipelineLog`): the controller's state, or ``OBSTACLE_HOLD`` while the
monitor holds the robot.

Scoring (:class:`ScenarioResult`): checkpoints passed in order (within
``checkpoint_radius_m``), course completed (all of them), collisions and minimum clearance
(simulator ground truth), the controller's sign events against the expected signs in order
(correct, wrong, missed), and the per-action checks of
:mod:`edgedrive.eval.sign_scenario_checks`. The scenario definitions and the checks are
re-exported here.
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
from edgedrive.control.sign_controller import SignController, SignState, load_sign_config
from edgedrive.eval.sign_scenario_checks import (
    SPEED_SETTLE_S,
    SPEED_TOL_MPS,
    Check,
    match_events,
    scenario_checks,
)
from edgedrive.signs import SIGN_CLASSES
from edgedrive.sim.lidar import LidarSpec
from edgedrive.sim.sign_data import OracleDetector
from edgedrive.sim.sign_scenario_defs import (
    COURSE_CHECKPOINTS,
    COURSE_SIGNS,
    COURSE_START,
    COURSE_WORLD,
    SIGN_LATERAL_M,
    Scenario,
    all_scenarios,
    course_scenario,
    crossing_scenario,
    obstacle_scenario,
    sign_scenario,
    stale_scan_scenario,
)
from edgedrive.types import Detection, Twist

__all__ = [
    "CAMERA",
    "COURSE_CHECKPOINTS",
    "COURSE_SIGNS",
    "COURSE_START",
    "COURSE_WORLD",
    "OBSTACLE_HOLD",
    "ROBOT",
    "SIGN_LATERAL_M",
    "SPEED_SETTLE_S",
    "SPEED_TOL_MPS",
    "Check",
    "Detector",
    "OracleDetector",
    "PipelineLog",
    "Scenario",
    "ScenarioResult",
    "all_scenarios",
    "course_scenario",
    "crossing_scenario",
    "draw_detections",
    "match_events",
    "obstacle_scenario",
    "run_all",
    "run_scenario",
    "sign_scenario",
    "stale_scan_scenario",
    "summarize",
]

ROBOT = "turtlebot4"
CAMERA = "turtlebot4_yolo"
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


# ----------------------------------------------------------------------------- results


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
    correct, wrong, missed = match_events(sc.expected_signs, acted)
    checks = scenario_checks(sc, sim, ctrl, tr, turn_tolerance_deg, stop_near_m)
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
