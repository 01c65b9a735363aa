"""Robot kinematics: a differential drive (OriginBot, TurtleBot 4) and a car (Donkey).

Poses are (x m, y m, yaw rad) in the world frame. Both models integrate exactly along an arc
over a step (no Euler drift on circles), with speed and acceleration limits and optional
wheel-slip noise from the simulator's RNG.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from edgedrive.config import ConfigError, StrictModel, load_yaml, validate
from edgedrive.geometry import wrap_angle
from edgedrive.profile_source import local_file, names_a_file
from edgedrive.types import CarCommand, Twist


class DiffDriveSpec(StrictModel):
    """A differential drive robot. Speeds in m/s, accelerations in m/s², lengths in m."""

    kind: Literal["diff_drive"] = "diff_drive"
    name: str = "diff_drive"
    wheel_separation: Annotated[float, Field(gt=0.02, le=2.0)]
    # Upper bounds: far beyond any small robot; a speed of 1e12 m/s broke the renderer.
    max_wheel_speed: Annotated[float, Field(gt=0, le=20.0)]  # each wheel's rim speed
    max_linear_accel: Annotated[float, Field(gt=0, le=1e6)]
    max_angular_accel: Annotated[float, Field(gt=0, le=1e6)]  # rad/s²
    slip_std: Annotated[float, Field(ge=0, le=0.5)] = 0.0  # relative wheel-speed noise
    footprint_radius: Annotated[float, Field(gt=0, le=2.0)] = 0.1


class CarSpec(StrictModel):
    """A car-like robot (bicycle model) driven by steering and throttle in [-1, 1]."""

    kind: Literal["car"] = "car"
    name: str = "car"
    wheelbase: Annotated[float, Field(gt=0.02, le=2.0)]
    max_steer_deg: Annotated[float, Field(gt=0, le=60)]
    max_speed: Annotated[float, Field(gt=0, le=20.0)]  # m/s at full throttle
    throttle_time_constant: Annotated[float, Field(gt=0, le=5)] = 0.3  # s, first-order lag
    steer_rate_deg_s: Annotated[float, Field(gt=0, le=1e6)] = 360.0
    slip_std: Annotated[float, Field(ge=0, le=0.5)] = 0.0
    footprint_radius: Annotated[float, Field(gt=0, le=2.0)] = 0.12


RobotSpec = DiffDriveSpec | CarSpec
ROBOT_PROFILES = ("originbot", "turtlebot4", "donkey")


def speed_limits(spec: RobotSpec) -> tuple[float, float]:
    """(m/s, rad/s): the largest forward speed and turn rate of a simulated robot's spec."""
    if spec.kind == "car":
        turn = spec.max_speed * math.tan(math.radians(spec.max_steer_deg)) / spec.wheelbase
        return spec.max_speed, turn
    return spec.max_wheel_speed, 2.0 * spec.max_wheel_speed / spec.wheel_separation


def load_robot(name_or_path: str | Path) -> RobotSpec:
    """A robot profile by name (:data:`ROBOT_PROFILES`, which wins over a file of that name), a
    YAML file, or an ``s3://``/``gs://`` URL of a YAML file in an uploaded folder (fetched and
    hash-checked first)."""
    source = str(name_or_path)  # not a Path: that would fold a URL's // into /
    if source in ROBOT_PROFILES:
        source = str(resources.files("edgedrive.sim") / "robots" / f"{source}.yaml")
    elif not names_a_file(source):
        raise ConfigError(
            f"unknown robot {source!r}: give a YAML path or URL, or one of "
            f"{', '.join(ROBOT_PROFILES)}"
        )
    data = load_yaml(local_file(source))  # read once: a URL is not fetched again to validate
    kind = data.get("kind", "diff_drive") if isinstance(data, dict) else "diff_drive"
    if kind == "car":
        return validate(CarSpec, data, source=source)
    if kind != "diff_drive":
        raise ConfigError(f"{source}: kind: {kind!r} is not one of diff_drive, car")
    return validate(DiffDriveSpec, data, source=source)


