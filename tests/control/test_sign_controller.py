"""Sign controller: each sign's action, closed-loop turns, de-duplication, safety overrides."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from edgedrive.config import ConfigError, validate
from edgedrive.control.collision import CollisionMonitor, Verdict, load_collision_config
from edgedrive.control.sign_controller import (
    SIGN_PROFILES,
    SignController,
    SignControllerConfig,
    SignState,
    load_sign_config,
)
from edgedrive.geometry import wrap_angle
from edgedrive.signs import (
    DIRECTION_BEARING,
    NUM_SIGN_CLASSES,
    SIGN_CLASSES,
    flip_permutation,
    is_direction_bearing,
    mirror,
    mirror_index,
    sign_index,
    sign_name,
)
from edgedrive.types import Detection, LaserScan, Odometry, Pose2D, Twist

DT = 0.05  # s per tick


def det(
    name: str, width: float = 30.0, conf: float = 0.9, height: float | None = None, label: str = ""
) -> Detection:
    h = width if height is None else height
    return Detection(sign_index(name), conf, 100.0, 40.0, 100.0 + width, 40.0 + h, label)


class Robot:
    """A unicycle that integrates the commands and reports odometry every step; with a
    monitor, every command goes through it (the safety stage) and the controller is told its
    verdict, as in the simulator's loops."""

    def __init__(
        self,
        ctrl: SignController,
        yaw: float = 0.0,
        t: float = 0.0,
        monitor: CollisionMonitor | None = None,
    ):
        self.ctrl, self.t, self.monitor = ctrl, t, monitor
        self.x = self.y = 0.0
        self.yaw = yaw  # unwrapped truth, rad
        self.cmd = Twist()
        self.verdict: Verdict | None = None

    def odom(self) -> Odometry:
        return Odometry(
            self.t,
            Pose2D(self.x, self.y, wrap_angle(self.yaw)),
            self.cmd.linear_x,
            self.cmd.angular_z,
        )

    def step(self, dets=(), base: Twist | None = None, **kw) -> Twist:
        dets = None if dets is None else list(dets)
        self.cmd = self.ctrl.step(dets, kw.pop("odom", self.odom()), base, now=self.t, **kw)
        if self.monitor is not None:
            self.verdict = self.monitor.step(self.cmd, self.t)
            self.ctrl.safety_feedback(self.verdict.stopped, self.t)
            self.cmd = self.verdict.cmd
        self.x += self.cmd.linear_x * math.cos(self.yaw) * DT
        self.y += self.cmd.linear_x * math.sin(self.yaw) * DT
        self.yaw += self.cmd.angular_z * DT
        self.t = round(self.t + DT, 9)
        return self.cmd

    def run(self, seconds: float, dets=(), **kw) -> Twist:
        for _ in range(round(seconds / DT)):
            cmd = self.step(dets, **kw)
        return cmd


@pytest.fixture
def tb4() -> SignController:
    return SignController(load_sign_config("turtlebot4_yolo"))


# ---------------------------------------------------------------- signs.py


def test_sign_classes_and_mirrors():
    assert SIGN_CLASSES[0] == "bump" and SIGN_CLASSES[8] == "stop" and NUM_SIGN_CLASSES == 10
    assert [sign_index(n) for n in SIGN_CLASSES] == list(range(10))
    assert sign_name(4) == "right_Uturn"
    assert {"left_turn", "right_turn", "left_Uturn", "right_Uturn"} == DIRECTION_BEARING
    assert mirror("left_Uturn") == "right_Uturn" and mirror("stop") == "stop"
    assert is_direction_bearing(1) and not is_direction_bearing("speed_10")
    perm = flip_permutation()
    assert sorted(perm) == list(range(10))
    assert all(perm[perm[i]] == i for i in range(10))
    assert perm[sign_index("left_turn")] == sign_index("right_turn")
    assert mirror_index(9) == 9
    with pytest.raises(ValueError, match="expected one of"):
        sign_index("yield")
    with pytest.raises(ValueError):
        sign_name(10)


# ---------------------------------------------------------------- configuration


