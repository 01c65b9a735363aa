"""The line follower's estimate in the live view: ``line/estimate`` and ``line/crop`` over DDS,
drawn by view_bridge on the camera channel, decoded by a Foxglove WebSocket client on 127.0.0.1.

The follower runs the OAK-D preview profile (250x250 px, crop rows 74..176) while the bridge
keeps its default camera (originbot_x3, rows 160..384 of 960 px): the band the client sees
can only be the follower's own crop. Waits on states (messages decoded), never on sleeps.
"""

from __future__ import annotations

import math
import signal
import threading

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.types import Image
from ros_support import domain_id, start_node, stop_node

pytestmark = pytest.mark.ros
pytest.importorskip("foxglove")

from test_ros_view import _url_port  # noqa: E402

from view_support import ViewClient  # noqa: E402

LIMIT_S = 90.0
SIZE = 250  # oakd_preview: 250x250 px
CROP = (74, 176)
LINE_X = 125.0  # the dark stripe's centre column, px


def _sent(stamp_s: float, stamps: list[float]) -> bool:
    """Whether ``stamp_s`` is one of the frames' stamps (to 1 us: float s and int ns)."""
    return any(abs(stamp_s - t) < 1e-6 for t in stamps)


def _estimates(client: ViewClient, lost: bool) -> list:
    """/camera/line messages that carry the follower's estimate (found or lost)."""

    def shows(texts: list[str]) -> bool:
        if lost:
            return "line: lost" in texts
        return any(t.startswith("line 0.") or t == "line 1.00" for t in texts)

    return [msg for msg in client.messages["/camera/line"] if shows([t.text for t in msg.texts])]


def test_the_line_estimate_reaches_the_view_as_annotations_of_the_frame():
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image as ImageMsg
    from sensor_msgs.msg import RegionOfInterest

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.msgs import rclpy_classes
    from edgedrive.ros.qos import command_qos, latched_qos, sensor_qos

    follower = start_node(
        "line_follower", "camera:=oakd_preview", "model:=threshold", "image_timeout:=5.0"
    )
    bridge = start_node("view_bridge", "port:=0")
    lines: list[str] = []
    try:
        port = _url_port(bridge, lines)
        threading.Thread(target=lambda: lines.extend(bridge.stdout), daemon=True).start()
        client = ViewClient(port)
        assert client.wait_for(lambda c: "/camera/line" in c.topics(), 30), client.topics()
        with ros_context(domain_id=domain_id()) as ctx:
            import rclpy

            node = rclpy.create_node("view_line_test", context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            classes = rclpy_classes()
            pub = node.create_publisher(ImageMsg, "image_raw", sensor_qos())
            got: list = []
            crops: list = []
            node.create_subscription(PointStamped, "line/estimate", got.append, command_qos())
            node.create_subscription(RegionOfInterest, "line/crop", crops.append, latched_qos())
            with_line = np.full((SIZE, SIZE, 3), 200, np.uint8)
            with_line[:, int(LINE_X) - 5 : int(LINE_X) + 5] = 30
            blank = np.full((SIZE, SIZE, 3), 200, np.uint8)
            stamps: list[float] = []

            def send(frame: np.ndarray) -> None:
                t = node.get_clock().now().nanoseconds * 1e-9
                stamps.append(t)
                pub.publish(m.image_to_msg(Image(t, frame, frame_id="oakd"), classes))
                ex.spin_once(timeout_sec=0.03)

            def found_both(c: ViewClient) -> bool:
                send(with_line)
                ros_side = crops and any(math.isfinite(p.point.x) for p in got)
                return bool(ros_side) and len(_estimates(c, lost=False)) >= 3

            # Found: keep sending (discovery takes a while) until the client has three and this
            # node has the follower's own messages too.
            ok = client.wait_for(found_both, LIMIT_S)
            assert ok, ({t: len(v) for t, v in client.messages.items()}, "".join(lines))
            found = _estimates(client, lost=False)[-1]
            ok = client.wait_for(lambda c: send(blank) or len(_estimates(c, lost=True)) >= 2, 60)
            assert ok, ({t: len(v) for t, v in client.messages.items()}, "".join(lines))
            lost = _estimates(client, lost=True)[-1]
            ex.spin_once(timeout_sec=0.1)
            node.destroy_node()

        # The follower's own messages: the point in the frame's pixels, z its confidence.
        assert crops and (crops[-1].y_offset, crops[-1].height, crops[-1].width) == (
            CROP[0], CROP[1] - CROP[0], SIZE,
        )  # fmt: skip
        seen = [p for p in got if math.isfinite(p.point.x)]
        assert seen and seen[0].header.frame_id == "oakd"
        assert abs(seen[0].point.x - LINE_X) < 3 and CROP[0] <= seen[0].point.y <= CROP[1]
        assert 0 < seen[0].point.z <= 1
        assert _sent(m.stamp_of(seen[0].header), stamps)  # stamped with its frame

        # The view: the band is the follower's crop, the circle its point, in frame pixels.
        band = [(p.x, p.y) for p in found.points[0].points]
        assert band == [(0, CROP[0]), (SIZE, CROP[0]), (SIZE, CROP[1]), (0, CROP[1])]
        (circle,) = found.circles
        assert abs(circle.position.x - LINE_X) < 3 and CROP[0] <= circle.position.y <= CROP[1]
        assert _sent(circle.timestamp.seconds + circle.timestamp.nanos * 1e-9, stamps)
        assert not lost.circles  # lost: no point, the words
        assert [t.text for t in lost.texts] == ["line: lost"]

        bridge.send_signal(signal.SIGTERM)
        assert bridge.wait(timeout=30) == 0, "".join(lines)
        assert client.wait_for(lambda c: c.closed, 20), "the view outlived its node"
    finally:
        if bridge.poll() is None:
            stop_node(bridge)
        code, out = stop_node(follower)
        assert code == 0, out
