"""The QoS every edgedrive node uses, by kind of data."""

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

    On loopback, a best-effort 960x544 frame (1.5 MB, in UDP fragments) is lost now and then;
    a lock-step simulation, where every frame must reach the controller, uses ``reliable`` on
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