def test_profiles_load_and_errors(tmp_path):
    for name in SIGN_PROFILES:
        assert load_sign_config(name).profile == name
    data = load_sign_config("turtlebot4_yolo").model_dump()
    del data["actions"]["stop"]
    with pytest.raises(ConfigError, match=r"t\.yaml: actions: .*missing sign classes \['stop'\]"):
        validate(SignControllerConfig, data, "t.yaml")
    data = load_sign_config("turtlebot4_yolo").model_dump()
    data["actions"]["yield"] = {"type": "go"}
    with pytest.raises(ConfigError, match="unknown sign classes"):
        validate(SignControllerConfig, data, "t.yaml")
    data = load_sign_config("turtlebot4_yolo").model_dump()
    data["actions"]["stop"]["trigger_distance_m"] = 0.4
    with pytest.raises(ConfigError, match="does not apply"):
        validate(SignControllerConfig, data, "t.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        load_sign_config("turtlebot4_yolo").model_dump_json().replace("min_confidence", "min_conf")
    )
    with pytest.raises(ConfigError, match=r"bad\.yaml: min_conf: unknown key"):
        load_sign_config(bad)


# ---------------------------------------------------------------- each sign's action


@pytest.mark.parametrize(
    ("name", "speed"), [("speed_10", 0.1), ("speed_20", 0.2), ("speed_30", 0.35)]
)
def test_speed_signs_set_cruise_speed(tb4, name, speed):
    r = Robot(tb4)
    r.run(0.5)
    assert r.cmd == Twist(0.2, 0.0)  # default speed
    cmd = r.step([det(name)])
    assert cmd == Twist(speed, 0.0) and tb4.state == SignState.CRUISE
    # Persistent after the sign is gone.
    assert r.run(3.0) == Twist(speed, 0.0)
    assert [e.sign for e in tb4.events] == [name]


def test_confirm_frames_ignores_a_single_misread_frame():
    cfg = load_sign_config("camera")
    assert cfg.confirm_frames == 2
    ctrl = SignController(cfg)
    r = Robot(ctrl)
    r.run(0.5)
    # One detector result reads speed_10, the next ones see nothing: no action.
    r.step([det("speed_10")])
    r.run(1.0)
    assert r.cmd == Twist(0.2, 0.0) and ctrl.events == []
    # A break in the sightings restarts the count; two results in a row act (no new result
    # in between, None, keeps the count).
    r.step([det("speed_30")])
    r.step(None)
    assert r.cmd.linear_x == pytest.approx(0.2)
    r.step([det("speed_30")])
    assert r.cmd.linear_x == pytest.approx(0.35)
    assert [e.sign for e in ctrl.events] == ["speed_30"]


def test_bump_slows_then_restores(tb4):
    r = Robot(tb4)
    r.step([det("speed_30")])
    r.run(3.0)  # speed_30 out of view -> re-armed; cruise 0.35
    assert r.step([det("bump")]) == Twist(0.05, 0.0)
    assert tb4.state == SignState.SLOW
    assert r.run(1.0, [det("bump", 40)]) == Twist(0.05, 0.0)
    assert r.run(1.9) == Twist(0.05, 0.0)  # still within hold_after_lost_s = 2 s
    assert r.run(0.2) == Twist(0.35, 0.0)
    assert tb4.state == SignState.CRUISE
    assert tb4.transitions[-1].reason == "bump passed"


def test_a_turn_sign_seen_over_a_bump_keeps_the_slow_speed(tb4):
    r = Robot(tb4)
    assert r.step([det("bump", 40)]) == Twist(0.05, 0.0)
    # A far left turn beyond the bump (bigger box than the bump's: it would win): still slow.
    assert r.run(1.0, [det("bump", 30), det("left_turn", 35)]) == Twist(0.05, 0.0)
    assert tb4.state == SignState.SLOW and tb4.target is None
    # Once close, the turn starts from SLOW, as it would from APPROACH.
    r.step([det("left_turn", 46)])
    assert tb4.state == SignState.TURNING and tb4.target == "left_turn"
    assert [e.sign for e in tb4.events] == ["bump", "left_turn"]


def test_straight_resumes_default_speed(tb4):
    r = Robot(tb4)
    r.step([det("speed_10")])
    assert r.step([det("straight", 40)]) == Twist(0.2, 0.0)  # largest box: straight
    r.run(3.0)
    r.step([det("bump")])
    assert r.step([det("straight")]) == Twist(0.2, 0.0)
    assert tb4.state == SignState.CRUISE


