"""Line-following controllers: a :class:`~edgedrive.perception.line.LineEstimate` to a Twist.

Per frame the caller passes ``step(estimate, now)``: the line estimate of one camera frame
(the line point in full-frame px, 960x544, with its confidence and lost flag) and the frame's
time ``now`` in s; it gets a :class:`~edgedrive.types.Twist` (m/s, rad/s; REP 103), the
command for the safety stage. ``reset()`` forgets the history (a new run). The profiles, all
ROS-free classes:

* ``"originbot_x3"`` (alias ``"seed"``; :class:`OriginBotLineController`, config
  ``kind: originbot``, older ``kind: seed`` still read): the OriginBot X3 line follower's fixed law, ``angular.z = -(x - 480) / 300`` rad/s at
  ``linear.x = 0.1`` m/s (constants in :mod:`edgedrive.contract`); a lost or non-finite
  estimate stops the robot at once.
* ``"pd"`` (:class:`PdLineController`): PD on the bearing of the line point, speed lowered in
  curves and at low confidence, acceleration limits, and a bounded hold when the line is lost.
* ``"pursuit"``: the same controller with ``steering: pursuit``: the line point is undistorted
  and back-projected onto the floor with the camera model (lens, mounting), and the turn rate is the pure-pursuit arc through it
  (``w = v * 2 y / d^2``) plus a damping term on the lateral offset's rate. The bearing law has a
  steady-state offset on curves (it needs a non-zero bearing to turn); the arc through the point
  does not, so it keeps the robot on the line through curves. Speed follows the arc's curvature
  (``v <= sqrt(a_lat / |curvature|)``) and the confidence.

Frames: REP 103 robot frame, x forward, y left, z up; angular.z > 0 turns left (CCW). Image x is
the column, increasing to the right, so a line point at x > 480 px is right of centre and the
robot must turn right (angular.z < 0).

Gains and limits live in YAML (``control/configs/line_originbot_x3.yaml``, ``line_pd.yaml``), validated
by :func:`load_line_controller`. Robot-side: no torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from pydantic import Field, model_validator

from edgedrive import contract
from edgedrive.camera import Camera, load_camera
from edgedrive.config import ConfigError, StrictModel, load_yaml, validate
from edgedrive.perception.line import LineEstimate
from edgedrive.types import STOP, Twist

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
#: Built-in profile name -> its YAML file under CONFIG_DIR.
PROFILES: dict[str, str] = {
    "originbot_x3": "line_originbot_x3.yaml",
    "pd": "line_pd.yaml",
    "pursuit": "line_pursuit.yaml",
}
#: Older profile names, still accepted.
PROFILE_ALIASES: dict[str, str] = {"seed": "originbot_x3"}


@runtime_checkable
class LineController(Protocol):
    """A line controller: one command per estimate; ``now`` is the estimate's time in s."""

    def step(self, estimate: LineEstimate, now: float) -> Twist: ...

    def reset(self) -> None: ...


@dataclass
class ControlStats:
    """Counts of what the controller did with its input (never drop a frame silently)."""

    frames: int = 0
    tracked: int = 0
    lost: int = 0
    held: int = 0
    stopped_lost: int = 0
    non_finite: int = 0
    bad_time: int = 0


def _estimate_is_finite(est: LineEstimate) -> bool:
    return math.isfinite(est.x_px) and math.isfinite(est.confidence)


# --------------------------------------------------------------------------------------------
# Configs
# --------------------------------------------------------------------------------------------


class OriginBotLineConfig(StrictModel):
    """The fixed law (``kind: originbot``): angular.z = -(x - center_x_px) / gain_divisor_px rad/s,
    linear.x = linear_x_m_s m/s. The defaults are the contract's constants (contract.py);
    override them only to experiment."""

    kind: Literal["originbot"]
    center_x_px: float = Field(contract.ORIGINBOT_CENTER_X_PX, ge=0, le=contract.FRAME_WIDTH)
    gain_divisor_px: float = Field(contract.ORIGINBOT_GAIN_DIVISOR_PX, gt=0)
    linear_x_m_s: float = Field(contract.ORIGINBOT_LINEAR_X, ge=0)


