"""Frames DDS loses before an image node's callback are counted and named, not silent."""

from __future__ import annotations

import re
from types import SimpleNamespace

import pytest

from edgedrive.ros.lost_frames import on_lost
from edgedrive.ros.telemetry import Telemetry


def test_lost_frames_are_counted_apart_from_drops_and_said_once():
    t, said = Telemetry(), []
    callback = on_lost(t, said.append, "/image_raw")
    for n in (3, 0, 2):
        callback(SimpleNamespace(total_count_change=n))
    assert t.lost == 5 and t.received == 0 and not t.dropped
    assert t.snapshot()["lost_in_transport"] == 5
    assert len(said) == 1 and said[0].startswith("/image_raw: 3 frame(s) lost in DDS transport")
    assert "edgedrive's profile" in said[0] and "image_raw/compressed" in said[0]


def test_an_rmw_without_the_event_gets_the_subscription_without_the_count():
    pytest.importorskip("rclpy")
    from rclpy.event_handler import UnsupportedEventTypeError

    from edgedrive.ros.lost_frames import subscribe_frames

    made, said = [], []

    class Node:  # refuses the message-lost event, as rclpy does under such an RMW
        def resolve_topic_name(self, topic):
            return "/" + topic

        def get_logger(self):
            return SimpleNamespace(warning=said.append, info=said.append)

        def create_subscription(self, *args, event_callbacks=None):
            if event_callbacks is not None:
                raise UnsupportedEventTypeError("message lost")
            made.append(args)
            return "subscription"

    assert subscribe_frames(Node(), "Image", "image_raw", print, "qos", Telemetry()) == (
        "subscription"
    )
    assert made == [("Image", "image_raw", print, "qos")]
    assert said == ["/image_raw: this RMW reports no lost messages; none are counted"]


SENT = 150


@pytest.mark.ros
def test_a_default_configured_camera_s_lost_frames_are_counted_and_named():
    """A camera driver at Fast DDS's defaults (512 KB of shared memory) publishing raw
    960x544 frames to the line follower: most never arrive, and the node says so."""
    from ros_support import raw_camera_script, start_node, start_python, stop_node

    follower = start_node("line_follower")
    camera = start_python(raw_camera_script(SENT, "foreign_camera"), EDGEDRIVE_DDS_PROFILE="off")
    try:
        out, err = camera.communicate(timeout=180)
        assert camera.returncode == 0 and f"sent {SENT} matched 1" in out, err
    finally:
        camera.kill()
        code, log = stop_node(follower)
    assert code == 0, log
    assert "/image_raw: " in log and "lost in DDS transport before this node got them" in log, log
    final = [ln for ln in log.splitlines() if ln.startswith("[final] line_follower")]
    assert final, log
    got = int(re.search(r"\bin (\d+),", final[0]).group(1))
    lost = re.search(r"lost in transport (\d+)", final[0])
    assert lost, final[0]
    assert int(lost.group(1)) > 0 and got + int(lost.group(1)) <= SENT, final[0]