def _turn_through(ctrl: SignController, name: str, yaw0: float = 0.0):
    r = Robot(ctrl, yaw=yaw0)
    assert r.step([det(name, 30)]) == Twist(0.2, 0.0)  # far: approach at cruise speed
    assert ctrl.state == SignState.APPROACH and ctrl.target == name
    r.run(0.5, [det(name, 40)])
    assert ctrl.state == SignState.APPROACH
    first = r.step([det(name, 46)])  # close (>= 45 px): turn starts this tick
    assert ctrl.state == SignState.TURNING and first.linear_x == 0.0
    rates = []
    for _ in range(400):
        cmd = r.step([])
        if ctrl.state != SignState.TURNING:
            break
        rates.append(cmd.angular_z)
    assert ctrl.state == SignState.CRUISE and cmd == Twist(0.2, 0.0)
    return r, first, rates


@pytest.mark.parametrize(
    ("name", "deg"),
    [("left_turn", 90), ("right_turn", -90), ("left_Uturn", 180), ("right_Uturn", -180)],
)
def test_turn_signs_rotate_on_odometry(tb4, name, deg):
    r, first, rates = _turn_through(tb4, name)
    assert math.copysign(1, first.angular_z) == math.copysign(1, deg)
    assert abs(first.angular_z) == pytest.approx(0.5)
    turned = math.degrees(r.yaw)
    assert abs(turned - deg) <= 2.0 + 0.5  # tolerance plus at most one slow tick of overshoot
    assert abs(math.degrees(tb4.turned_rad) - deg) <= 2.0
    # It slows down near the end and never drops below the minimum rate.
    assert abs(rates[-1]) < 0.5 and abs(rates[-1]) >= 0.1 - 1e-12
    assert tb4.events[-1].action == "turn"
    states = [(t.from_state, t.to_state) for t in tb4.transitions]
    assert states == [
        (SignState.CRUISE, SignState.APPROACH),
        (SignState.APPROACH, SignState.TURNING),
        (SignState.TURNING, SignState.CRUISE),
    ]


def test_turn_across_the_angle_wrap(tb4):
    r, _, _ = _turn_through(tb4, "left_turn", yaw0=math.radians(170))
    assert math.degrees(r.yaw) == pytest.approx(260, abs=2.5)


def test_stop_sign_holds_then_resumes_and_is_not_reacted(tb4):
    r = Robot(tb4)
    assert r.step([det("stop", 39)]) == Twist(0.2, 0.0)
    assert tb4.state == SignState.APPROACH
    assert r.step([det("stop", 41)]) == Twist(0.0, 0.0)  # turtlebot4_yolo stops at > 40 px
    assert tb4.state == SignState.STOPPED_AT_SIGN
    assert r.run(2.9, [det("stop", 41)]) == Twist(0.0, 0.0)
    assert r.run(0.2, [det("stop", 41)]) == Twist(0.2, 0.0)  # held 3 s, resumes
    # Still in view: latched, so no second stop.
    assert r.run(1.0, [det("stop", 50)]) == Twist(0.2, 0.0)
    assert "stop" in tb4.latched
    r.run(2.1)  # out of view for rearm_after_s
    assert "stop" not in tb4.latched
    r.step([det("stop", 41)])
    assert tb4.state == SignState.STOPPED_AT_SIGN
    assert sum(e.sign == "stop" for e in tb4.events) == 2


def test_every_class_has_an_effect(tb4):
    """Each of the 10 classes, seen alone and close, changes the output or the state."""
    for name in SIGN_CLASSES:
        ctrl = SignController(load_sign_config("turtlebot4_yolo"))
        r = Robot(ctrl)
        # A cruise speed that differs from the sign's own speed and from the default.
        r.step([det("speed_30" if name == "speed_10" else "speed_10")])
        r.run(3.0)
        before = r.cmd
        r.step([det(name, 30)])
        r.step([det(name, 80)])
        assert (r.cmd != before) or ctrl.state != SignState.CRUISE, name


# ---------------------------------------------------------------- selection and dedup


