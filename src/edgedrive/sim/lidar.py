"""A 2D lidar with sensor_msgs/LaserScan semantics, ray-cast against segments and circles.

The lidar frame is mounted on the robot at (x_m, y_m) with ``yaw_deg``: beam angle 0 points along
the lidar's own x axis, which is ``yaw_deg`` from the robot's forward axis (the TurtleBot 4's lidar
does not have 0 degrees at the front). Angles grow counter-clockwise. A beam with no return within
range_max reads +inf, as LaserScan specifies.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from edgedrive.config import StrictModel
from edgedrive.types import LaserScan


class LidarSpec(StrictModel):
    """Scan geometry (deg, m), noise (m), rate (Hz) and mounting on the robot (m, deg)."""

    angle_min_deg: float = -180.0
    angle_max_deg: float = 179.5
    angle_increment_deg: Annotated[float, Field(gt=0.01, le=10)] = 0.5
    range_min: Annotated[float, Field(ge=0)] = 0.12
    range_max: Annotated[float, Field(gt=0)] = 12.0
    noise_std: Annotated[float, Field(ge=0, le=1)] = 0.005
    rate_hz: Annotated[float, Field(gt=0, le=100)] = 10.0
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0
    frame_id: str = "laser"

    @model_validator(mode="after")
    def _check(self) -> LidarSpec:
        if self.angle_max_deg <= self.angle_min_deg:
            raise ValueError("angle_max_deg must be above angle_min_deg")
        if self.range_max <= self.range_min:
            raise ValueError("range_max must be above range_min")
        return self

    @property
    def beams(self) -> int:
        return int(round((self.angle_max_deg - self.angle_min_deg) / self.angle_increment_deg)) + 1


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def cast_rays(
    origin: np.ndarray,
    angles_world: np.ndarray,
    segments: np.ndarray,
    circles: np.ndarray,
    max_range: float,
) -> np.ndarray:
    """Distance (m) along each ray to the first hit; inf where nothing lies within max_range.

    ``segments`` is (S, 4) of x1, y1, x2, y2; ``circles`` is (C, 3) of x, y, radius (m).
    """
    d = np.stack([np.cos(angles_world), np.sin(angles_world)], axis=1)  # (B, 2)
    best = np.full(len(angles_world), np.inf)
    if len(segments):
        a = segments[:, :2]
        e = segments[:, 2:] - a  # (S, 2)
        ao = a - origin  # (S, 2)
        den = _cross(d[:, None, :], e[None, :, :])  # (B, S)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _cross(ao[None, :, :], e[None, :, :]) / den
            u = _cross(ao[None, :, :], d[:, None, :]) / den
        ok = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        t = np.where(ok, t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    if len(circles):
        oc = origin[None, :] - circles[:, :2]  # (C, 2)
        b = d @ oc.T  # (B, C)
        c = np.einsum("ij,ij->i", oc, oc) - circles[:, 2] ** 2  # (C,)
        disc = b * b - c[None, :]
        with np.errstate(invalid="ignore"):
            sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        t1 = -b - sq
        t2 = -b + sq
        t = np.where(t1 > 0, t1, np.where(t2 > 0, 0.0, np.inf))  # inside a circle: range 0
        t = np.where(np.isnan(t), np.inf, t)
        best = np.minimum(best, t.min(axis=1))
    best[best > max_range] = np.inf
    return best


class Lidar:
    """Produces :class:`LaserScan` messages for a robot pose in a world of segments and circles."""

    def __init__(self, spec: LidarSpec, rng: np.random.Generator):
        self.spec = spec
        self.rng = rng
        self.angles = np.radians(
            spec.angle_min_deg + spec.angle_increment_deg * np.arange(spec.beams)
        )

    def scan(
        self,
        stamp: float,
        pose: tuple[float, float, float],
        segments: np.ndarray,
        circles: np.ndarray,
    ) -> LaserScan:
        s = self.spec
        x, y, yaw = pose
        c, sn = math.cos(yaw), math.sin(yaw)
        origin = np.array([x + c * s.x_m - sn * s.y_m, y + sn * s.x_m + c * s.y_m])
        world_angles = self.angles + yaw + math.radians(s.yaw_deg)
        r = cast_rays(origin, world_angles, segments, circles, s.range_max)
        if s.noise_std > 0:
            finite = np.isfinite(r)
            r[finite] += self.rng.normal(0.0, s.noise_std, int(finite.sum()))
        r[r < s.range_min] = -np.inf  # closer than the sensor can measure
        r[r > s.range_max] = np.inf
        return LaserScan(
            stamp=stamp,
            angle_min=float(self.angles[0]),
            angle_max=float(self.angles[-1]),
            angle_increment=math.radians(s.angle_increment_deg),
            range_min=s.range_min,
            range_max=s.range_max,
            ranges=r.astype(np.float32),
            scan_time=1.0 / s.rate_hz,
            frame_id=s.frame_id,
        )
