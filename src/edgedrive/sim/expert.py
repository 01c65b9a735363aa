"""Expert drivers: pure pursuit on the simulator's ground-truth centreline, and a weaving variant.

:class:`PurePursuitExpert` is the reference driver for recording data and for checking that
every world can be driven; :class:`WanderingExpert` adds a slow random weave to it, for
recordings with varied labels. Both read only the ground truth (pose and arc length), never
the image.

Per frame the caller passes ``step(obs, now)``: a simulator
:class:`~edgedrive.sim.simulator.Observation` and its time ``now`` in s; it gets the command
for the robot, a :class:`~edgedrive.types.Twist` (m/s, rad/s) or, for a car, a
:class:`~edgedrive.types.CarCommand` (normalised steering and throttle).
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

    def step(self, obs, now: float) -> Twist | CarCommand:
        """The command for ``obs`` (an Observation) at time ``now`` in s (unused: the law
        is static)."""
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


@dataclass
class WanderingExpert:
    """The expert with a slow random weave added (an Ornstein-Uhlenbeck process on the yaw
    rate), so recordings show the line off-centre and at an angle, and the recovery from it.
    The labels stay exact: they come from the ground truth, not from the driver.

    sigma in rad/s, tau in s, max_offset_m: beyond this lateral error the weave is cut off.
    """

    expert: PurePursuitExpert
    rng: np.random.Generator
    dt: float
    sigma: float = 0.8
    tau: float = 0.8
    max_offset_m: float = 0.08
    _w: float = 0.0

    def step(self, obs, now: float) -> Twist | CarCommand:
        """The expert's command for ``obs`` plus the weave; the weave advances by ``dt`` per
        call, whatever ``now`` (s) says."""
        cmd = self.expert.step(obs, now)
        a = math.exp(-self.dt / self.tau)
        self._w = a * self._w + math.sqrt(1 - a * a) * self.sigma * float(
            self.rng.standard_normal()
        )
        w = self._w
        if abs(obs.truth.cross_track_error_m) > self.max_offset_m:
            w = 0.0  # let the expert bring it back
        if isinstance(cmd, CarCommand):
            return CarCommand(float(np.clip(cmd.steering + 0.3 * w, -1, 1)), cmd.throttle)
        return Twist(cmd.linear_x, cmd.angular_z + w)