def test_largest_box_wins_and_confidence_threshold(tb4):
    r = Robot(tb4)
    assert r.step([det("speed_10", 20), det("speed_30", 35)]) == Twist(0.35, 0.0)
    ctrl = SignController(load_sign_config("turtlebot4_yolo"))
    r = Robot(ctrl)
    assert r.step([det("speed_30", 30, conf=0.59)]) == Twist(0.2, 0.0)
    assert ctrl.stats["rejected_low_confidence"] == 1
    assert r.step([det("speed_30", 30, conf=0.6)]) == Twist(0.35, 0.0)


def test_latched_sign_is_not_reacted_until_out_of_view(tb4):
    r = Robot(tb4)
    r.step([det("speed_10")])
    # A smaller sign behind the latched one waits: the nearest sign's action stands.
    assert r.run(1.0, [det("speed_10"), det("speed_30", 10)]) == Twist(0.1, 0.0)
    # Once it is the largest box, it is acted on.
    r.run(1.0, [det("speed_10"), det("speed_30", 40)])
    assert r.cmd == Twist(0.35, 0.0)
    # speed_10 has stayed in view the whole time: still ignored.
    assert r.run(1.0, [det("speed_10")]) == Twist(0.35, 0.0)
    r.run(1.9)
    assert r.step([det("speed_10")]) == Twist(0.35, 0.0)  # out of view only 1.9 s
    r.run(2.1)
    assert r.step([det("speed_10")]) == Twist(0.1, 0.0)


def test_rejected_detections_are_counted(tb4):
    r = Robot(tb4)
    bad_class = Detection(12, 0.9, 0, 0, 50, 50)
    mismatch = det("speed_30", 50, label="speed_10")
    degenerate = Detection(sign_index("speed_30"), 0.9, 10, 10, 10, 30)
    assert r.step([bad_class, mismatch, degenerate]) == Twist(0.2, 0.0)
    s = tb4.stats
    assert (s["rejected_class_id"], s["rejected_label_mismatch"], s["rejected_degenerate_box"]) == (
        1,
        1,
        1,
    )
    assert s["detections_seen"] == 3 and s["detections_accepted"] == 0


def test_lost_approach_returns_to_cruise(tb4):
    r = Robot(tb4)
    r.step([det("left_turn", 30)])
    assert tb4.state == SignState.APPROACH
    r.run(1.0)
    assert tb4.state == SignState.APPROACH
    r.run(0.1)
    assert tb4.state == SignState.CRUISE and "lost" in tb4.transitions[-1].reason


def test_turn_timeout_when_the_robot_cannot_rotate(tb4):
    r = Robot(tb4)
    r.step([det("right_turn", 50)])
    assert tb4.state == SignState.TURNING
    frozen = r.odom()
    for _ in range(round(20.2 / DT)):
        # The wheels spin but the yaw never changes (stuck); odometry is still fresh.
        r.step([], odom=Odometry(r.t, frozen.pose, 0.0, 0.0))
    assert tb4.state == SignState.CRUISE and tb4.stats["turn_timeouts"] == 1


# ---------------------------------------------------------------- line follower input


def test_base_command_from_a_line_follower(tb4):
    r = Robot(tb4)
    assert r.step([], base=Twist(0.1, 0.5)) == pytest.approx(Twist(0.2, 1.0))  # arc kept
    assert r.step([det("speed_10")], base=Twist(0.1, 0.5)) == pytest.approx(Twist(0.1, 0.5))
    assert r.step([], base=Twist(0.0, 0.3)) == Twist(0.0, 0.3)  # in-place: passed through
    r.run(3.0)
    r.step([det("left_turn", 50)], base=Twist(0.1, -0.4))
    assert r.step([], base=Twist(0.1, -0.4)).angular_z > 0  # the turn overrides the base


# ---------------------------------------------------------------- pinhole profile


def test_pinhole_distance_profile():
    ctrl = SignController(load_sign_config("camera"))
    # fy 190 px * 0.10 m / 38 px = 0.5 m.
    assert ctrl.estimate_distance_m(det("left_turn", 10, height=38)) == pytest.approx(0.5)
    r = Robot(ctrl)
    r.step([det("left_turn", 60, height=38)])  # wide but far: width does not matter
    r.step([det("left_turn", 60, height=38)])  # (the profile confirms over 2 results)
    assert ctrl.state == SignState.APPROACH
    r.step([det("left_turn", 20, height=46)])  # 0.413 m <= 0.42 m
    assert ctrl.state == SignState.TURNING
    assert "distance 0.41 m" in ctrl.transitions[-1].reason
    assert (
        SignController(load_sign_config("turtlebot4_yolo")).estimate_distance_m(det("stop")) is None
    )


