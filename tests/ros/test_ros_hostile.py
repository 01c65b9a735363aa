"""Hostile and careless input over DDS (issue 28, section 1): each case gives a stop, a clamp
or one clear line, and the node lives on.

Each node runs as its own process; this test process plays the lidar, the camera and the
planner and listens on ``cmd_vel`` and ``/diagnostics``. Waits are on states (a command seen,
a process ended), bounded; the bounds are the slack of a loaded 2-core machine.
"""

from __future__ import annotations

import io
import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from test_hostile_robot import bomb_jpeg

from edgedrive import messages as m
from edgedrive.types import LaserScan, Twist
from ros_support import Harness, node_env, start_node, stop_node, with_harness

pytestmark = pytest.mark.ros

TESTS = str(Path(__file__).parents[1])
MAX_LINEAR, MAX_ANGULAR = 0.5, 2.0


def _until(h: Harness, cond: Callable[[], bool], limit_s: float, every=None) -> bool:
    """Spin (calling ``every`` at 30 Hz) until ``cond()`` or ``limit_s``; whether it held."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        h.spin(0.05, every)
        if cond():
            return True
    return False


def _moving_since(h: Harness, t: float) -> list[Twist]:
    return [c for tt, c in h.log if tt >= t and (c.linear_x != 0.0 or c.angular_z != 0.0)]


def _moving_after_stop(h: Harness, t: float) -> list[Twist] | None:
    """The moving commands heard after the first stop heard since ``t`` (None: no stop yet).
    A node answers in order, so a command still on its way at ``t`` (a loaded machine) is not
    counted against the stop: what counts is that nothing moves once it has stopped."""
    stop = Twist(0.0, 0.0)
    k = next((i for i, (tt, c) in enumerate(h.log) if tt >= t and c == stop), None)
    return None if k is None else [c for _, c in h.log[k:] if c != stop]


def _scan(h: Harness, stamp: float, range_m: float = 3.0, **geometry: float) -> None:
    n = 720
    fields = {
        "angle_min": -np.pi,
        "angle_max": np.pi - 2 * np.pi / n,
        "angle_increment": 2 * np.pi / n,
        **geometry,
    }
    scan = LaserScan(
        stamp=stamp, range_min=0.1, range_max=12.0, ranges=np.full(n, range_m, np.float32), **fields
    )
    h.scan.publish(m.scan_to_msg(scan, h.classes))


def _diagnostics(h: Harness) -> dict[str, int]:
    """The latest /diagnostics counters of every node heard, merged (dropped.*, count.*)."""
    from diagnostic_msgs.msg import DiagnosticArray

    if not hasattr(h, "diag"):
        h.diag = {}

        def on_diag(arr) -> None:
            for st in arr.status:
                for kv in st.values:
                    if kv.key.startswith(("dropped.", "count.")):
                        h.diag[kv.key] = max(h.diag.get(kv.key, 0), int(kv.value))

        h.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    return h.diag


def test_the_collision_monitor_is_not_fooled_by_clocks_nonsense_commands_or_bad_geometry():
    proc = start_node(
        "collision_monitor",
        "profile:=front_sector",
        "watchdog_period:=0.05",
        f"max_linear:={MAX_LINEAR}",
        f"max_angular:={MAX_ANGULAR}",
    )

    def run(h: Harness) -> None:
        diag = _diagnostics(h)
        fast = m.twist_to_msg(Twist(0.2, 0.0), h.classes)

        def true_scans() -> None:
            _scan(h, h.now())
            h.cmd_in.publish(fast)

        t = time.monotonic()
        assert _until(h, lambda: _moving_since(h, t), 30.0, true_scans), "never drove"

        # 3. Nonsense commands are clamped to the limits, never forwarded.
        crazy = [Twist(1e308, 0.0), Twist(1e9, -1e9), Twist(-1e9, 1e9)]

        def crazy_cmds() -> None:
            _scan(h, h.now())
            for c in crazy:
                h.cmd_in.publish(m.twist_to_msg(c, h.classes))

        t = time.monotonic()
        h.spin(0.5, crazy_cmds)
        h.spin(0.1)
        out = _moving_since(h, t)
        assert out, "no command passed the clamp"
        assert all(abs(c.linear_x) <= MAX_LINEAR and abs(c.angular_z) <= MAX_ANGULAR for c in out)
        assert max(abs(c.linear_x) for c in out) == pytest.approx(MAX_LINEAR), out[:3]

        # 1. The lidar's clock is 10 s ahead, then it dies: nothing drives on its scans.
        def ahead_scans() -> None:
            _scan(h, h.now() + 10.0)
            h.cmd_in.publish(fast)

        t = time.monotonic()
        h.spin(1.5, ahead_scans)
        h.spin(1.0, lambda: h.cmd_in.publish(fast))  # the lidar is dead, the planner is not
        late = _moving_after_stop(h, t)
        assert late == [], f"commands passed on scans 10 s ahead: {late and late[:3]}"

        # One clear scan an hour ahead, then true scans with an obstacle at 0.15 m.
        t = time.monotonic()
        assert _until(h, lambda: _moving_since(h, t), 10.0, true_scans)

        def blocked() -> None:
            _scan(h, h.now(), range_m=0.15)
            h.cmd_in.publish(fast)

        _scan(h, h.now() + 3600.0)
        t = time.monotonic()
        h.spin(1.0, blocked)
        late = _moving_after_stop(h, t)
        assert late == [], f"commands passed an obstacle at 0.15 m: {late and late[:3]}"

        # A scan whose angles cannot be placed hides nothing: it stops like a stale one.
        t = time.monotonic()
        assert _until(h, lambda: _moving_since(h, t), 10.0, true_scans)

        def misplaced() -> None:
            _scan(h, h.now(), range_m=0.15, angle_min=1e30)
            h.cmd_in.publish(fast)

        t = time.monotonic()
        h.spin(1.0, misplaced)
        late = _moving_after_stop(h, t)
        assert late == [], f"commands passed a scan with angle_min 1e30: {late and late[:3]}"
        assert h.states and h.states[-1]["action"] == "bad_scan", h.states[-1:]
        want = ("dropped.future_stamp", "dropped.bad_scan", "count.clamped")
        assert _until(h, lambda: all(diag.get(k, 0) > 0 for k in want), 5.0, misplaced), diag

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert "scan dropped (future_stamp)" in out and "scan dropped (bad_scan)" in out, out


def test_empty_broken_and_huge_frames_are_stops_and_the_line_follower_lives_on():
    # image_timeout:=1 is an integer for a float parameter: taken.
    proc = start_node("line_follower", "controller:=pd", "image_timeout:=1")

    def run(h: Harness) -> None:
        from sensor_msgs.msg import CompressedImage

        jpeg = h.node.create_publisher(CompressedImage, "image_raw/compressed", 10)
        diag = _diagnostics(h)

        def compressed(data: bytes) -> None:
            msg = CompressedImage(format="bgr8; jpeg compressed bgr8", data=data)
            msg.header = m.header(h.now(), "camera", h.classes)
            jpeg.publish(msg)

        bad_frames = {
            "nv12 0x0": lambda: h.send_raw_frame("nv12", 0, 0, 0, b""),
            "empty jpeg": lambda: compressed(b""),
            "16000x16000 jpeg": lambda: compressed(bomb_jpeg()),
        }
        for name, send in bad_frames.items():
            t0 = time.monotonic()
            assert _until(h, lambda t0=t0: _moving_since(h, t0), 30.0, h.send_frame), name
            t = time.monotonic()
            h.spin(0.5, send)
            assert proc.poll() is None, f"{name} killed the node"
            late = _moving_after_stop(h, t)
            assert late == [], f"{name}: commands moved the robot: {late and late[:3]}"
            assert h.log and h.log[-1][1] == Twist(0.0, 0.0), name
        t = time.monotonic()
        assert _until(h, lambda: _moving_since(h, t), 10.0, h.send_frame), "good frames: idle"
        # Counted by reason (the log lines are throttled: one per 2 s).
        want = ("dropped.bad_image", "dropped.bad_jpeg", "dropped.too_large")
        assert _until(h, lambda: all(diag.get(k, 0) > 0 for k in want), 5.0), diag

    try:
        with_harness(run)
        status = Path(f"/proc/{proc.pid}/status").read_text()
        peak_kb = int(next(ln for ln in status.splitlines() if ln.startswith("VmHWM")).split()[1])
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert "frame dropped (bad_image)" in out, out
    # Decoding 16000x16000 px would take 768 MB on its own.
    print(f"line_follower peak resident memory after the frames: {peak_kb / 1024:.0f} MB")
    assert peak_kb < 600_000, f"peak resident memory {peak_kb / 1024:.0f} MB"


@pytest.mark.parametrize(
    "node, param, shown",
    [
        ("line_follower", "image_timeout:=.nan", "image_timeout must be a number in [0.01, 10] s"),
        ("line_follower", "image_timeout:=1e308", "image_timeout must be a number in [0.01, 10] s"),
        ("line_follower", "watchdog_period:=1e9", "watchdog_period must be a number in"),
        ("collision_monitor", "cmd_timeout:=.nan", "cmd_timeout must be a number in"),
        ("collision_monitor", "cmd_timeout:=.inf", "cmd_timeout must be a number in [0.01, 10] s"),
    ],
)
def test_a_timeout_that_would_disable_a_stop_refuses_to_start(node, param, shown):
    proc = start_node(node, param)
    code, out = stop_node(proc, sig=None)  # it must end by itself
    assert code != 0 and f"{node}: parameter {shown}" in out, out
    assert "unexpected error" not in out, out


def test_up_never_imports_from_the_current_folder(tmp_path, monkeypatch):
    from edgedrive.ros.launch import Launcher, LaunchProfile

    marker = tmp_path / "ran"
    (tmp_path / "yaml.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.chdir(tmp_path)  # the user's folder: their profile, and a yaml.py beside it
    profile = LaunchProfile.model_validate(
        {"nodes": [{"name": "talker", "node": "ros_test_nodes:Talker"}], "grace_s": 5.0}
    )
    # module:Class nodes of your own come from an explicit PYTHONPATH.
    env = node_env(PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]))
    out = io.StringIO()
    launcher = Launcher(profile, env=env, out=out, stop_robot=lambda stops: [])
    stop = threading.Event()
    done: list[int] = []
    runner = threading.Thread(target=lambda: done.append(launcher.run(stop)))
    runner.start()
    end = time.monotonic() + 60
    while "talker up" not in out.getvalue() and runner.is_alive() and time.monotonic() < end:
        time.sleep(0.05)
    stop.set()
    runner.join(timeout=30)
    assert done == [0], out.getvalue()
    assert "[talker] talker up" in out.getvalue()
    assert not marker.exists(), "a yaml.py in the current folder ran in a node"


def test_the_predict_service_answers_empty_broken_and_huge_images_with_zero(tmp_path):
    from test_ros_pilot import _service_in_process

    from pilot_models import line_pilot

    model = line_pilot(tmp_path / "pilot.onnx", throttle=0.3)  # a 160x120 camera
    ctx_manager, cls, srv = _service_in_process(model, "gc_freeze:=false")
    images = {"bad_image": [b"", b"\xff\xd8\xff", bytes(629)], "too_large": [bomb_jpeg()]}
    with ctx_manager as ctx:
        node = cls(ctx)
        try:
            for data in (d for group in images.values() for d in group):
                req = srv.PredictCommand.Request()
                req.image.format = "jpeg"
                req.image.data = data
                cmd = node._on_request(req, srv.PredictCommand.Response()).commands
                assert (cmd.x, cmd.y) == (0.0, 0.0), data[:8]
            dropped = dict(node.telemetry.dropped)
        finally:
            node.close()
    assert dropped == {k: len(v) for k, v in images.items()}, dropped


def _bad_frame_msgs() -> dict[str, list]:
    """Bad frames by the reason a node counts them: raw Images and CompressedImages."""
    from sensor_msgs.msg import CompressedImage
    from sensor_msgs.msg import Image as ImageMsg

    def raw(encoding: str, h: int, w: int, step: int, data: bytes):
        return ImageMsg(encoding=encoding, height=h, width=w, step=step, data=data)

    def jpeg(data: bytes):
        return CompressedImage(format="bgr8; jpeg compressed bgr8", data=data)

    return {
        "bad_image": [raw("nv12", 0, 0, 0, b""), raw("nv12", 120, 160, 160, bytes(10))],
        "bad_jpeg": [jpeg(b""), jpeg(bytes(629))],
        "too_large": [jpeg(bomb_jpeg()), raw("bgr8", 16000, 16000, 48000, b"")],
    }


def _feed(node, frames: dict[str, list], after_each=None) -> None:
    """Each frame to the node's callback; ``after_each(n)`` after the n-th."""
    from sensor_msgs.msg import CompressedImage

    n = 0
    for msgs in frames.values():
        for msg in msgs:
            (node._on_jpeg if isinstance(msg, CompressedImage) else node._on_image)(msg)
            n += 1
            if after_each is not None:
                after_each(n)


