"""The QoS every edgedrive node uses, by kind of data.

Camera frames stay best effort, newest 1, as camera drivers publish them: on one host they
arrive whole once the transport has room for them (edgedrive's Fast DDS profile, see
:mod:`edgedrive.ros.context`); a deeper reader history brings no lost frame back (measured,
docs/ros.md), it only queues old ones behind a slow consumer.
"""

from __future__ import annotations

from typing import Any

from edgedrive.errors import UserError


def sensor_qos() -> Any:
    """Images and scans: best effort, keep the newest 1, so a slow consumer never sees old frames."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT
    )


def command_qos() -> Any:
    """Commands, detections and state: reliable, a short queue."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
    )


def image_qos(kind: str) -> Any:
    """``sensor`` (best effort, newest 1) or ``reliable`` (depth 1), by a node's parameter.

    Best effort resends nothing: a frame is lost when the transport has no room for it (Fast
    DDS's default 512 KB shared memory under a 1.5 MB frame, a 208 KB UDP socket buffer).
    A lock-step simulation, where every frame must reach the controller, uses ``reliable`` on
    both ends (a reliable reader gets nothing from a best-effort writer).
    """
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    if kind == "sensor":
        return sensor_qos()
    if kind == "reliable":
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE
        )
    raise UserError(f"image_qos: expected sensor or reliable, got {kind!r}")


#: The recorder's history depth: a second of 30 Hz frames waits in DDS if the executor stalls.
RECORD_DEPTH = 30


def latched_qos() -> Any:
    """A state, not a stream: reliable, transient local, keep the last 1, so a subscriber that
    joins later still gets the current value (the E-stop, the line follower's crop)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def recording_qos(offered: list[Any]) -> Any:
    """What ``record --ros`` subscribes a topic with, from the publishers' offered profiles
    (``Node.get_publishers_info_by_topic``'s ``qos_profile``), as rosbag2 adapts its own:
    reliable when every publisher is reliable (a reliable reader matches no best-effort
    writer), else best effort; transient local when every publisher keeps its last samples
    for late joiners; keep the last :data:`RECORD_DEPTH` (a recorder wants every sample, not
    the newest)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def describe_qos(qos: Any) -> str:
    """``best effort, keep last 1, volatile``: a profile in words, for logs and benchmarks."""
    from rclpy.qos import HistoryPolicy

    history = f"keep last {qos.depth}" if qos.history == HistoryPolicy.KEEP_LAST else "keep all"
    reliability = qos.reliability.name.lower().replace("_", " ")
    return f"{reliability}, {history}, {qos.durability.name.lower().replace('_', ' ')}"