@pytest.mark.parametrize(("height_px", "acts"), [(38.0, True), (20.0, False)])
def test_pinhole_approach_dead_reckons_a_sign_that_leaves_the_image(height_px, acts):
    ctrl = SignController(load_sign_config("camera"))
    r = Robot(ctrl)
    r.run(2 * DT, [det("left_turn", 20, height=height_px)])
    assert ctrl.state == SignState.APPROACH
    # Out of view from here (drifted out at the side). At 0.5 m it is 0.08 m from the 0.42 m
    # trigger, 0.4 s at 0.2 m/s; at 0.95 m the 1 s lost timeout comes first.
    t_lost = r.t
    while ctrl.state == SignState.APPROACH:
        r.step([])
    if acts:
        assert ctrl.state == SignState.TURNING
        assert "by odometry, out of view" in ctrl.transitions[-1].reason
        assert r.t - t_lost == pytest.approx(0.08 / 0.2 + DT, abs=DT)
    else:
        assert ctrl.state == SignState.CRUISE and "lost" in ctrl.transitions[-1].reason


# ---------------------------------------------------------------- safety


def _scan(t: float, obstacle: bool) -> LaserScan:
    ranges = np.full(720, np.inf)
    if obstacle:
        ranges[170:191] = 0.3  # lidar 85..95 deg = front_sector's front
    return LaserScan(t, 0.0, math.radians(359.5), math.radians(0.5), 0.12, 12.0, ranges)


def _monitored() -> tuple[CollisionMonitor, SignController, Robot]:
    """turtlebot4_yolo's controller behind the front_sector monitor, a clear scan at t = 0."""
    mon = CollisionMonitor(load_collision_config("front_sector"))
    ctrl = SignController(load_sign_config("turtlebot4_yolo"))
    r = Robot(ctrl, monitor=mon)
    mon.update_scan(_scan(0.0, False))
    return mon, ctrl, r


def _clear_until_cruise(mon: CollisionMonitor, ctrl: SignController, r: Robot) -> None:
    """Clear scans, one per step, until the controller cruises again (300 steps at most)."""
    for _ in range(300):
        mon.update_scan(_scan(r.t, False))
        r.step([])
        if ctrl.state == SignState.CRUISE:
            break


def test_obstacle_holds_and_resumes_the_interrupted_turn():
    mon, ctrl, r = _monitored()
    assert r.step([]) == Twist(0.2, 0.0)
    mon.update_scan(_scan(r.t, True))
    assert r.step([]) == Twist(0.0, 0.0)
    assert ctrl.held and ctrl.state == SignState.CRUISE and "front" in r.verdict.reason
    mon.update_scan(_scan(r.t, True))
    assert r.step([]) == Twist(0.0, 0.0)
    mon.update_scan(_scan(r.t, False))
    assert r.step([]) == Twist(0.2, 0.0)
    assert ctrl.state == SignState.CRUISE and not ctrl.held

    # During a turn: held, then the same turn finishes.
    r.step([det("left_turn", 50)])
    for _ in range(20):
        mon.update_scan(_scan(r.t, False))
        r.step([])
    yaw_before = r.yaw
    for _ in range(40):
        mon.update_scan(_scan(r.t, True))
        assert r.step([]) == Twist(0.0, 0.0)
    # Held in the middle of the turn: the turn waits (its timer paused), no transition.
    assert r.yaw == yaw_before and ctrl.held and ctrl.state == SignState.TURNING
    assert ctrl.transitions[-1].to_state == SignState.TURNING
    _clear_until_cruise(mon, ctrl, r)
    assert math.degrees(r.yaw) == pytest.approx(90, abs=2.5)


