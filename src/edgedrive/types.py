"""ROS-free message types shared by the simulator, perception, control and the ROS adapters.

Field names and units follow the ROS 2 messages they stand for, so an adapter copies fields
one to one. Frames follow REP 103: x forward, y left, z up; angles counter-clockwise, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class Twist:
    """A velocity command in the robot frame (geometry_msgs/Twist, planar part).

    linear_x in m/s (forward), angular_z in rad/s (counter-clockwise).
    """

    linear_x: float = 0.0
    angular_z: float = 0.0

    def is_finite(self) -> bool:
        return math.isfinite(self.linear_x) and math.isfinite(self.angular_z)


STOP = Twist(0.0, 0.0)


@dataclass(frozen=True, slots=True)
class CarCommand:
    """A car-like command (Donkey convention): steering and throttle, both in [-1, 1].

    steering > 0 turns left (counter-clockwise); throttle > 0 drives forward.
    """

    steering: float = 0.0
    throttle: float = 0.0

    def is_finite(self) -> bool:
        return math.isfinite(self.steering) and math.isfinite(self.throttle)


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose: x, y in m, yaw in rad, in the world (map/odom) frame."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0


@dataclass(frozen=True, slots=True)
class Odometry:
    """Pose and body-frame velocity (nav_msgs/Odometry, planar part). stamp in s."""

    stamp: float
    pose: Pose2D
    linear_x: float
    angular_z: float


@dataclass(slots=True)
class LaserScan:
    """A 2D scan with sensor_msgs/LaserScan semantics.

    Angles in rad in the lidar frame, counter-clockwise from the lidar's x axis; ranges in m.
    A range is valid only when range_min <= r <= range_max; +inf means no return within
    range_max, -inf an object closer than range_min, NaN an erroneous reading.
    """

    stamp: float
    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    time_increment: float = 0.0
    scan_time: float = 0.0
    frame_id: str = "laser"

    def angles(self) -> np.ndarray:
        """Angle of each beam in rad, in the lidar frame."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


@dataclass(slots=True)
class Image:
    """A camera frame (sensor_msgs/Image). data is HxWxC uint8 (or HxW for mono8/nv12)."""

    stamp: float
    data: np.ndarray
    encoding: str = "bgr8"
    frame_id: str = "camera_optical"

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def height(self) -> int:
        rows = int(self.data.shape[0])
        return rows * 2 // 3 if self.encoding == "nv12" else rows


@dataclass(frozen=True, slots=True)
class Detection:
    """One detected object in image pixels (xyxy), with its class index and confidence."""

    class_id: int
    confidence: float
    x1: float
    y1: float
    x2: float
    y2: float
    label: str = field(default="")

    @property
    def width(self) -> float:
        return self.x2 - self.x1

    @property
    def height(self) -> float:
        return self.y2 - self.y1

    @property
    def area(self) -> float:
        return max(0.0, self.width) * max(0.0, self.height)