class PdLineConfig(StrictModel):
    """Gains and limits of :class:`PdLineController` (units in the field names)."""

    kind: Literal["pd"]
    # Camera: the bearing of an image column is atan((x - principal_x) / focal_length).
    focal_length_px: float = Field(gt=0)
    principal_x_px: float | None = Field(None, ge=0, le=contract.FRAME_WIDTH)
    # PD on the bearing (rad) of the line point, REP 103 sign (left positive).
    kp_rad_s_per_rad: float = Field(ge=0)
    kd_rad_s_per_rad_s: float = Field(ge=0)
    derivative_tau_s: float = Field(ge=0)
    # Speed: v = v_min + (v_max - v_min) * s_bearing * s_rate * s_conf.
    max_linear_m_s: float = Field(gt=0)
    min_linear_m_s: float = Field(ge=0)
    slow_bearing_rad: float = Field(gt=0)
    slow_bearing_rate_rad_s: float = Field(gt=0)
    min_confidence: float = Field(ge=0, lt=1)
    # Limits.
    max_angular_rad_s: float = Field(gt=0)
    max_linear_accel_m_s2: float = Field(gt=0)
    max_linear_decel_m_s2: float = Field(gt=0)
    max_angular_accel_rad_s2: float = Field(gt=0)
    # Time steps.
    nominal_dt_s: float = Field(gt=0)
    max_dt_s: float = Field(gt=0)
    # Lost line: hold a decaying command for lost_frames_to_stop frames, then stop.
    lost_frames_to_stop: int = Field(ge=0)
    hold_decay_per_frame: float = Field(ge=0, le=1)
    # Steering law: "bearing" (PD on the bearing) or "pursuit" (the arc through the floor point,
    # which needs the camera model: a profile name such as originbot_x3 or a camera YAML path).
    steering: Literal["bearing", "pursuit"] = "bearing"
    camera: str | None = None
    max_lateral_accel_m_s2: float = Field(0.4, gt=0)  # pursuit: speed limit on curves

    @model_validator(mode="after")
    def _check(self) -> PdLineConfig:
        if self.steering == "pursuit" and self.camera is None:
            raise ValueError("steering: pursuit needs camera: (a camera profile name or YAML path)")
        if self.min_linear_m_s > self.max_linear_m_s:
            raise ValueError(
                f"min_linear_m_s ({self.min_linear_m_s}) must be <= max_linear_m_s "
                f"({self.max_linear_m_s})"
            )
        if self.nominal_dt_s > self.max_dt_s:
            raise ValueError("nominal_dt_s must be <= max_dt_s")
        return self


LineControllerConfig = OriginBotLineConfig | PdLineConfig
_KINDS: dict[str, type[StrictModel]] = {"originbot": OriginBotLineConfig, "pd": PdLineConfig}
#: Older config kinds, still read (YAML files written before the rename say ``kind: seed``).
KIND_ALIASES: dict[str, str] = {"seed": "originbot"}


# --------------------------------------------------------------------------------------------
# Controllers
# --------------------------------------------------------------------------------------------


