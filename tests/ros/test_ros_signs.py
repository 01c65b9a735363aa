"""The sign detector node over DDS: frames in, edgedrive_msgs/SignDetections out, bad frames counted."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.signs import SIGN_CLASSES
from ros_support import start_node, stop_node, with_harness
from ultralytics_models import yolo_model, yolo_rows

pytestmark = pytest.mark.ros


def test_detections_of_each_frame_come_out_with_its_header(tmp_path):
    stop = SIGN_CLASSES.index("stop")
    raw = yolo_rows([[100, 120, 160, 180]], [stop], [0.9], len(SIGN_CLASSES), "v8")
    model = yolo_model(tmp_path / "best.onnx", raw, dict(enumerate(SIGN_CLASSES)))
    proc = start_node("sign_detector", f"model:={model}")
    got: list = []

    def run(h) -> None:
        from edgedrive.ros.interfaces import import_msgs
        from edgedrive.ros.qos import command_qos

        msgs = import_msgs().msg
        h.node.create_subscription(msgs.SignDetections, "detections", got.append, command_qos())
        frame = np.full((150, 300, 3), 128, np.uint8)
        assert h.spin_until(lambda: len(got) >= 10, 60.0, lambda: h.send_frame(frame)), got
        quiet = {"n": -1, "since": 0.0}

        def settled() -> bool:  # no message for 0.5 s: none still on its way
            if len(got) != quiet["n"]:
                quiet.update(n=len(got), since=time.monotonic())
            return time.monotonic() - quiet["since"] >= 0.5

        h.spin_until(settled, 30.0)
        n_good = len(got)
        h.spin(0.5, lambda: h.send_raw_frame("bgr8", 150, 300, 900, bytes(100)))
        quiet["n"] = -1
        h.spin_until(settled, 30.0)
        assert len(got) == n_good  # a frame that cannot be read gets no message

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert got, f"no detections message: {out}"
    d = got[-1].detections
    assert [x.class_name for x in d] == ["stop"] and d[0].class_id == stop
    assert d[0].score == pytest.approx(0.9, abs=1e-6)
    # Boxes in px of the 300x150 frame: the model's 320x320 letterbox undone.
    assert 0 <= d[0].x_min < d[0].x_max <= 300 and 0 <= d[0].y_min < d[0].y_max <= 150
    assert got[-1].header.stamp.sec > 0  # the frame's own header
    assert "frame dropped (bad_image)" in out


def _odom_msg(h, x: float):
    from edgedrive.types import Odometry, Pose2D

    odom = Odometry(stamp=h.now(), pose=Pose2D(x, 0.0, 0.0), linear_x=0.2, angular_z=0.0)
    return m.odom_to_msg(odom, h.classes)


def test_sign_controller_cruises_holds_when_the_monitor_stops_it_and_stops_on_sigterm():
    from edgedrive.control.sign_config import load_sign_config

    cruise = load_sign_config("turtlebot4_yolo").default_speed_mps
    proc = start_node("sign_controller")
    out_cmds: list = []
    sent: list[bool] = []

    def run(h) -> None:
        import json

        from geometry_msgs.msg import Twist as TwistMsg
        from nav_msgs.msg import Odometry as OdomMsg
        from std_msgs.msg import String

        from edgedrive.ros.interfaces import import_msgs
        from edgedrive.ros.qos import command_qos

        msgs = import_msgs().msg
        det_pub = h.node.create_publisher(msgs.SignDetections, "detections", command_qos())
        odom_pub = h.node.create_publisher(OdomMsg, "odom", command_qos())
        state_pub = h.node.create_publisher(String, "collision_monitor/state", command_qos())
        h.node.create_subscription(
            TwistMsg, "cmd_vel_in", lambda c: out_cmds.append(m.twist_from_msg(c)), command_qos()
        )
        x = [0.0]

        def tick() -> None:
            x[0] += 0.2 / 30
            odom_pub.publish(_odom_msg(h, x[0]))
            det_pub.publish(msgs.SignDetections(header=m.header(h.now(), "camera", h.classes)))

        h.spin(5.0, tick)
        assert out_cmds and out_cmds[-1].linear_x == pytest.approx(cruise), out_cmds[-3:]
        state_pub.publish(String(data=json.dumps({"action": "stop", "ratio": 0.0})))
        h.spin(0.5, tick)  # held: it proposes the stopped command again, not a new state
        assert out_cmds[-1].linear_x == pytest.approx(cruise)
        proc.send_signal(signal.SIGTERM)
        sent.append(True)
        h.spin(1.5)
        assert out_cmds[-1].linear_x == 0.0 and out_cmds[-1].angular_z == 0.0

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc, sig=None if sent else signal.SIGTERM)
    assert code == 0, out
