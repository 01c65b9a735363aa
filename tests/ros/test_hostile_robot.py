"""Hostile and careless input on the robot side, without ROS: each case stops, clamps or names
the input (issue 28, section 1). The same cases over DDS are in test_ros_hostile.py."""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import yaml

from edgedrive import messages as m
from edgedrive.control.collision import (
    CollisionMonitor,
    ScanRejected,
    load_collision_config,
)
from edgedrive.control.teleop import TeleopMux
from edgedrive.errors import UserError
from edgedrive.perception.jpeg import FrameTooLarge, encoded_size
from edgedrive.ros.stamps import StampGuard
from edgedrive.sim.robots import load_robot, speed_limits
from edgedrive.types import Image, LaserScan, Twist

PROFILES = Path(__file__).parents[2] / "src" / "edgedrive" / "ros" / "profiles"


def scan(stamp: float, obstacle_m: float | None = None, **geometry: float) -> LaserScan:
    """A 360-beam scan, -pi..pi, clear (4 m) or with every return at ``obstacle_m`` (so that it
    is in front whatever the lidar's mounting)."""
    n = 360
    ranges = np.full(n, 4.0 if obstacle_m is None else obstacle_m, np.float32)
    fields = {
        "angle_min": -math.pi,
        "angle_max": -math.pi + 2 * math.pi / n * (n - 1),
        "angle_increment": 2 * math.pi / n,
        **geometry,
    }
    return LaserScan(stamp=stamp, range_min=0.1, range_max=12.0, ranges=ranges, **fields)


def monitor(**kw) -> CollisionMonitor:
    return CollisionMonitor(load_collision_config("front_sector"), **kw)


GO = Twist(0.2, 0.0)


# --- 1. future-stamped scans --------------------------------------------------------------


def test_a_lidar_clock_10_s_ahead_is_never_used_so_its_scans_never_drive():
    mon = monitor(future_tolerance_s=0.2)
    passed = 0
    for i in range(62):  # 3 s of commands at ~20 Hz, each with a scan 10 s ahead
        now = 100.0 + i * 0.05
        with pytest.raises(ScanRejected) as err:
            mon.update_scan(scan(now + 10.0), now)
        assert err.value.reason == "future_stamp"
        passed += not mon.step(GO, now).stopped
    assert passed == 0
    assert mon.totals.rejected["future_stamp"] == 62


def test_one_scan_an_hour_ahead_changes_nothing_for_the_true_scans_after_it():
    mon = monitor(future_tolerance_s=0.2)
    mon.update_scan(scan(100.0), 100.0)
    assert mon.step(GO, 100.0).action == "none"
    with pytest.raises(ScanRejected, match="future_tolerance_s"):
        mon.update_scan(scan(100.05 + 3600.0), 100.05)
    mon.update_scan(scan(100.1, obstacle_m=0.15), 100.1)  # a real obstacle at 0.15 m
    assert mon.step(GO, 100.1).stopped


def test_staleness_counts_from_arrival_when_the_stamp_is_ahead_within_the_tolerance():
    mon = monitor(future_tolerance_s=0.2)
    mon.update_scan(scan(100.19), 100.0)  # 0.19 s ahead: used
    assert mon.step(GO, 100.45).action == "none"
    # The lidar died at 100.0: 0.51 s since arrival (the stamp alone says 0.32 s).
    v = mon.step(GO, 100.51)
    assert v.stopped and v.action == "timeout", v
    assert mon.stop_reason(100.51) is not None


def test_the_stamp_guard_refuses_future_stamps_without_recording_them():
    g = StampGuard(rearm_after_s=0.5, future_tolerance_s=0.2)
    assert g.check(10.0, now=10.0) is None
    assert g.check(10.0 + 3600.0, now=10.05) == "future_stamp"
    assert g.check(10.1, now=10.1) is None  # not out of order: the future one was not kept
    assert g.check(10.25, now=10.1) is None  # within the tolerance
    assert g.future == 1 and g.rejected == 0