class OriginBotLineController:
    """The fixed law: angular.z = -(x - 480) / 300 rad/s, linear.x = 0.1 m/s.

    A lost or non-finite estimate gives STOP: a NaN command must never reach the motors.
    """

    def __init__(self, config: OriginBotLineConfig | None = None) -> None:
        self.config = config or OriginBotLineConfig(kind="originbot")
        self.stats = ControlStats()

    def reset(self) -> None:
        self.stats = ControlStats()

    def step(self, estimate: LineEstimate, now: float) -> Twist:
        """``now`` in s (unused: the law is static)."""
        self.stats.frames += 1
        if estimate.lost:
            self.stats.lost += 1
            self.stats.stopped_lost += 1
            return STOP
        if not _estimate_is_finite(estimate):
            self.stats.non_finite += 1
            return STOP
        c = self.config
        self.stats.tracked += 1
        return Twist(c.linear_x_m_s, -(estimate.x_px - c.center_x_px) / c.gain_divisor_px)


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class PdLineController:
    """PD line follower with curve slow-down, acceleration limits and a bounded lost-line hold.

    Per frame, with a tracked estimate (not lost, finite, confidence >= min_confidence):

    * bearing ``b = -atan((x - cx) / f)`` rad (REP 103: a point right of centre has b < 0);
    * ``b_dot``: finite difference of b over the frame's dt, low-pass filtered with time
      constant ``derivative_tau_s``; 0 on the first frame and after a gap > ``max_dt_s``;
    * ``w = kp * b + kd * b_dot``, clamped to ±``max_angular_rad_s``;
    * ``v = v_min + (v_max - v_min) * s_b * s_r * s_c`` with ``s_b = max(0, 1 - |b| /
      slow_bearing_rad)`` (a large bearing means a curve or a drift), ``s_r = 1 / (1 + |b_dot| /
      slow_bearing_rate_rad_s)`` (the point sweeping sideways means curvature), and ``s_c`` the
      confidence rescaled from [min_confidence, 1] to [0, 1];
    * (v, w) then move from the previous command by at most accel * dt (linear accel and decel
      limits differ; dt is ``nominal_dt_s`` on the first frame, at most ``max_dt_s``).

    Lost line (lost, or confidence below min_confidence): for the first
    ``lost_frames_to_stop`` consecutive lost frames the previous command is held, scaled by
    ``hold_decay_per_frame`` each frame (so a one-frame dropout costs little and a long one
    slows the robot down), still under the rate limits; the next lost frame gives STOP.
    A non-finite estimate or time gives STOP at once. STOP bypasses the rate limits: it is a
    safety stop, and braking is left to the drive.
    """

    def __init__(self, config: PdLineConfig) -> None:
        self.config = config
        self._camera: Camera | None = None
        if config.steering == "pursuit":
            self._camera = Camera(load_camera(config.camera))
        self.reset()

    def floor_point(self, x_px: float, y_px: float) -> tuple[float, float] | None:
        """The floor point (m, robot base frame) seen at frame pixel (x, y); None above the horizon.

        The pixel is undistorted through the camera profile's lens model (a calibrated
        profile's ``distortion``) before its ray is put on the floor."""
        assert self._camera is not None
        p = self._camera.pixel_to_floor((0.0, 0.0, 0.0), np.array([[x_px, y_px]]))[0]
        return (float(p[0]), float(p[1])) if np.isfinite(p).all() else None

    def reset(self) -> None:
        """Forget the previous command, time, bearing and lost count (e.g. at a new run)."""
        self._t_prev: float | None = None
        self._b_prev: float | None = None
        self._b_dot = 0.0
        self._v = 0.0
        self._w = 0.0
        self._lost_run = 0
        self.stats = ControlStats()

    @property
    def principal_x_px(self) -> float:
        c = self.config.principal_x_px
        return contract.FRAME_WIDTH / 2.0 if c is None else c

    def bearing(self, x_px: float) -> float:
        """Bearing in rad of image column x_px (REP 103: left positive)."""
        return -math.atan((x_px - self.principal_x_px) / self.config.focal_length_px)

    def _stop(self) -> Twist:
        self._v = 0.0
        self._w = 0.0
        self._b_prev = None
        self._b_dot = 0.0
        return STOP

    def _rate_limit(self, v_target: float, w_target: float, dt: float) -> Twist:
        c = self.config
        dv = v_target - self._v
        # Slowing down (towards 0) may use the decel limit; everything else the accel limit.
        speeding_up = abs(v_target) > abs(self._v) and v_target * self._v >= 0
        a = c.max_linear_accel_m_s2 if speeding_up else c.max_linear_decel_m_s2
        self._v += _clamp(dv, -a * dt, a * dt)
        dw = w_target - self._w
        alpha = c.max_angular_accel_rad_s2
        self._w += _clamp(dw, -alpha * dt, alpha * dt)
        return Twist(self._v, self._w)

    def step(self, estimate: LineEstimate, now: float) -> Twist:
        """One command for the estimate observed at time ``now`` (s)."""
        c = self.config
        self.stats.frames += 1
        if not math.isfinite(now):
            self.stats.non_finite += 1
            self._t_prev = None
            return self._stop()
        if not estimate.lost and not _estimate_is_finite(estimate):
            # A detector claiming a NaN point is broken, not merely unsure: stop now, whatever
            # the time stamp says.
            self.stats.non_finite += 1
            return self._stop()
        if self._t_prev is None:
            dt = c.nominal_dt_s
            gap = True
        else:
            dt = now - self._t_prev
            if dt <= 0:
                # A repeated or backwards stamp: the command cannot change in zero time.
                self.stats.bad_time += 1
                return Twist(self._v, self._w)
            gap = dt > c.max_dt_s
            dt = min(dt, c.max_dt_s)
        self._t_prev = now

        tracked = not estimate.lost and estimate.confidence >= c.min_confidence
        if not tracked:
            self.stats.lost += 1
            self._lost_run += 1
            self._b_prev = None
            if self._lost_run > c.lost_frames_to_stop:
                self.stats.stopped_lost += 1
                return self._stop()
            self.stats.held += 1
            k = c.hold_decay_per_frame
            return self._rate_limit(self._v * k, self._w * k, dt)

        self._lost_run = 0
        self.stats.tracked += 1
        if self._camera is not None:
            return self._pursuit(estimate, dt, gap)
        b = self.bearing(estimate.x_px)
        if self._b_prev is None or gap:
            self._b_dot = 0.0
        else:
            raw = (b - self._b_prev) / dt
            # First-order low-pass: the point jitters by a few px per frame.
            a = dt / (c.derivative_tau_s + dt)
            self._b_dot += a * (raw - self._b_dot)
        self._b_prev = b

        w = c.kp_rad_s_per_rad * b + c.kd_rad_s_per_rad_s * self._b_dot
        w = _clamp(w, -c.max_angular_rad_s, c.max_angular_rad_s)
        s_b = max(0.0, 1.0 - abs(b) / c.slow_bearing_rad)
        s_r = 1.0 / (1.0 + abs(self._b_dot) / c.slow_bearing_rate_rad_s)
        s_c = _clamp((estimate.confidence - c.min_confidence) / (1.0 - c.min_confidence), 0, 1)
        v = c.min_linear_m_s + (c.max_linear_m_s - c.min_linear_m_s) * s_b * s_r * s_c
        return self._rate_limit(v, w, dt)

    def _pursuit(self, estimate: LineEstimate, dt: float, gap: bool) -> Twist:
        """The arc through the line's floor point; b_prev/b_dot hold the lateral offset (m)."""
        c = self.config
        pt = self.floor_point(estimate.x_px, estimate.y_px)
        if pt is None:
            self.stats.non_finite += 1
            return self._stop()
        x, y = pt
        d2 = max(x * x + y * y, 1e-4)
        kappa = 2.0 * y / d2
        if self._b_prev is None or gap:
            self._b_dot = 0.0
        else:
            a = dt / (c.derivative_tau_s + dt)
            self._b_dot += a * ((y - self._b_prev) / dt - self._b_dot)
        self._b_prev = y
        s_c = _clamp((estimate.confidence - c.min_confidence) / (1.0 - c.min_confidence), 0, 1)
        v = min(c.max_linear_m_s, math.sqrt(c.max_lateral_accel_m_s2 / max(abs(kappa), 1e-6)))
        v = c.min_linear_m_s + (v - c.min_linear_m_s) * s_c
        w = v * kappa + c.kd_rad_s_per_rad_s * self._b_dot
        w = _clamp(w, -c.max_angular_rad_s, c.max_angular_rad_s)
        return self._rate_limit(max(v, c.min_linear_m_s), w, dt)


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def parse_line_config(data: Any, source: str = "<config>") -> LineControllerConfig:
    """Validate a mapping into a line-controller config; the ``kind`` key picks the model (an
    older kind in :data:`KIND_ALIASES` is read as its new name)."""
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a mapping at the top level, got {type(data).__name__}"
        )
    kind = data.get("kind")
    if isinstance(kind, str) and kind in KIND_ALIASES:
        kind = KIND_ALIASES[kind]
        data = {**data, "kind": kind}
    if not isinstance(kind, str) or kind not in _KINDS:
        got = "missing" if "kind" not in data else f"got {kind!r}"
        raise ConfigError(f"{source}: kind: expected one of {sorted(_KINDS)} ({got})")
    return validate(_KINDS[kind], data, source)  # type: ignore[return-value]


def make_line_controller(
    config: LineControllerConfig,
) -> OriginBotLineController | PdLineController:
    """The controller for a validated config."""
    if isinstance(config, OriginBotLineConfig):
        return OriginBotLineController(config)
    return PdLineController(config)


def load_line_controller(name_or_path: str | Path) -> OriginBotLineController | PdLineController:
    """A controller from a built-in profile name (``originbot_x3``, ``pd``, ``pursuit``, or an
    alias in :data:`PROFILE_ALIASES`) or a YAML file path."""
    key = PROFILE_ALIASES.get(str(name_or_path), str(name_or_path))
    if key in PROFILES:
        path = CONFIG_DIR / PROFILES[key]
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ConfigError(
                f"{path}: not a line-controller profile ({', '.join(sorted(PROFILES))}) "
                "nor an existing YAML file"
            )
    return make_line_controller(parse_line_config(load_yaml(path), str(path)))