def test_stale_scan_stops_through_the_monitor():
    mon, ctrl, r = _monitored()
    r.run(0.5)
    assert r.cmd == Twist(0.2, 0.0)
    r.run(0.1)  # last scan now > 0.5 s old
    assert r.cmd == Twist(0.0, 0.0) and ctrl.held
    assert "source_timeout_s" in r.verdict.reason
    mon.update_scan(_scan(r.t, False))
    assert r.step([]) == Twist(0.2, 0.0)


@pytest.mark.parametrize("bad", ["odom_nan", "base_nan", "det_nan", "odom_stale", "det_stale"])
def test_bad_or_stale_inputs_stop(tb4, bad):
    r = Robot(tb4)
    r.run(0.2)
    if bad == "odom_nan":
        cmd = r.step([], odom=Odometry(r.t, Pose2D(0.0, math.nan, 0.0), 0.0, 0.0))
    elif bad == "base_nan":
        cmd = r.step([], base=Twist(math.inf, 0.0))
    elif bad == "det_nan":
        cmd = r.step([Detection(1, math.nan, 0, 0, 50, 50)])
    elif bad == "odom_stale":
        r.run(0.5, odom=None)  # odometry stops arriving
        assert r.cmd == Twist(0.2, 0.0)
        cmd = r.step([], odom=None)
        assert r.step([], odom=Odometry(r.t - 1.0, Pose2D(), 0.0, 0.0)) == Twist(0.0, 0.0)
        assert tb4.stats["odometry_out_of_order"] == 1
    else:
        r.run(1.5, dets=None)  # no detector frames
        cmd = r.step(None)
    assert cmd == Twist(0.0, 0.0) and tb4.state == SignState.SAFE_STOP
    assert tb4.transitions[-1].to_state == SignState.SAFE_STOP
    assert r.step([]) == Twist(0.2, 0.0)
    assert tb4.state == SignState.CRUISE and tb4.transitions[-1].reason == "inputs valid again"


def test_no_inputs_yet_is_a_safe_stop(tb4):
    assert tb4.step(None, None, now=0.0) == Twist(0.0, 0.0)
    assert tb4.state == SignState.SAFE_STOP
    assert tb4.step([], None, now=math.nan) == Twist(0.0, 0.0)
    assert tb4.stats["time_nonfinite"] == 1


def test_transitions_are_logged(tb4, caplog):
    with caplog.at_level(logging.INFO, logger="edgedrive.control.sign_controller"):
        r = Robot(tb4)
        r.step([det("stop", 41)])
    assert any("CRUISE -> APPROACH" in m for m in caplog.messages)
    assert any("APPROACH -> STOPPED_AT_SIGN" in m for m in caplog.messages)
    t = tb4.transitions[-1]
    assert (t.time, t.from_state, t.to_state) == (
        0.0,
        SignState.APPROACH,
        SignState.STOPPED_AT_SIGN,
    )


def test_a_hold_longer_than_the_turn_timeout_does_not_end_the_turn():
    mon, ctrl, r = _monitored()
    r.step([det("left_turn", 50)])
    for _ in range(10):
        mon.update_scan(_scan(r.t, False))
        r.step([])
    assert ctrl.state == SignState.TURNING
    timeout = ctrl.config.turn.timeout_s
    for _ in range(round((timeout + 5.0) / DT)):
        mon.update_scan(_scan(r.t, True))
        r.step([])
    assert ctrl.held and ctrl.stats["turn_timeouts"] == 0
    _clear_until_cruise(mon, ctrl, r)
    assert ctrl.stats["turn_timeouts"] == 0
    assert "turn done" in ctrl.transitions[-1].reason
    assert math.degrees(r.yaw) == pytest.approx(90, abs=2.5)


def test_a_safe_stop_during_a_hold_ends_the_hold():
    mon, ctrl, r = _monitored()
    r.step([])
    mon.update_scan(_scan(r.t, True))
    r.step([])
    assert ctrl.held
    mon.update_scan(_scan(r.t, True))
    r.step([], odom=Odometry(r.t, Pose2D(0.0, math.nan, 0.0), 0.0, 0.0))
    assert ctrl.state == SignState.SAFE_STOP and not ctrl.held
    mon.update_scan(_scan(r.t, False))
    assert r.step([]) == Twist(0.2, 0.0)
    assert ctrl.state == SignState.CRUISE and not ctrl.held