# --- 2. safety parameters: bounded, finite, integers taken for floats ----------------------


def _node_classes():
    from edgedrive.ros.nodes import NODES, resolve

    pytest.importorskip("rclpy")  # a node module may import message packages
    return {name: resolve(name) for name in NODES}


@pytest.mark.parametrize(
    "node, key, value",
    [
        ("line_follower", "image_timeout", math.nan),
        ("line_follower", "image_timeout", 1e308),
        ("line_follower", "watchdog_period", 1e9),
        ("collision_monitor", "cmd_timeout", math.nan),
        ("collision_monitor", "cmd_timeout", math.inf),
        ("collision_monitor", "max_linear", 1e308),
        ("pilot", "teleop_timeout", math.inf),
    ],
)
def test_a_timeout_or_limit_that_disables_a_stop_refuses_to_start(node, key, value):
    from edgedrive.ros.runner import check_parameter, range_of

    cls = _node_classes()[node]
    with pytest.raises(UserError) as err:
        check_parameter(node, key, cls.defaults[key], value, range_of(key, cls.ranges))
    text = str(err.value)
    assert f"{node}: parameter {key}" in text and str(range_of(key, cls.ranges)) in text, text


def test_every_timing_and_speed_parameter_of_every_node_has_a_finite_range():
    from edgedrive.ros.runner import check_parameter, range_of

    limits = ("max_linear", "max_angular", "future_tolerance")
    checked = 0
    for name, cls in _node_classes().items():
        for key, default in cls.defaults.items():
            timing = "timeout" in key or "period" in key
            if not (timing or key in limits) or isinstance(default, bool):
                continue
            bound = range_of(key, cls.ranges)
            assert bound is not None, f"{name}.{key} has no range"
            assert math.isfinite(bound.lo) and math.isfinite(bound.hi), f"{name}.{key}"
            assert bound.lo <= default <= bound.hi, f"{name}.{key} default {default} {bound}"
            for bad in (math.nan, math.inf, -math.inf, 1e308, -1e308):
                with pytest.raises(UserError):
                    check_parameter(name, key, default, bad, bound)
            checked += 1
    assert checked >= 15, checked


def test_an_integer_is_taken_for_a_float_parameter_and_types_are_named():
    from edgedrive.ros.runner import Range, check_parameter

    value = check_parameter("lf", "image_timeout", 0.25, 5, Range(0.01, 10.0, "s"))
    assert value == 5.0 and isinstance(value, float)
    with pytest.raises(UserError, match="lf: parameter image_timeout must be a number, got a bool"):
        check_parameter("lf", "image_timeout", 0.25, True, None)
    with pytest.raises(UserError, match="parameter threads must be an integer, got a number 1.5"):
        check_parameter("lf", "threads", 1, 1.5, None)
    with pytest.raises(UserError, match="parameter model must be a string"):
        check_parameter("lf", "model", "threshold", 3, None)


# --- 3. nonsense commands, implausible scans ----------------------------------------------


@pytest.mark.parametrize(
    "cmd", [Twist(1e308, 0.0), Twist(1e9, -1e9), Twist(-1e9, 1e9), Twist(0.0, -1e308)]
)
def test_nonsense_commands_are_clamped_to_the_limits_keeping_the_arc_and_counted(cmd):
    mon = monitor(max_linear=0.6, max_angular=10.9)
    mon.update_scan(scan(1.0), 1.0)
    v = mon.step(cmd, 1.0)
    assert v.clamped and abs(v.cmd.linear_x) <= 0.6 and abs(v.cmd.angular_z) <= 10.9, v
    assert max(abs(v.cmd.linear_x) / 0.6, abs(v.cmd.angular_z) / 10.9) == pytest.approx(1.0)
    if cmd.linear_x and cmd.angular_z:  # one factor on both: the same arc
        assert v.cmd.linear_x / v.cmd.angular_z == pytest.approx(cmd.linear_x / cmd.angular_z)
    assert mon.totals.clamped == 1
    assert mon.step(GO, 1.0).clamped is False  # a sane command passes unchanged


