"""A pilot node for the DDS tests and its test frame, shared by tests/ros/test_ros_pilot.py,
tests/ros/test_ros_teleop.py, tests/ros/test_ros_predict_service.py and
tests/web/test_web_ros_estop.py."""

from __future__ import annotations

import numpy as np

from pilot_models import line_pilot
from ros_support import start_node


def start_local_pilot(tmp_path, estop_topic: str, throttle: float = 0.3):
    """A pilot node driving a car in ``local`` with its own heartbeats (teleop, image) far
    away, so that only the E-stop on ``estop_topic`` can stop it within a test."""
    model = line_pilot(tmp_path / "pilot.onnx", throttle=throttle)
    return start_node(
        "pilot",
        f"model:={model}",
        "output:=car",
        "mode:=local",
        "teleop_timeout:=5.0",
        "image_timeout:=5.0",
        f"estop_topics:={estop_topic}",
    )


def line_frame(width: int = 160, height: int = 120, left: bool = True) -> np.ndarray:
    """A light floor with a dark line in the left (or right) third."""
    img = np.full((height, width, 3), 200, np.uint8)
    x = width // 4 if left else 3 * width // 4
    img[:, x - width // 32 : x + width // 32] = 30
    return img
