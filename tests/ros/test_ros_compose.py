"""Nodes composed into one process: the camera hands its frames to the line follower with no
DDS in between (ros/intra.py, runner.run_nodes, ``edgedrive node camera+line_follower``).

The hand-over's rules are checked without ROS (a fake node's guard condition); one test runs
the composed process over DDS and waits for states (commands, estimates), never for a time.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

from camera_support import jpeg, line_image
from edgedrive import messages as m
from edgedrive.cli import main
from edgedrive.ros.intra import FrameHandoff, LocalFrames
from edgedrive.types import Image
from ros_support import Harness, domain_id, node_env, start_node, stop_node, with_harness


class FakeGuard:
    def __init__(self, callback) -> None:
        self.callback = callback
        self.triggered = 0

    def trigger(self) -> None:
        self.triggered += 1


class FakeNode:
    def __init__(self) -> None:
        self.guards: list[FakeGuard] = []

    def create_guard_condition(self, callback) -> FakeGuard:
        self.guards.append(FakeGuard(callback))
        return self.guards[-1]


def _image(stamp: float = 1.0) -> Image:
    return Image(stamp=stamp, data=np.zeros((4, 6, 3), np.uint8), encoding="bgr8")


def test_frames_reach_the_consumers_of_their_topic_only_and_read_only():
    hub = FrameHandoff()
    hub.offer("/image_raw", "/camera")
    assert hub.producer("/image_raw") == "/camera" and hub.producer("/other") is None
    got: list[Image] = []
    other: list[Image] = []
    hub.subscribe("/image_raw", LocalFrames(FakeNode(), got.append))
    hub.subscribe("/other", LocalFrames(FakeNode(), other.append))
    img = _image()
    assert hub.publish("/image_raw", img) == 1
    assert got == [img] and other == []
    assert not got[0].data.flags.writeable  # one array shared by every consumer
    with pytest.raises(ValueError, match="already offered in this process by /camera"):
        hub.offer("/image_raw", "/camera2")
    hub.offer("/image_raw", "/camera")  # the same node again is no conflict


def test_a_consumer_that_raises_is_closed_and_its_error_reaches_the_executor():
    node = FakeNode()
    calls = []

    def broken(img: Image) -> None:
        calls.append(img.stamp)
        raise RuntimeError("a bug in the follower")

    hub = FrameHandoff()
    hub.subscribe("/image_raw", LocalFrames(node, broken))
    hub.publish("/image_raw", _image(1.0))  # the camera's thread is not the one that fails
    hub.publish("/image_raw", _image(2.0))
    assert calls == [1.0]  # closed after its error: no frame answered after a crash
    (guard,) = node.guards
    assert guard.triggered == 1
    with pytest.raises(RuntimeError, match="a bug in the follower"):
        guard.callback()  # what the executor runs: the runner's crash path, every node stopped


def test_close_waits_for_the_frame_being_handled_and_hands_over_nothing_after():
    hub = FrameHandoff()
    inside, release = threading.Event(), threading.Event()
    handled: list[float] = []

    def slow(img: Image) -> None:
        inside.set()
        release.wait(10)
        handled.append(img.stamp)

    hub.subscribe("/image_raw", LocalFrames(FakeNode(), slow))
    camera = threading.Thread(target=hub.publish, args=("/image_raw", _image(1.0)))
    camera.start()
    assert inside.wait(10)
    closed = threading.Event()
    closer = threading.Thread(target=lambda: (hub.close(), closed.set()))
    closer.start()
    assert not closed.wait(0.2)  # still handling frame 1: a stop now could precede its command
    release.set()
    camera.join(10)
    closer.join(10)
    assert closed.is_set() and handled == [1.0]
    assert hub.publish("/image_raw", _image(2.0)) == 0 and handled == [1.0]


def test_node_names_must_be_composable(capsys):
    assert main(["node", "camera+camera"]) != 0
    assert "each node once" in capsys.readouterr().err
    assert main(["node", "camera+"]) != 0
    assert "NODE+NODE" in capsys.readouterr().err
    assert main(["node", "camera+pilot+car_driver"]) != 0
    assert "run car_driver as a process of its own" in capsys.readouterr().err
    assert main(["node", "camera+line_follower", "--help"]) == 0
    out = capsys.readouterr().out
    assert "edgedrive node camera:" in out and "edgedrive node line_follower:" in out


def test_a_profile_composes_nodes_but_never_a_motor_driver(tmp_path: Path):
    import yaml

    from edgedrive.config import ConfigError
    from edgedrive.ros.check.needs import node_ports
    from edgedrive.ros.launch import load_profile, node_command, write_params

    path = tmp_path / "p.yaml"
    path.write_text(
        "nodes:\n  - name: vision\n    node: camera+line_follower\n"
        "    parameters: {source: /dev/video0, threshold: 60.0}\n"
        "    remap: {image_raw: /cam/image_raw}\n"
    )
    _, profile = load_profile(path)
    (spec,) = profile.nodes
    assert spec.members == ["camera", "line_follower"]
    cmd = " ".join(node_command(spec, write_params(spec, tmp_path), use_sim_time=False))
    assert "node camera+line_follower --ros-args --params-file" in cmd and "__node" not in cmd
    assert "-r image_raw:=/cam/image_raw" in cmd  # both nodes: the camera's topic is theirs
    params = yaml.safe_load((tmp_path / "vision.yaml").read_text())
    assert params == {"/**": {"ros__parameters": {"source": "/dev/video0", "threshold": 60.0}}}
    names = {port.name for port in node_ports(spec)}
    assert {"image_raw", "cmd_vel"} <= names  # the camera's and the follower's topics
    bad_entries = (("camera+diff_driver", "process of its own"), ("camera+camera", "once"))
    for bad, why in bad_entries:
        path.write_text(f"nodes:\n  - {{name: v, node: '{bad}'}}\n")
        with pytest.raises(ConfigError, match=why):
            load_profile(path)


@pytest.mark.ros
def test_up_runs_a_composed_process_and_stops_it(tmp_path: Path):
    import io

    from edgedrive.ros.launch import Launcher, LaunchProfile

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(4):
        (folder / f"{i:04d}.jpg").write_bytes(jpeg(line_image(col=480 + i)))
    profile = LaunchProfile.model_validate({"nodes": [{
        "name": "vision", "node": "camera+line_follower",
        "parameters": {"source": str(folder), "rate": 20.0, "loop": True},
    }]})  # fmt: skip
    out = io.StringIO()
    launcher = Launcher(profile, env=node_env(), out=out, stop_robot=lambda stops: [])

    def run(h: Harness) -> None:
        launcher.start()
        assert h.spin_until(lambda: any(c.linear_x > 0 for _, c in h.log), timeout=90), (
            out.getvalue()[-3000:]
        )
        launcher.stop("test over")

    with_harness(run)
    text = out.getvalue()
    assert "frames handed over in process from /camera (no DDS)" in text, text[-3000:]
    assert "[vision] [final] line_follower:" in text and launcher.running[0].exit_code == 0


def _run_composed(proc, run) -> str:
    """``run(harness)`` beside the composed node process ``proc``, then stop it: its output,
    after checking that it exited 0 and took its frames in process."""
    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert "frames handed over in process from /camera (no DDS)" in out
    return out


@pytest.mark.ros
def test_a_composed_camera_drives_the_line_follower_with_no_dds_between_them(tmp_path: Path):
    from geometry_msgs.msg import PointStamped

    from edgedrive.ros.qos import command_qos

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(8):  # the line right of the middle: its estimates say whose frames they are
        (folder / f"{i:04d}.jpg").write_bytes(jpeg(line_image(col=700 + i)))
    proc = start_node(
        "camera+line_follower", f"source:={folder}", "rate:=20.0", "loop:=true",
        "controller:=pursuit",
    )  # fmt: skip
    estimates: list[tuple[float, float]] = []

    def run(h: Harness) -> None:
        h.node.create_subscription(
            PointStamped, "line/estimate",
            lambda e: estimates.append((m.stamp_of(e.header), e.point.x)), command_qos(),
        )  # fmt: skip
        # Frames of another publisher on image_raw (a line on the left) are not the
        # composed follower's input: it listens to its own camera alone.
        assert h.spin_until(
            lambda: len(estimates) >= 20 and any(c.linear_x > 0 for _, c in h.log),
            timeout=90,
            every=lambda: h.send_frame(line_image(col=150)),
        ), f"estimates {len(estimates)}, commands {len(h.log)}"

    out = _run_composed(proc, run)
    xs = [x for _, x in estimates]
    assert all(math.isfinite(x) and x > 600 for x in xs), xs[:10]
    stamps = [s for s, _ in estimates]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))  # one answer a frame
    assert "[final] camera:" in out and "[final] line_follower:" in out


@pytest.mark.ros
def test_a_frame_handed_over_at_once_finds_the_follower_whole(monkeypatch):
    """The camera's thread may hand a frame over the moment the follower subscribes, before
    its executor spins: the follower subscribes last in its constructor (a frame that came
    mid-construction crashed it: 'no attribute stamps')."""
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.intra import handoff
    from edgedrive.ros.nodes.line_follower import LineFollowerNode

    consumers: list[LocalFrames] = []

    def subscribe_and_deliver(self, topic, consumer):
        consumers.append(consumer)
        consumer.deliver(Image(stamp=1.0, data=line_image(), encoding="bgr8"))

    monkeypatch.setattr(FrameHandoff, "subscribe", subscribe_and_deliver)
    with ros_context(domain_id=domain_id()) as ctx:
        handoff(ctx).offer("/image_raw", "/a_camera")
        node = LineFollowerNode(ctx)
        try:
            (consumer,) = consumers
            assert consumer.error is None, repr(consumer.error)
            assert node.telemetry.snapshot()["processed"] == 1
        finally:
            node.close()


@pytest.mark.ros
def test_a_composed_camera_hands_its_frames_to_the_sign_detector(tmp_path: Path):
    """The detector takes the camera's frames in process and still detects in its own
    worker: each detection carries a frame's capture stamp and frame_id; frames another
    process publishes on image_raw are not its input."""
    import cv2

    from edgedrive.ros.interfaces import import_msgs
    from edgedrive.ros.qos import command_qos
    from edgedrive.signs import SIGN_CLASSES
    from ultralytics_models import yolo_model, yolo_rows

    stop = SIGN_CLASSES.index("stop")
    raw = yolo_rows([[100, 120, 160, 180]], [stop], [0.9], len(SIGN_CLASSES), "v8")
    model = yolo_model(tmp_path / "best.onnx", raw, dict(enumerate(SIGN_CLASSES)))
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(4):
        cv2.imwrite(str(folder / f"{i:04d}.png"), np.full((150, 300, 3), 100 + i, np.uint8))
    proc = start_node(
        "camera+sign_detector", f"source:={folder}", "rate:=20.0", "loop:=true",
        "camera:=turtlebot4_yolo", "frame_id:=composed_cam", f"model:={model}",
    )  # fmt: skip
    got: list = []

    def run(h: Harness) -> None:
        msgs = import_msgs().msg
        h.node.create_subscription(msgs.SignDetections, "detections", got.append, command_qos())
        other = np.full((150, 300, 3), 7, np.uint8)
        assert h.spin_until(lambda: len(got) >= 10, 90, lambda: h.send_frame(other)), len(got)

    _run_composed(proc, run)
    assert {d.header.frame_id for d in got} == {"composed_cam"}  # never the harness's frames
    assert all(d.detections and d.detections[0].class_id == stop for d in got)
    stamps = [m.stamp_of(d.header) for d in got]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))


@pytest.mark.ros
def test_a_composed_camera_drives_the_pilot(tmp_path: Path):
    """camera+pilot (the Donkey car's camera and pilot in one process): the pilot steers
    from the camera's frames (a line on the left: steering > 0), never from the harness's
    (a line on the right), and stops with a zero command."""
    import cv2

    from edgedrive.ros.interfaces import import_msgs
    from edgedrive.ros.qos import command_qos
    from pilot_models import line_pilot
    from ros_pilot_support import line_frame

    model = line_pilot(tmp_path / "pilot.onnx", throttle=0.2)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i:04d}.png"), line_frame(left=True))
    proc = start_node(
        "camera+pilot", f"source:={folder}", "rate:=20.0", "loop:=true",
        "camera:=donkey_160x120", f"model:={model}", "cmd_type:=car",
        "teleop_required:=false",
    )  # fmt: skip
    got: list = []

    def run(h: Harness) -> None:
        msgs = import_msgs().msg
        h.node.create_subscription(
            msgs.CarCommand, "cmd_car", lambda c: got.append(m.car_from_msg(c)), command_qos()
        )
        right = line_frame(left=False)
        assert h.spin_until(
            lambda: sum(c.throttle > 0 for c in got) >= 10, 90, lambda: h.send_frame(right)
        ), got[-5:]

    _run_composed(proc, run)
    moving = [c for c in got if c.throttle > 0]
    assert all(c.steering > 0.1 for c in moving), moving[:10]  # the camera's line, on the left