def test_the_nodes_limits_come_from_the_simulated_robots():
    from edgedrive.ros.nodes.collision_monitor import DEFAULT_MAX_ANGULAR, DEFAULT_MAX_LINEAR

    v, w = speed_limits(load_robot("originbot"))  # the simulator's default robot
    assert 0.95 * v <= DEFAULT_MAX_LINEAR <= v and 0.95 * w <= DEFAULT_MAX_ANGULAR <= w
    checked = 0
    for path in sorted(PROFILES.glob("*.yaml")):
        data = yaml.safe_load(path.read_text())
        nodes = {n["node"]: n.get("parameters", {}) for n in data["nodes"]}
        if "collision_monitor" not in nodes or "sim_bridge" not in nodes:
            continue
        v, w = speed_limits(load_robot(nodes["sim_bridge"].get("robot", "originbot")))
        p = nodes["collision_monitor"]
        assert 0.95 * v <= p["max_linear"] <= v, (path.name, p, v)
        assert 0.95 * w <= p["max_angular"] <= w, (path.name, p, w)
        checked += 1
    assert checked >= 3


@pytest.mark.parametrize(
    "geometry, field",
    [
        ({"angle_min": 1e30}, "angle_min"),
        ({"angle_increment": 0.0}, "angle_increment"),
        ({"angle_increment": math.nan}, "angle_increment"),
        ({"angle_max": math.pi * 3}, "angle_max"),  # angles beyond one turn
        ({"angle_max": 0.5}, "wrong count"),  # 360 ranges cannot end at 0.5 rad
        ({"angle_increment": 0.1, "angle_max": -math.pi + 0.1 * 359}, "more than one turn"),
    ],
)
def test_a_scan_that_cannot_be_placed_stops_the_robot_until_a_good_one(geometry, field):
    mon = monitor()
    mon.update_scan(scan(1.0), 1.0)
    assert mon.step(GO, 1.0).action == "none"
    with pytest.raises(ScanRejected, match=field) as err:
        mon.update_scan(scan(1.05, obstacle_m=0.15, **geometry), 1.05)
    assert err.value.reason == "bad_scan"
    v = mon.step(GO, 1.05)  # the previous scan is fresh and clear: still a stop
    assert v.stopped and v.action == "bad_scan", v
    assert mon.totals.rejected["bad_scan"] == 1
    mon.update_scan(scan(1.1), 1.1)
    assert mon.step(GO, 1.1).action == "none"


# --- 4 and 5. empty, broken and oversized frames -------------------------------------------


def _raw(encoding: str, h: int, w: int, step: int, data: bytes):
    hdr = SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0), frame_id="camera")
    return SimpleNamespace(
        header=hdr, encoding=encoding, height=h, width=w, step=step, is_bigendian=0, data=data
    )


def _jpeg_msg(data: bytes):
    hdr = SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0), frame_id="camera")
    return SimpleNamespace(header=hdr, format="bgr8; jpeg compressed bgr8", data=data)


