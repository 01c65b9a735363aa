"""``record --ros`` records every edgedrive_msgs message type, and the bag reopens with each
field as it was published (SignDetections on /detections included, which had no schema)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest

from ros_support import domain_id

pytestmark = pytest.mark.ros

TYPES = {  # topic -> type
    "/cmd_car": "edgedrive_msgs/msg/CarCommand",
    "/command2d": "edgedrive_msgs/msg/Command2D",
    "/sim/ground_truth": "edgedrive_msgs/msg/GroundTruth",
    "/one_sign": "edgedrive_msgs/msg/SignDetection",
    "/detections": "edgedrive_msgs/msg/SignDetections",
}


def test_the_schema_of_an_installed_type_is_the_ros_builds():
    """The RIHS01 hash of a type the typestore lacks is the one the ROS build wrote."""
    from edgedrive.ros.live_record import find_msg_file, message_schema

    for kind in ("edgedrive_msgs/msg/SignDetections", "edgedrive_msgs/msg/Command2D"):
        text, rihs = message_schema(kind)
        info = json.loads(find_msg_file(kind).with_suffix(".json").read_text())
        assert rihs == info["type_hashes"][0]["hash_string"], kind
        assert text.splitlines()[0].startswith("#")  # the .msg file's own text, comments kept
    with pytest.raises(KeyError, match="no message definition"):
        message_schema("edgedrive_msgs/msg/NoSuchType")


def _messages(msgs, classes, t: float) -> dict[str, object]:
    from edgedrive import messages as m

    hdr = m.header(t, "camera", classes)
    sign = msgs.SignDetection(
        class_name="stop", class_id=8, score=0.75, x_min=1.5, y_min=2.5, x_max=30.0, y_max=40.0
    )
    return {
        "/cmd_car": msgs.CarCommand(header=hdr, steering=0.25, throttle=-0.5),
        "/command2d": msgs.Command2D(header=hdr, x=0.5, y=-0.125),
        "/sim/ground_truth": m.truth_to_msg(
            t, {"x": 1.0, "y": 2.0, "yaw": 0.5, "lap": 3, "world": "oval"}, classes
        ),
        "/one_sign": sign,
        "/detections": msgs.SignDetections(header=hdr, detections=[sign, sign]),
    }


def test_every_edgedrive_message_type_records_and_reopens(tmp_path: Path, monkeypatch):
    from edgedrive.data.bag import bag_info, read_bag
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.interfaces import import_msgs
    from edgedrive.ros.live_record import record_topics
    from edgedrive.ros.msgs import message_class, rclpy_classes
    from edgedrive.ros.qos import command_qos

    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id()))
    msgs = import_msgs().msg
    out = tmp_path / "bag"
    stop = threading.Event()
    result: dict[str, object] = {}

    def record() -> None:
        try:
            result["summary"] = record_topics(list(TYPES), out, stop=stop)
        except BaseException as err:  # reported by the main thread
            result["error"] = err

    recorder = threading.Thread(target=record, daemon=True)
    with ros_context(domain_id=domain_id()) as ctx:
        import rclpy

        node = rclpy.create_node("record_types_publisher", context=ctx)
        classes = rclpy_classes()
        pubs = {
            topic: node.create_publisher(message_class(kind), topic, command_qos())
            for topic, kind in TYPES.items()
        }
        recorder.start()
        rounds_after_match = 0
        deadline = time.monotonic() + 90.0
        while rounds_after_match < 20:
            t = node.get_clock().now().nanoseconds * 1e-9
            assert time.monotonic() < deadline, "the recorder never subscribed to every topic"
            assert "error" not in result, result
            for topic, msg in _messages(msgs, classes, t).items():
                pubs[topic].publish(msg)
            if all(p.get_subscription_count() >= 1 for p in pubs.values()):
                rounds_after_match += 1
            time.sleep(0.05)  # the publishing rate, not a wait for a result
        for p in pubs.values():
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
        node.destroy_node()
    stop.set()
    recorder.join(60)
    assert "error" not in result, result
    summary = result["summary"]
    assert not summary.unknown and not summary.missing, summary.describe()
    assert summary.types == TYPES
    info = bag_info(out)
    assert {t: v["type"] for t, v in info["topics"].items()} == TYPES
    assert all(v["count"] >= 1 for v in info["topics"].values()), info["topics"]
    last = {}
    for msg in read_bag(out):
        last[msg.topic] = msg.msg
    assert set(last) == set(TYPES)
    from edgedrive.types import CarCommand

    assert last["/cmd_car"] == CarCommand(steering=0.25, throttle=-0.5)
    assert (last["/command2d"].x, last["/command2d"].y) == (0.5, -0.125)
    truth = last["/sim/ground_truth"]
    assert (truth["x"], truth["lap"], truth["world"]) == (1.0, 3, "oval")
    one = last["/one_sign"]
    assert (one.class_name, one.class_id, one.score, one.x_max) == ("stop", 8, 0.75, 30.0)
    dets = last["/detections"]
    assert dets.header.frame_id == "camera"
    assert [(d.class_name, d.y_min) for d in dets.detections] == [("stop", 2.5)] * 2
