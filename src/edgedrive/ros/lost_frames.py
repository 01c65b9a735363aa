"""Frames the middleware lost before a node's callback saw them: counted and said once.

A best-effort reader learns of samples it never got through the DDS "message lost" event
(rmw_fastrtps reports them per writer: sequence numbers that never arrived, samples whose
fragments the writer overwrote). The common cause on one host is a camera driver left at Fast
DDS's defaults: its 512 KB shared-memory segment cannot hold a raw frame (docs/ros.md, "A
camera driver that is not edgedrive's"). Those frames never reach ``received``: they are
:attr:`Telemetry.lost`, ``lost_in_transport`` in /diagnostics, apart from the frames the node
got and did not use (``dropped.*``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from edgedrive.ros.telemetry import Telemetry
from edgedrive.types import Image

REMEDY = (
    "a camera driver at Fast DDS's defaults cannot pass raw frames through its 512 KB shared "
    "memory: start it with edgedrive's profile (FASTRTPS_DEFAULT_PROFILES_FILE, the file this "
    "node printed at start), or publish image_raw/compressed (docs/ros.md, 'A camera driver "
    "that is not edgedrive's')"
)


def on_lost(telemetry: Telemetry, warn: Callable[[str], None], topic: str) -> Callable[[Any], None]:
    """The ``message_lost`` callback for ``topic``: counts each lost frame in ``telemetry`` and
    calls ``warn`` once, with the first count and the remedy."""
    said = [False]

    def callback(info: Any) -> None:
        n = int(info.total_count_change)
        if n <= 0:
            return
        telemetry.on_lost(n)
        if not said[0]:
            said[0] = True
            warn(
                f"{topic}: {n} frame(s) lost in DDS transport before this node got them "
                f"(counted as lost_in_transport in /diagnostics); {REMEDY}"
            )

    return callback


def subscribe_frames(
    node: Any, msg_type: Any, topic: str, callback: Callable[[Any], None], qos: Any,
    telemetry: Telemetry,
) -> Any:  # fmt: skip
    """``node.create_subscription`` for a camera topic, with frames lost in transport counted
    (:func:`on_lost`); without the count where the RMW has no message-lost event."""
    from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError

    name = node.resolve_topic_name(topic)
    events = SubscriptionEventCallbacks(
        message_lost=on_lost(telemetry, node.get_logger().warning, name)
    )
    try:
        return node.create_subscription(msg_type, topic, callback, qos, event_callbacks=events)
    except UnsupportedEventTypeError:  # rclpy destroyed the half-made subscription
        node.get_logger().info(f"{name}: this RMW reports no lost messages; none are counted")
        return node.create_subscription(msg_type, topic, callback, qos)


def subscribe_camera(
    node: Any,
    on_image: Callable[[Any], None],
    on_jpeg: Callable[[Any], None],
    qos: Any,
    telemetry: Telemetry,
    on_local: Callable[[Image], None] | None = None,
) -> None:
    """The image nodes' two camera inputs, ``image_raw`` (sensor_msgs/Image) and
    ``image_raw/compressed`` (sensor_msgs/CompressedImage), each through
    :func:`subscribe_frames`; or, given ``on_local`` and a camera node composed into this
    process on the same resolved ``image_raw`` (:mod:`edgedrive.ros.intra`), that camera's
    frames handed to ``on_local`` on the camera's thread, and no DDS subscription; the log
    says which. Call it last in a node's constructor: frames handed over in process come
    at once, before the executor spins."""
    from sensor_msgs.msg import CompressedImage
    from sensor_msgs.msg import Image as ImageMsg

    from edgedrive.ros.intra import LocalFrames, handoff

    topic = node.resolve_topic_name("image_raw")
    local = handoff(node.context)
    producer = local.producer(topic) if on_local is not None else None
    if producer is not None:
        local.subscribe(topic, LocalFrames(node, on_local))
        said = f"{topic}: frames handed over in process from {producer} (no DDS)"
    else:
        subscribe_frames(node, ImageMsg, "image_raw", on_image, qos, telemetry)
        subscribe_frames(node, CompressedImage, "image_raw/compressed", on_jpeg, qos, telemetry)
        said = f"{topic} and {topic}/compressed over DDS"
    node.get_logger().info(f"camera input: {said}")
