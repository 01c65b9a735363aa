"""An expert driver: pure pursuit on the simulator's ground-truth centreline.

It is the reference driver for recording data and for checking that every world can be
driven. It reads only the ground truth (pose and arc length), never the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from edgedrive.sim.path import Path
from edgedrive.sim.robots import CarSpec, RobotSpec
from edgedrive.types import CarCommand, Twist


@dataclass
class PurePursuitExpert:
    """Pure pursuit with a curvature-limited speed.

    lookahead in m, speed in m/s, max_lateral_accel in m/s² (sets the speed on curves),
    max_angular in rad/s.
    """

    path: Path
    robot: RobotSpec
    lookahead: float = 0.22
    speed: float = 0.25
    max_lateral_accel: float = 0.35
    max_angular: float = 2.5
    preview: float = 0.4  # m of line ahead whose sharpest curvature sets the speed

    def act(self, obs) -> Twist | CarCommand:  # obs: edgedrive.sim.simulator.Observation
        t = obs.truth
        x, y, yaw = t.pose.x, t.pose.y, t.pose.yaw
        gx, gy = self.path.point_at(t.s_m + self.lookahead)
        dx, dy = gx - x, gy - y
        ly = -math.sin(yaw) * dx + math.cos(yaw) * dy
        dist2 = max(dx * dx + dy * dy, 1e-6)
        kappa = 2.0 * ly / dist2
        ks = [abs(self.path.curvature_at(t.s_m + d)) for d in np.linspace(0, self.preview, 5)]
        v = min(self.speed, math.sqrt(self.max_lateral_accel / max(max(ks), 1e-3)))
        if isinstance(self.robot, CarSpec):
            steer = math.atan(self.robot.wheelbase * kappa) / math.radians(self.robot.max_steer_deg)
            return CarCommand(
                steering=float(np.clip(steer, -1, 1)), throttle=v / self.robot.max_speed
            )
        w = float(np.clip(v * kappa, -self.max_angular, self.max_angular))
        return Twist(linear_x=v, angular_z=w)
