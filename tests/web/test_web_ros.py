"""``edgedrive drive --ros``'s adapter (web/ros_source.py) over DDS on loopback: frames in from
an image topic, the mux's command out on cmd_vel, a zero Twist on close, a dead camera hidden
from the pilot. Runs only under tools/loopback-only (tests/ros_support.py)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.types import CarCommand, Image
from ros_support import domain_id

pytestmark = pytest.mark.ros


def test_ros_source_publishes_commands_reads_frames_and_stops_on_close():
    import rclpy
    from geometry_msgs.msg import Twist as TwistMsg
    from rclpy.executors import SingleThreadedExecutor

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.msgs import message_class, rclpy_classes
    from edgedrive.ros.qos import command_qos, sensor_qos
    from edgedrive.web.ros_source import RosSource

    src = RosSource("/image_raw", "/cmd_vel", max_speed=0.3, max_turn=1.5, domain_id=domain_id())
    got: list[tuple[float, float]] = []
    with ros_context(domain_id=domain_id()) as ctx:
        node = rclpy.create_node("fake_robot", context=ctx)
        classes = rclpy_classes()
        node.create_subscription(
            TwistMsg, "/cmd_vel", lambda t: got.append((t.linear.x, t.angular.z)), command_qos()
        )
        cam = node.create_publisher(message_class(m.IMAGE), "/image_raw", sensor_qos())
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        frame = np.full((120, 160, 3), 90, np.uint8)
        deadline = time.monotonic() + 10.0
        seen = None
        while time.monotonic() < deadline and not (got and seen is not None):
            cam.publish(m.image_to_msg(Image(stamp=1.0, data=frame), classes))
            f = src.step(CarCommand(steering=0.5, throttle=1.0))
            if f.image is not None:
                seen = f.image
            ex.spin_once(timeout_sec=0.05)
        assert got and got[-1] == pytest.approx((0.3, 0.75))
        assert seen is not None and seen.data.shape == (120, 160, 3)
        # The camera stops: after image_timeout_s no frame is handed on (a pilot cannot drive).
        time.sleep(src.image_timeout_s + 0.1)
        assert src.step(CarCommand(0.0, 0.0)).image is None
        n = len(got)
        src.close()
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and (len(got) <= n or got[-1] != (0.0, 0.0)):
            ex.spin_once(timeout_sec=0.05)
        assert got[-1] == (0.0, 0.0)
        node.destroy_node()