def _dropped_reach(node, n: int, timeout_s: float = 30.0) -> None:
    """Wait until ``node`` has counted ``n`` dropped frames (a bound for a loaded machine)."""
    end = time.monotonic() + timeout_s
    while sum(node.telemetry.dropped.values()) < n and time.monotonic() < end:
        time.sleep(0.005)


def test_the_pilot_and_sign_detector_nodes_count_bad_frames_and_live_on(tmp_path):
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.nodes.pilot import CAR_STOP, PilotNode
    from edgedrive.ros.nodes.sign_detector import SignDetectorNode
    from pilot_models import line_pilot
    from ros_support import domain_id
    from ultralytics_models import edgedrive_model

    frames = _bad_frame_msgs()
    want = {k: len(v) for k, v in frames.items()}
    pilot = line_pilot(tmp_path / "pilot.onnx", throttle=0.3)
    args = ["--ros-args", "-p", f"model:={pilot}", "-p", "teleop_required:=false"]
    with ros_context(args, domain_id=domain_id()) as ctx:
        node = PilotNode(ctx)
        sent: list = []
        node.publish = sent.append  # what would go to the motors
        try:
            _feed(node, frames)
            assert dict(node.telemetry.dropped) == want
            assert sent == [CAR_STOP] * sum(want.values())  # each one answered with a stop
        finally:
            node.close()
    detector = edgedrive_model(tmp_path / "signs.onnx")
    with ros_context(["--ros-args", "-p", f"model:={detector}"], domain_id=domain_id()) as ctx:
        node = SignDetectorNode(ctx)
        published: list = []
        node.pub.publish = published.append
        try:
            # One at a time: the detector's worker keeps only the newest frame, and one
            # replaced before it was looked at would count as superseded instead.
            _feed(node, frames, after_each=lambda n: _dropped_reach(node, n))
            assert dict(node.telemetry.dropped) == want and published == []
        finally:
            node.close()


def test_a_parameter_set_while_running_is_held_to_the_same_range():
    from rclpy.parameter import Parameter

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.nodes.line_follower import LineFollowerNode
    from ros_support import domain_id

    args = ["--ros-args", "-p", "image_timeout:=1", "-p", "threshold:=45"]
    with ros_context(args, domain_id=domain_id()) as ctx:
        node = LineFollowerNode(ctx)
        try:
            # Integers for floats, taken as floats (what ros2 param get shows too).
            assert node.params["image_timeout"] == 1.0 and node.params["threshold"] == 45.0
            assert node.node.get_parameter("image_timeout").value == 1.0
            for bad in (math.nan, 1e9, "fast"):
                (result,) = node.node.set_parameters([Parameter("watchdog_period", value=bad)])
                assert not result.successful and "watchdog_period" in result.reason, result
            (result,) = node.node.set_parameters([Parameter("watchdog_period", value=0.1)])
            assert result.successful, result.reason
        finally:
            node.close()
