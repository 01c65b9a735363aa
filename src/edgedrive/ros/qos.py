"""The QoS every edgedrive node uses, by kind of data."""

from __future__ import annotations

from typing import Any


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
