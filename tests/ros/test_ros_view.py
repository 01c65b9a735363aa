"""The view_bridge node over DDS: the robot's topics reach a Foxglove WebSocket client on
127.0.0.1, each decoded by its advertised schema, and the server closes with the node.

The test waits on states (messages decoded on the client), with deadlines far beyond what it
needs; rates are benchmarks/bench_view.py's.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import threading

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.types import Image, LaserScan, Odometry, Pose2D, Twist
from ros_support import domain_id, start_node, stop_node

pytestmark = pytest.mark.ros
pytest.importorskip("foxglove")

from view_support import ViewClient  # noqa: E402

LIMIT_S = 90.0
WANT = 3  # messages of each kind


def _url_port(proc: subprocess.Popen, lines: list[str]) -> int:
    """The port the node prints once it serves (port 0 asked: the OS picked it)."""
    for line in proc.stdout:
        lines.append(line)
        found = re.search(r"edgedrive view: serving ws://127\.0\.0\.1:(\d+)", line)
        if found:
            return int(found.group(1))
    raise AssertionError("view_bridge ended before serving:\n" + "".join(lines))


def _drain(proc: subprocess.Popen, lines: list[str]) -> threading.Thread:
    t = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    t.start()
    return t


def test_the_bridge_serves_the_robot_topics_and_closes_with_the_node():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Twist as TwistMsg
    from nav_msgs.msg import Odometry as OdomMsg
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image as ImageMsg
    from sensor_msgs.msg import LaserScan as ScanMsg
    from std_msgs.msg import String

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.interfaces import import_msgs
    from edgedrive.ros.msgs import rclpy_classes
    from edgedrive.ros.nodes.sign_detector import detections_to_msg
    from edgedrive.ros.qos import command_qos, sensor_qos
    from edgedrive.sim.world import load_world
    from edgedrive.types import Detection

    msgs = import_msgs().msg
    proc = start_node("view_bridge", "port:=0", "world:=signs_course")
    lines: list[str] = []
    try:
        port = _url_port(proc, lines)
        _drain(proc, lines)
        client = ViewClient(port)
        assert client.wait_for(lambda c: len(c.channels) >= 13, 30), client.topics()
        with ros_context(domain_id=domain_id()) as ctx:
            import rclpy

            node = rclpy.create_node("view_test_robot", context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            classes = rclpy_classes()
            pub = {
                "image": node.create_publisher(ImageMsg, "image_raw", sensor_qos()),
                "scan": node.create_publisher(ScanMsg, "scan", sensor_qos()),
                "odom": node.create_publisher(OdomMsg, "odom", command_qos()),
                "in": node.create_publisher(TwistMsg, "cmd_vel_in", command_qos()),
                "out": node.create_publisher(TwistMsg, "cmd_vel", command_qos()),
                "state": node.create_publisher(String, "collision_monitor/state", command_qos()),
                "diag": node.create_publisher(DiagnosticArray, "/diagnostics", command_qos()),
                "det": node.create_publisher(msgs.SignDetections, "detections", command_qos()),
                "truth": node.create_publisher(msgs.GroundTruth, "sim/ground_truth", command_qos()),
            }  # fmt: skip
            frame = np.full((544, 960, 3), 200, np.uint8)
            frame[:, 470:490] = 30
            n = [0]

            def publish_all() -> None:
                n[0] += 1
                t = node.get_clock().now().nanoseconds * 1e-9
                pub["truth"].publish(m.truth_to_msg(t, {
                    "x": 0.0, "y": 0.0, "yaw": 0.0, "line_visible": True,
                    "line_x_px": 480.0, "line_y_px": 112.0}, classes))  # fmt: skip
                pub["image"].publish(m.image_to_msg(Image(t, frame), classes))
                ranges = np.full(720, 2.0, np.float32)
                scan = LaserScan(t, -np.pi, np.pi - 2 * np.pi / 720, 2 * np.pi / 720, 0.1, 12.0,
                                 ranges)  # fmt: skip
                pub["scan"].publish(m.scan_to_msg(scan, classes))
                odom = Odometry(t, Pose2D(0.05 * n[0], 0.0, 0.0), 0.2, 0.0)
                pub["odom"].publish(m.odom_to_msg(odom, classes))
                pub["in"].publish(m.twist_to_msg(Twist(0.3, 0.1), classes))
                pub["out"].publish(m.twist_to_msg(Twist(0.15, 0.05), classes))
                state = {
                    "stamp": t,
                    "action": "slowdown",
                    "zone": "slow",
                    "ratio": 0.5,
                    "reason": "3 points in slow",
                    "min_range_m": 0.4,
                    "clamped": False,
                }
                pub["state"].publish(String(data=json.dumps(state)))
                status = DiagnosticStatus(
                    level=DiagnosticStatus.WARN,
                    name="/line_follower",
                    message="no frames",
                    hardware_id="edgedrive",
                    values=[KeyValue(key="received", value="7")],
                )
                pub["diag"].publish(DiagnosticArray(status=[status]))
                det = Detection(8, 0.93, 100.0, 120.0, 160.0, 180.0, label="stop")
                pub["det"].publish(detections_to_msg([det], m.header(t, "camera", classes), msgs))

            topics = ["/camera/image", "/camera/line", "/camera/signs", "/scan", "/odom", "/tf",
                      "/path", "/cmd_vel/in", "/cmd_vel/out", "/collision_monitor/state",
                      "/collision_monitor/zones", "/diagnostics", "/map"]  # fmt: skip

            def enough(c: ViewClient) -> bool:
                publish_all()  # DDS discovery takes a while: keep publishing until they arrive
                ex.spin_once(timeout_sec=0.03)
                return all(len(c.messages[t]) >= WANT for t in topics if t != "/map") and any(
                    e.id == "map/static" for s in c.messages["/map"] for e in s.entities
                )

            ok = client.wait_for(enough, LIMIT_S)
            got = {t: len(client.messages[t]) for t in topics}
            assert ok, (got, "".join(lines))
            node.destroy_node()

        img = client.messages["/camera/image"][-1]
        assert img.format == "jpeg" and img.data[:2] == b"\xff\xd8"
        line = client.messages["/camera/line"][-1]
        assert line.circles and line.circles[0].position.x == pytest.approx(480.0)
        assert line.circles[0].position.y == pytest.approx(112.0 + 160)  # originbot crop top
        signs = client.messages["/camera/signs"][-1]
        assert signs.texts[0].text.startswith("stop 0.93")
        assert [(p.x, p.y) for p in signs.points[0].points][0] == (100.0, 120.0)
        assert len(client.messages["/scan"][-1].ranges) == 720
        assert client.messages["/cmd_vel/in"][-1]["linear_x"] == pytest.approx(0.3)
        assert client.messages["/cmd_vel/out"][-1]["linear_x"] == pytest.approx(0.15)
        state = client.messages["/collision_monitor/state"][-1]
        assert state["action"] == "slowdown" and state["zone"] == "slow"
        statuses = [s for d in client.messages["/diagnostics"] for s in d["statuses"]]
        line_status = next(s for s in statuses if s["name"] == "/line_follower")
        assert line_status["level"] == 1 and line_status["values"] == {"received": "7"}
        scenes = client.messages["/map"]
        static = next(e for s in scenes for e in s.entities if e.id == "map/static")
        assert sorted(t.text for t in static.texts) == sorted(
            sg.class_name for sg in load_world("signs_course").signs
        )
        assert any(e.id == "map/moving" for s in scenes for e in s.entities)
        tf = client.messages["/tf"][-1]
        assert [t.child_frame_id for t in tf.transforms] == ["base_link", "laser"]

        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, "".join(lines)
        assert client.wait_for(lambda c: c.closed, 20), "the view outlived its node"
    finally:
        if proc.poll() is None:
            stop_node(proc)