def bomb_jpeg(width: int = 16000, height: int = 16000) -> bytes:
    """A tiny JPEG whose start-of-frame header claims ``width`` x ``height`` px."""
    ok, buf = cv2.imencode(".jpg", np.full((8, 8, 3), 128, np.uint8))
    data = bytearray(buf.tobytes())
    i = data.index(b"\xff\xc0")  # baseline SOF0: length(2) precision(1) height(2) width(2)
    data[i + 5 : i + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
    return bytes(data)


@pytest.mark.parametrize(
    "msg, match",
    [
        (_raw("nv12", 0, 0, 0, b""), "no pixels"),
        (_raw("nv12", 544, 960, 960, bytes(100)), "nv12 image"),
        (_raw("nv12", 3, 4, 4, bytes(18)), "even sides"),
        (_raw("bgr8", 0, 960, 2880, b""), "no pixels"),
    ],
)
def test_an_empty_or_broken_raw_frame_is_a_user_error_not_a_crash(msg, match):
    with pytest.raises(UserError, match=match):
        m.image_from_msg(msg)


@pytest.mark.parametrize("data", [b"", b"\xff\xd8\xff", bytes(629), b"not a jpeg at all"])
def test_an_empty_or_broken_compressed_frame_is_a_user_error_not_a_crash(data):
    with pytest.raises(UserError):  # never cv2.error, which a node's except ValueError misses
        m.image_from_jpeg_msg(_jpeg_msg(data))
    with pytest.raises(UserError):
        m.image_from_jpeg_msg(_jpeg_msg(data), max_size=(960, 544))


def test_a_jpeg_claiming_16000x16000_is_refused_from_its_header_before_decoding(monkeypatch):
    data = bomb_jpeg()
    assert len(data) < 1000 and encoded_size(data) == (16000, 16000)
    import edgedrive.perception.jpeg as jpeg

    def no_decode(*a, **k):
        raise AssertionError("decoded before the size check")

    monkeypatch.setattr(jpeg, "decode_reduced", no_decode)
    with pytest.raises(FrameTooLarge, match=r"16000x16000 px: expected at most 960x544"):
        m.image_from_jpeg_msg(_jpeg_msg(data), max_size=(960, 544))
    with pytest.raises(FrameTooLarge, match="bgr8 image of 16000x16000"):
        m.image_from_msg(_raw("bgr8", 16000, 16000, 48000, b""), max_size=(960, 544))


def test_frames_of_the_expected_size_still_decode_and_png_sizes_are_read():
    frame = np.full((544, 960, 3), 90, np.uint8)
    ok, jpg = cv2.imencode(".jpg", frame)
    img = m.image_from_jpeg_msg(_jpeg_msg(jpg.tobytes()), max_size=(960, 544))
    assert img.data.shape == (544, 960, 3)
    ok, png = cv2.imencode(".png", frame[:100, :200])
    assert encoded_size(png.tobytes()) == (200, 100)
    with pytest.raises(UserError, match="no JPEG or PNG header"):
        m.image_from_jpeg_msg(_jpeg_msg(b"GIF89a" + bytes(100)), max_size=(960, 544))


# --- 6. the drive page cannot raise its own throttle cap -----------------------------------


class FakeSource:
    """The least a DriveSession needs of a robot: frames, and the commands it was sent."""

    name, period_s, is_car = "fake", 0.05, True

    def __init__(self) -> None:
        self.sent: list = []

    def _frame(self):
        from edgedrive.web.sources import Frame

        return Frame(0.0, Image(stamp=0.0, data=np.zeros((48, 64, 3), np.uint8), encoding="bgr8"))

    def first(self):
        return self._frame()

    def command(self, cmd):
        self.sent.append(cmd)
        return cmd

    def step(self, cmd):
        return self._frame()

    def topdown(self):
        return None

    def close(self) -> None:
        pass


def _drive_session(cap: float):
    from edgedrive.web.drive_session import DriveSession

    clock = SimpleNamespace(t=10.0)
    source = FakeSource()
    session = DriveSession(
        source, TeleopMux(max_throttle=cap), clock=lambda: clock.t, throttle_cap=cap
    )
    return session, source, clock


def test_a_page_cannot_raise_the_throttle_cap_set_on_the_command_line():
    pytest.importorskip("starlette")
    s, source, clock = _drive_session(0.3)
    cid = s.connect()
    error = s.on_message(cid, json.dumps({"throttle": 1, "max_throttle": 1}))
    assert "above this session's limit 0.3" in error
    for _ in range(3):
        s.tick()
        clock.t += 0.05
    assert source.sent[-1].throttle == pytest.approx(0.3), source.sent[-3:]
    assert s.counts["capped_max_throttle"] == 1 and s.state()["throttle_cap"] == 0.3
    assert s.on_message(cid, json.dumps({"throttle": 1, "max_throttle": 0.1})) is None
    s.tick()
    assert source.sent[-1].throttle == pytest.approx(0.1)  # lowering works


@pytest.mark.parametrize("bad", [{"throttle": True}, {"throttle": "1"}, {"steering": "0.5"},
                                 {"max_throttle": True}])  # fmt: skip
def test_page_values_that_are_not_json_numbers_are_refused_and_counted(bad):
    pytest.importorskip("starlette")
    s, source, clock = _drive_session(1.0)
    cid = s.connect()
    assert s.on_message(cid, json.dumps({"throttle": 0.5})) is None
    error = s.on_message(cid, json.dumps(bad))
    assert error and "expected a number" in error, error
    assert s.counts["bad_messages"] == 1
    s.tick()
    assert source.sent[-1].throttle == 0.0  # a bad message is a stop


# --- 7. nodes never import from the current folder ----------------------------------------


def test_nodes_start_without_the_current_folder_on_sys_path(tmp_path):
    from edgedrive.ros.launch import NODE_ENTRY

    marker = tmp_path / "ran"
    (tmp_path / "yaml.py").write_text(f"open({str(marker)!r}, 'w').close()\nraise SystemExit(3)\n")
    # A PYTHONPATH with an empty entry (`export PYTHONPATH=$PYTHONPATH:x` with none before) is
    # the current folder again.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.environ.get("PYTHONPATH", ""), ""])}
    # The old way runs the planted module: the hazard is real here.
    old = subprocess.run(
        [sys.executable, "-m", "edgedrive.cli", "node", "--list"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert old.returncode == 3 and marker.exists()
    marker.unlink()
    new = subprocess.run(
        [sys.executable, "-c", NODE_ENTRY, "node", "--list"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert new.returncode == 0, new.stderr
    assert "line_follower" in new.stdout and not marker.exists()


def test_an_explicit_pythonpath_still_reaches_a_module_class_node(tmp_path):
    from edgedrive.ros.launch import NODE_ENTRY

    (tmp_path / "my_nodes.py").write_text("class Mine:\n    pass\n")
    code = NODE_ENTRY.replace(
        "from edgedrive.cli import main\nsys.exit(main(sys.argv[1:]))\n",
        "from edgedrive.ros.nodes import resolve\nprint(resolve('my_nodes:Mine').__name__)\n",
    )
    assert "resolve" in code
    path = os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])
    out = subprocess.run(
        [sys.executable, "-c", code], cwd="/", env={**os.environ, "PYTHONPATH": path},
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 0 and out.stdout.strip() == "Mine", out.stderr


# --- 8. no orphans: a killed node's children go with it -----------------------------------

STUBBORN = """
import signal, subprocess, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
print(f"child {child.pid}", flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (killed, not yet reaped by init) is not running.
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"


def test_a_node_that_ignores_sigint_is_killed_with_its_children(monkeypatch):
    import edgedrive.ros.launch as launch

    monkeypatch.setattr(launch, "node_command", lambda *a: [sys.executable, "-c", STUBBORN])
    profile = launch.LaunchProfile.model_validate(
        {"nodes": [{"name": "stubborn", "node": "m:C"}], "grace_s": 0.5}
    )
    out = io.StringIO()
    launcher = launch.Launcher(profile, out=out, stop_robot=lambda stops: [])
    launcher.start()
    child = None
    deadline = time.monotonic() + 30
    while child is None and time.monotonic() < deadline:
        for line in out.getvalue().splitlines():
            if line.startswith("[stubborn] child "):
                child = int(line.split()[-1])
        time.sleep(0.05)
    assert child is not None, out.getvalue()
    try:
        killed = launcher.stop("test")
        assert [r.spec.name for r in killed] == ["stubborn"], out.getvalue()
        deadline = time.monotonic() + 10
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child), "the node's child outlived the launcher"
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