def _arc(pose: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    x, y, th = pose
    if abs(w) < 1e-9:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    r = v / w
    th2 = th + w * dt
    return np.array(
        [x + r * (math.sin(th2) - math.sin(th)), y - r * (math.cos(th2) - math.cos(th)), th2]
    )


class DiffDrive:
    """Twist-driven differential drive. ``step`` returns the pose after ``dt`` seconds."""

    def __init__(self, spec: DiffDriveSpec, rng: np.random.Generator):
        self.spec = spec
        self.rng = rng
        self.pose = np.zeros(3)
        self.v = 0.0  # m/s, actual
        self.w = 0.0  # rad/s, actual

    def reset(self, pose: tuple[float, float, float]) -> None:
        self.pose = np.array(pose, dtype=np.float64)
        self.v = self.w = 0.0

    def step(self, cmd: Twist, dt: float) -> None:
        s = self.spec
        v_cmd, w_cmd = cmd.linear_x, cmd.angular_z
        if not cmd.is_finite():
            v_cmd = w_cmd = 0.0  # a NaN command is a stop, never a runaway
        # Wheel-speed limit: scale both so the turn radius is kept.
        half = s.wheel_separation / 2
        vl, vr = v_cmd - w_cmd * half, v_cmd + w_cmd * half
        peak = max(abs(vl), abs(vr))
        if peak > s.max_wheel_speed:
            k = s.max_wheel_speed / peak
            v_cmd, w_cmd = v_cmd * k, w_cmd * k
        dv = float(np.clip(v_cmd - self.v, -s.max_linear_accel * dt, s.max_linear_accel * dt))
        dw = float(np.clip(w_cmd - self.w, -s.max_angular_accel * dt, s.max_angular_accel * dt))
        self.v += dv
        self.w += dw
        v, w = self.v, self.w
        if s.slip_std > 0:
            vl = (v - w * half) * (1 + s.slip_std * self.rng.standard_normal())
            vr = (v + w * half) * (1 + s.slip_std * self.rng.standard_normal())
            v, w = (vl + vr) / 2, (vr - vl) / s.wheel_separation
        self.pose = _arc(self.pose, v, w, dt)
        self.pose[2] = wrap_angle(self.pose[2])
        self._actual = (v, w)

    @property
    def velocity(self) -> tuple[float, float]:
        """The body velocity of the last step (m/s, rad/s), slip included."""
        return getattr(self, "_actual", (self.v, self.w))


class Car:
    """Bicycle-model car driven by :class:`CarCommand` (steering > 0 turns left)."""

    def __init__(self, spec: CarSpec, rng: np.random.Generator):
        self.spec = spec
        self.rng = rng
        self.pose = np.zeros(3)
        self.v = 0.0
        self.steer = 0.0  # rad

    def reset(self, pose: tuple[float, float, float]) -> None:
        self.pose = np.array(pose, dtype=np.float64)
        self.v = self.steer = 0.0

    def step(self, cmd: CarCommand, dt: float) -> None:
        s = self.spec
        st, th = (cmd.steering, cmd.throttle) if cmd.is_finite() else (0.0, 0.0)
        st, th = float(np.clip(st, -1, 1)), float(np.clip(th, -1, 1))
        target = math.radians(s.max_steer_deg) * st
        rate = math.radians(s.steer_rate_deg_s) * dt
        self.steer += float(np.clip(target - self.steer, -rate, rate))
        self.v += (th * s.max_speed - self.v) * (1 - math.exp(-dt / s.throttle_time_constant))
        v = self.v * (1 + s.slip_std * self.rng.standard_normal()) if s.slip_std > 0 else self.v
        w = v * math.tan(self.steer) / s.wheelbase
        self.pose = _arc(self.pose, v, w, dt)
        self.pose[2] = wrap_angle(self.pose[2])
        self._actual = (v, w)

    @property
    def velocity(self) -> tuple[float, float]:
        return getattr(self, "_actual", (self.v, 0.0))


def make_robot(spec: RobotSpec, rng: np.random.Generator) -> DiffDrive | Car:
    return Car(spec, rng) if isinstance(spec, CarSpec) else DiffDrive(spec, rng)
