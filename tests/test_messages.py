"""Message conversions: pure functions over any message classes; the typestore only when used."""

from __future__ import annotations

import subprocess
import sys
from collections import defaultdict
from types import SimpleNamespace

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Pose2D, Twist

# Any mapping of type names to classes serves; SimpleNamespace stands in for rclpy's classes.
PLAIN = defaultdict(lambda: SimpleNamespace)


def test_conversions_round_trip_through_plain_classes():
    img = Image(1.25, np.arange(24, dtype=np.uint8).reshape(2, 4, 3), "bgr8", "cam")
    back = m.image_from_msg(m.image_to_msg(img, PLAIN))
    assert back.stamp == 1.25 and back.frame_id == "cam" and np.array_equal(back.data, img.data)

    scan = LaserScan(2.5, -1.0, 1.0, 0.5, 0.1, 8.0, np.array([1.0, np.inf, 2.0, np.nan, 3.0]))
    s = m.scan_from_msg(m.scan_to_msg(scan, PLAIN))
    assert (s.stamp, s.angle_min, s.range_max) == (2.5, -1.0, 8.0)
    assert np.array_equal(s.ranges, scan.ranges.astype(np.float32), equal_nan=True)

    assert m.twist_from_msg(m.twist_to_msg(Twist(0.2, -0.5), PLAIN)) == Twist(0.2, -0.5)
    assert m.car_from_msg(m.car_to_msg(3.0, CarCommand(0.1, 0.4), PLAIN)) == CarCommand(0.1, 0.4)

    odom = Odometry(4.0, Pose2D(1.0, -2.0, 0.75), 0.3, 0.1)
    o = m.odom_from_msg(m.odom_to_msg(odom, PLAIN))
    assert o.stamp == 4.0 and o.pose.yaw == pytest.approx(0.75) and o.linear_x == 0.3

    truth = m.truth_from_msg(m.truth_to_msg(5.0, {"x": 1.0, "y": 2.0, "yaw": 0.5}, PLAIN))
    assert truth["stamp"] == 5.0 and truth["x"] == 1.0 and truth["lap"] == 0


def test_from_msg_reads_attributes_only():
    # An rclpy message is just an object with these attributes.
    t = SimpleNamespace(sec=7, nanosec=500_000_000)
    msg = SimpleNamespace(
        header=SimpleNamespace(stamp=t, frame_id="odom"),
        pose=SimpleNamespace(
            pose=SimpleNamespace(
                position=SimpleNamespace(x=1.0, y=2.0, z=0.0),
                orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0),
            )
        ),
        twist=SimpleNamespace(
            twist=SimpleNamespace(
                linear=SimpleNamespace(x=0.2, y=0.0, z=0.0),
                angular=SimpleNamespace(x=0.0, y=0.0, z=-0.1),
            )
        ),
    )
    assert m.from_ros(m.ODOMETRY, msg) == Odometry(7.5, Pose2D(1.0, 2.0, 0.0), 0.2, -0.1)


def test_the_typestore_classes_give_the_same_messages():
    from edgedrive.data import bag_messages as bm

    store = bm.typestore()
    assert store is bm.typestore()  # built once
    msg = bm.odom_to_msg(Odometry(4.0, Pose2D(1.0, -2.0, 0.75), 0.3, 0.1))
    raw = store.serialize_cdr(msg, m.ODOMETRY)
    back = m.odom_from_msg(store.deserialize_cdr(raw, m.ODOMETRY))
    assert back == m.odom_from_msg(m.odom_to_msg(back, store.types))
    assert back.pose.x == 1.0 and back.angular_z == 0.1


def test_importing_the_message_modules_builds_no_typestore():
    code = (
        "import sys, edgedrive.messages, edgedrive.data.bag_messages as bm; "
        "print(any(k == 'rosbags' or k.startswith('rosbags.') for k in sys.modules)); "
        "print(bm.typestore.cache_info().currsize)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "0"]
