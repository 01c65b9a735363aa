"""Lidar collision monitor: zones in the robot frame that stop, slow or cap a velocity command.

The ``front_sector`` profile (``configs/collision_front_sector.yaml``, alias ``seed``) is the
TurtleBot 4 sign follower's rule: more than 3 returns closer than 0.4 m in a front sector of
+-45 deg stop the robot; written as one ``stop`` zone. The general form follows the Nav2
collision monitor:

* ``stop``: any command becomes zero;
* ``slowdown``: the command is multiplied by ``slowdown_ratio``;
* ``limit``: the command is scaled so that |linear_x| <= ``linear_limit_mps`` and
  |angular_z| <= ``angular_limit_radps`` (both components by one factor, which keeps the arc);
* ``approach``: the zone's shape is the robot's footprint, moved forward along the commanded arc
  for up to ``time_before_collision_s``; if scan points would enter it after time ``t`` the
  command is scaled by ``t / time_before_collision_s``, so that at the scaled speed the time to
  collision stays at the limit.

A zone acts when at least ``min_points`` scan points lie inside it. Among the acting zones the
most restrictive one (the smallest speed ratio) wins. Zone shapes are polygons, circles or
sectors in the robot base frame (REP 103: x forward, y left, m, angles counter-clockwise).

Scan beams are placed by their angle (``angle_min + i * angle_increment``, lidar frame) and
moved into the base frame with the lidar's mounting pose (x, y, yaw relative to base): the
TurtleBot 4's lidar has 0 deg pointing to the robot's right, so its mounting yaw is -90 deg. No beam
index is hard-coded anywhere.

Range semantics follow sensor_msgs/LaserScan: a range r is a point only when
range_min <= r <= range_max; NaN is an erroneous reading, +inf means no return within range_max,
-inf an object closer than range_min, and finite values outside the limits are invalid. None of
them is a point (unless ``negative_inf_as_point`` is set, which places -inf at range_min); each
kind is counted in :class:`ScanReport` and in :attr:`CollisionMonitor.totals`.

If no scan has arrived for longer than ``source_timeout_s`` (by the clock passed to
:meth:`CollisionMonitor.step`, compared with the scan's stamp and, when the caller passes the
clock to :meth:`CollisionMonitor.update_scan`, with the time the scan arrived: the older of the
two counts), the command becomes zero. With the clock, a scan stamped more than
``future_tolerance_s`` ahead of it is refused (``future_stamp``, counted, never used): a lidar
whose clock runs ahead would otherwise never look stale.

Bad input is refused with a :class:`ScanRejected` naming the field (its ``reason`` is the
drop counter's key): ranges that are not a 1-D array, non-finite or implausible geometry
(angles beyond +-2 pi, a zero increment, a scan of more than one turn, an ``angle_max`` that
does not match ``angle_min + (n - 1) * angle_increment``: the count of ranges is wrong).
A scan that cannot be placed is a bad scan: every command is a stop (``bad_scan``) until the
next good one, as for a stale one. Commands are clamped to ``max_linear`` (m/s) and
``max_angular`` (rad/s), both components by one factor (the arc stays), and counted
(``totals.clamped``); :func:`edgedrive.sim.robots.speed_limits` gives a simulated robot's.

The monitor is the last stage before the motors (``cmd_vel_in -> cmd_vel``, as in Nav2): every
command goes through it once. Per scan the caller passes a :class:`~edgedrive.types.LaserScan`
to :meth:`CollisionMonitor.update_scan` (gets a :class:`ScanReport`); per command it calls
:meth:`CollisionMonitor.step` with the :class:`~edgedrive.types.Twist` (m/s, rad/s, base
frame) and the time ``now`` (s, the scans' clock) and gets a :class:`Verdict`, whose ``cmd``
is the command to send. Robot-side: numpy only, no torch.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from edgedrive.config import ConfigError, StrictModel, load_model
from edgedrive.errors import UserError
from edgedrive.types import STOP, LaserScan, Twist

log = logging.getLogger(__name__)

CONFIG_DIR = Path(__file__).parent / "configs"
COLLISION_PROFILES: dict[str, Path] = {
    "front_sector": CONFIG_DIR / "collision_front_sector.yaml",
    "zones": CONFIG_DIR / "collision_zones.yaml",
}
#: Older profile names, still accepted.
COLLISION_PROFILE_ALIASES: dict[str, str] = {"seed": "front_sector"}

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
#: Largest |angle| of a beam (rad): lidars give -pi..pi or 0..2 pi.
MAX_SCAN_ANGLE = 2.0 * math.pi + 1e-6
MAX_BEAMS = 100_000  # far more than any lidar's scan


class ScanRejected(UserError):
    """A scan that is not used; ``reason`` is its drop counter's key."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def scan_geometry_error(scan: LaserScan, n: int) -> str | None:
    """Why a scan of ``n`` ranges cannot be placed (see the module docstring), or None."""
    for name in ("stamp", "angle_min", "angle_max", "angle_increment", "range_min", "range_max"):
        if not math.isfinite(getattr(scan, name)):
            return f"LaserScan.{name} must be finite, got {getattr(scan, name)!r}"
    if abs(scan.angle_min) > MAX_SCAN_ANGLE:
        return f"LaserScan.angle_min must be within +-2 pi rad, got {scan.angle_min!r}"
    inc = scan.angle_increment
    if inc == 0.0:
        return "LaserScan.angle_increment must be non-zero"
    if n > MAX_BEAMS or (n - 1) * abs(inc) > MAX_SCAN_ANGLE:
        return (
            f"LaserScan of {n} ranges at {inc!r} rad apart covers more than one turn"
            f" (at most {MAX_BEAMS} ranges within 2 pi rad)"
        )
    expected_max = scan.angle_min + inc * (n - 1)
    if abs(expected_max - scan.angle_max) > abs(inc) * 1.01:
        return (
            f"LaserScan.angle_max {scan.angle_max:.4f} rad disagrees with angle_min + (n-1) *"
            f" angle_increment = {expected_max:.4f} rad for n = {n} ranges (wrong count?)"
        )
    if abs(scan.angle_max) > MAX_SCAN_ANGLE:
        return f"LaserScan.angle_max must be within +-2 pi rad, got {scan.angle_max!r}"
    if not 0.0 <= scan.range_min < scan.range_max:
        return f"LaserScan needs 0 <= range_min < range_max, got {scan.range_min}, {scan.range_max}"
    return None


XY = tuple[FiniteFloat, FiniteFloat]


# ----------------------------------------------------------------------------- configuration


class LidarMount(StrictModel):
    """The lidar frame's pose in the robot base frame: position in m, yaw in deg (left positive)."""

    x_m: FiniteFloat = 0.0
    y_m: FiniteFloat = 0.0
    yaw_deg: FiniteFloat = 0.0


class PolygonShape(StrictModel):
    """A simple polygon in the base frame; vertices in m, in order (either winding)."""

    type: Literal["polygon"]
    points_m: Annotated[list[XY], Field(min_length=3)]


class CircleShape(StrictModel):
    """A disc in the base frame: centre in m, radius in m."""

    type: Literal["circle"]
    center_m: XY = (0.0, 0.0)
    radius_m: Annotated[float, Field(gt=0, allow_inf_nan=False)]


class SectorShape(StrictModel):
    """An annular sector around the base origin: angles in deg from the robot's x axis
    (counter-clockwise), distances in m from the base origin."""

    type: Literal["sector"]
    angle_min_deg: FiniteFloat
    angle_max_deg: FiniteFloat
    range_max_m: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    range_min_m: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0

    @model_validator(mode="after")
    def _check(self) -> SectorShape:
        width = self.angle_max_deg - self.angle_min_deg
        if not 0 < width <= 360:
            raise ValueError("angle_max_deg must be greater than angle_min_deg by at most 360")
        if self.range_min_m >= self.range_max_m:
            raise ValueError("range_min_m must be less than range_max_m")
        return self


Shape = Annotated[PolygonShape | CircleShape | SectorShape, Field(discriminator="type")]
FootprintShape = Annotated[PolygonShape | CircleShape, Field(discriminator="type")]


class _ZoneBase(StrictModel):
    name: Annotated[str, Field(min_length=1)]
    min_points: Annotated[int, Field(ge=1)] = 1


class _DebouncedZone(_ZoneBase):
    shape: Shape
    # Consecutive scans with >= min_points before the zone acts, and consecutive scans below
    # min_points before it lets go (the front_sector profile uses 1 and 1).
    debounce_scans: Annotated[int, Field(ge=1)] = 1
    release_scans: Annotated[int, Field(ge=1)] = 1


class StopZone(_DebouncedZone):
    action: Literal["stop"]


class SlowdownZone(_DebouncedZone):
    action: Literal["slowdown"]
    slowdown_ratio: Annotated[float, Field(ge=0, le=1)]  # share of the command kept


class LimitZone(_DebouncedZone):
    action: Literal["limit"]
    linear_limit_mps: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    angular_limit_radps: Annotated[float, Field(ge=0, allow_inf_nan=False)]


class ApproachZone(_ZoneBase):
    """The footprint is simulated along the commanded arc; no debounce (it depends on the command)."""

    action: Literal["approach"]
    shape: FootprintShape
    time_before_collision_s: Annotated[float, Field(gt=0, le=30, allow_inf_nan=False)]
    simulation_time_step_s: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)] = 0.1

    @model_validator(mode="after")
    def _check(self) -> ApproachZone:
        if self.time_before_collision_s / self.simulation_time_step_s > 1000:
            raise ValueError("time_before_collision_s / simulation_time_step_s must be <= 1000")
        return self


Zone = Annotated[StopZone | SlowdownZone | LimitZone | ApproachZone, Field(discriminator="action")]


class CollisionConfig(StrictModel):
    """A collision-monitor profile (see the module docstring)."""

    profile: str = "custom"
    lidar: LidarMount = LidarMount()
    source_timeout_s: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    negative_inf_as_point: bool = False
    zones: Annotated[list[Zone], Field(min_length=1)]

    @model_validator(mode="after")
    def _unique_names(self) -> CollisionConfig:
        dup = [n for n, c in Counter(z.name for z in self.zones).items() if c > 1]
        if dup:
            raise ValueError(f"zone names must be unique; repeated: {dup}")
        return self


def load_collision_config(source: str | Path = "front_sector") -> CollisionConfig:
    """Load a profile by name (``front_sector``, ``zones``: the shipped YAML files; or an alias in
    :data:`COLLISION_PROFILE_ALIASES`) or from a YAML path."""
    key = COLLISION_PROFILE_ALIASES.get(str(source), str(source))
    path = COLLISION_PROFILES.get(key, Path(source))
    return load_model(CollisionConfig, path)


# ----------------------------------------------------------------------------- geometry


class _CompiledShape:
    """A zone shape as arrays, with a vectorized inside test and a bounding radius (m)."""

    def __init__(self, shape: PolygonShape | CircleShape | SectorShape) -> None:
        self.kind = shape.type
        if isinstance(shape, PolygonShape):
            v = np.asarray(shape.points_m, dtype=np.float64)
            self.xi, self.yi = v[:, 0], v[:, 1]
            self.xj, self.yj = np.roll(self.xi, -1), np.roll(self.yi, -1)
            dy = self.yj - self.yi
            # Horizontal edges never satisfy the crossing condition; a zero slope avoids 0/0.
            self.inv_slope = np.divide(
                self.xj - self.xi, dy, out=np.zeros_like(dy), where=dy != 0.0
            )
            self.bbox = (v[:, 0].min(), v[:, 0].max(), v[:, 1].min(), v[:, 1].max())
            self.bound = float(np.hypot(v[:, 0], v[:, 1]).max())
        elif isinstance(shape, CircleShape):
            self.cx, self.cy = shape.center_m
            self.r2 = shape.radius_m**2
            self.bound = math.hypot(self.cx, self.cy) + shape.radius_m
        else:
            self.a0 = math.radians(shape.angle_min_deg)
            self.width = math.radians(shape.angle_max_deg - shape.angle_min_deg)
            self.rmin2 = shape.range_min_m**2
            self.rmax2 = shape.range_max_m**2
            self.bound = shape.range_max_m

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean mask of the points (x, y in m, base frame) that lie inside the shape."""
        if self.kind == "circle":
            return (x - self.cx) ** 2 + (y - self.cy) ** 2 <= self.r2
        if self.kind == "sector":
            d2 = x * x + y * y
            ang = np.mod(np.arctan2(y, x) - self.a0, 2.0 * math.pi)
            return (d2 <= self.rmax2) & (d2 >= self.rmin2) & (ang <= self.width)
        x0, x1, y0, y1 = self.bbox
        cand = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        out = np.zeros(x.shape, dtype=bool)
        idx = np.flatnonzero(cand)
        if idx.size == 0:
            return out
        px, py = x.ravel()[idx, None], y.ravel()[idx, None]
        # Even-odd crossing test, all points against all edges at once.
        crosses = (self.yi > py) != (self.yj > py)
        x_at = self.xi + (py - self.yi) * self.inv_slope
        inside = np.logical_xor.reduce(crosses & (px < x_at), axis=1)
        out.ravel()[idx] = inside
        return out


def arc_poses(
    linear_x: float, angular_z: float, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses (x m, y m, yaw rad) reached at times t (s) from the origin at constant (v, w)."""
    theta = angular_z * t
    if abs(angular_z) > 1e-9:
        radius = linear_x / angular_z
        return radius * np.sin(theta), radius * (1.0 - np.cos(theta)), theta
    return linear_x * t, np.zeros_like(t), theta


# ----------------------------------------------------------------------------- results


@dataclass(slots=True)
class ScanReport:
    """What one scan contained, beam by beam, and how many points each zone saw."""

    stamp: float
    n_beams: int
    n_points: int
    n_nan: int
    n_pos_inf: int
    n_neg_inf: int
    n_below_min: int  # finite readings < range_min (invalid, not points)
    n_above_max: int  # finite readings > range_max (invalid, not points)
    zone_counts: dict[str, int]
    active: dict[str, bool]  # debounced state of each stop/slowdown/limit zone after this scan


@dataclass(frozen=True, slots=True)
class Verdict:
    """The monitor's decision for one command.

    action is ``none``, a zone action (``stop``, ``slowdown``, ``limit``, ``approach``) or a
    safety stop (``timeout``, ``no_scan``, ``bad_scan``, ``invalid_cmd``); ratio is the factor
    applied to both components of the command (0 = stop), the speed clamp included;
    ``clamped``: the command was over ``max_linear`` or ``max_angular``.
    """

    cmd: Twist
    action: str
    ratio: float
    zone: str | None = None
    time_to_collision_s: float | None = None
    reason: str = ""
    clamped: bool = False

    @property
    def stopped(self) -> bool:
        return self.ratio == 0.0


_PRIORITY = {"stop": 0, "approach": 1, "limit": 2, "slowdown": 3}


@dataclass(slots=True)
class _ZoneState:
    hits: int = 0  # consecutive scans at or above min_points
    misses: int = 0  # consecutive scans below min_points
    active: bool = False


@dataclass(slots=True)
class _Totals:
    scans: int = 0
    beams: int = 0
    points: int = 0
    nan: int = 0
    pos_inf: int = 0
    neg_inf: int = 0
    below_min: int = 0
    above_max: int = 0
    rejected: Counter[str] = field(default_factory=Counter)  # scans refused, by reason
    timeouts: int = 0  # step calls answered with a timeout / no-scan stop
    clamped: int = 0  # commands over max_linear or max_angular, scaled down
    by_action: Counter[str] = field(default_factory=Counter)


# ----------------------------------------------------------------------------- monitor


class CollisionMonitor:
    """Filters velocity commands against the latest lidar scan (see the module docstring).

    Call :meth:`update_scan` for every scan and :meth:`step` for every command. The original
    Bool flag is :attr:`obstacle` (some ``stop`` zone is active). ``max_linear`` (m/s) and
    ``max_angular`` (rad/s): the speed clamp (None: no clamp, for a simulator that limits
    speeds itself); ``future_tolerance_s``: how far ahead of the clock passed to
    :meth:`update_scan` a stamp may be.
    """

    def __init__(
        self,
        config: CollisionConfig,
        *,
        max_linear: float | None = None,
        max_angular: float | None = None,
        future_tolerance_s: float = 0.2,
    ) -> None:
        for name, value in (
            ("max_linear", max_linear), ("max_angular", max_angular),
            ("future_tolerance_s", future_tolerance_s),
        ):  # fmt: skip
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise UserError(f"CollisionMonitor: {name} must be finite and >= 0, got {value}")
        self.config = config
        self.max_linear = max_linear
        self.max_angular = max_angular
        self.future_tolerance_s = future_tolerance_s
        m = config.lidar
        self._mount = (m.x_m, m.y_m, math.radians(m.yaw_deg))
        self._shapes = {z.name: _CompiledShape(z.shape) for z in config.zones}
        self._states = {z.name: _ZoneState() for z in config.zones if z.action != "approach"}
        self._beam_key: tuple[float, float, int] | None = None
        self._cos = self._sin = np.empty(0)
        self._px = self._py = np.empty(0)
        self._last_stamp: float | None = None
        self._last_arrival: float | None = None
        self._bad: str | None = None  # why the latest scan was bad (commands stop), or None
        self.last_report: ScanReport | None = None
        self.totals = _Totals()

    # -- scans

    def _beam_dirs(self, scan: LaserScan, n: int) -> tuple[np.ndarray, np.ndarray]:
        key = (scan.angle_min, scan.angle_increment, n)
        if key != self._beam_key:
            # Beam directions in the base frame; cached because a lidar's geometry is fixed.
            ang = scan.angle_min + scan.angle_increment * np.arange(n) + self._mount[2]
            self._cos, self._sin = np.cos(ang), np.sin(ang)
            self._beam_key = key
        return self._cos, self._sin

    def _refuse(self, reason: str, message: str, stop: bool) -> ScanRejected:
        """Count a refused scan; with ``stop``, commands stop until the next good scan."""
        self.totals.rejected[reason] += 1
        if stop:
            self._bad = message
        return ScanRejected(reason, message)

    def update_scan(self, scan: LaserScan, now: float | None = None) -> ScanReport:
        """Take a scan: extract points in the base frame and update each zone's debounce state.

        ``now``: the clock at arrival (s, the one :meth:`step` gets), or None offline (the
        stamp is then the arrival). A refused scan raises :class:`ScanRejected`."""
        if now is not None and not (scan.stamp - now <= self.future_tolerance_s):
            # Never used, and no stop of its own: the stale rule stops the robot if only such
            # scans come, and the true scans around one are still used.
            raise self._refuse(
                "future_stamp",
                f"LaserScan stamp {scan.stamp!r} s is more than future_tolerance_s "
                f"{self.future_tolerance_s:g} s ahead of the clock {now!r} s",
                stop=False,
            )
        try:
            ranges = np.asarray(scan.ranges, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise self._refuse("bad_scan", f"LaserScan.ranges: {err}", stop=True) from None
        if ranges.ndim != 1 or ranges.size == 0:
            raise self._refuse(
                "bad_scan",
                f"LaserScan.ranges must be a non-empty 1-D array, got shape {ranges.shape}",
                stop=True,
            )
        n = ranges.size
        why = scan_geometry_error(scan, n)
        if why is not None:
            raise self._refuse("bad_scan", why, stop=True)
        self._bad = None
        cos, sin = self._beam_dirs(scan, n)

        nan = np.isnan(ranges)
        pos_inf = ranges == np.inf
        neg_inf = ranges == -np.inf
        finite = ~(nan | pos_inf | neg_inf)
        with np.errstate(invalid="ignore"):
            below = finite & (ranges < scan.range_min)
            above = finite & (ranges > scan.range_max)
        valid = finite & ~below & ~above
        r = ranges
        if self.config.negative_inf_as_point and neg_inf.any():
            r = np.where(neg_inf, scan.range_min, ranges)
            valid = valid | neg_inf
        rv = r[valid]
        mx, my, _ = self._mount
        self._px = mx + rv * cos[valid]
        self._py = my + rv * sin[valid]
        self._last_stamp = scan.stamp
        self._last_arrival = scan.stamp if now is None else now

        counts: dict[str, int] = {}
        for zone in self.config.zones:
            if zone.action == "approach":
                continue
            c = int(np.count_nonzero(self._shapes[zone.name].contains(self._px, self._py)))
            counts[zone.name] = c
            st = self._states[zone.name]
            if c >= zone.min_points:
                st.hits += 1
                st.misses = 0
                if not st.active and st.hits >= zone.debounce_scans:
                    st.active = True
                    log.info("zone %s active: %d points (min %d)", zone.name, c, zone.min_points)
            else:
                st.misses += 1
                st.hits = 0
                if st.active and st.misses >= zone.release_scans:
                    st.active = False
                    log.info("zone %s clear", zone.name)

        t = self.totals
        t.scans += 1
        t.beams += n
        t.points += int(rv.size)
        report = ScanReport(
            stamp=scan.stamp,
            n_beams=n,
            n_points=int(rv.size),
            n_nan=int(nan.sum()),
            n_pos_inf=int(pos_inf.sum()),
            n_neg_inf=int(neg_inf.sum()),
            n_below_min=int(below.sum()),
            n_above_max=int(above.sum()),
            zone_counts=counts,
            active={k: s.active for k, s in self._states.items()},
        )
        t.nan += report.n_nan
        t.pos_inf += report.n_pos_inf
        t.neg_inf += report.n_neg_inf
        t.below_min += report.n_below_min
        t.above_max += report.n_above_max
        self.last_report = report
        return report

    @property
    def points(self) -> np.ndarray:
        """The latest scan's points in the base frame, shape (N, 2), m."""
        return np.column_stack([self._px, self._py])

    @property
    def obstacle(self) -> bool:
        """The original Bool "obstacle" flag: some stop zone is active (debounced)."""
        return any(self._states[z.name].active for z in self.config.zones if z.action == "stop")

    def scan_age(self, now: float) -> float:
        """Seconds since the latest scan: since the older of its stamp and its arrival (inf
        before the first scan; NaN for a non-finite ``now``)."""
        if self._last_stamp is None or self._last_arrival is None:
            return math.inf
        return now - min(self._last_stamp, self._last_arrival)

    def stop_reason(self, now: float) -> str | None:
        """Why every command at ``now`` is a stop whatever the zones say (no scan yet, a bad
        latest scan, a stale one), or None."""
        if self._last_stamp is None:
            return "no scan received yet"
        if self._bad is not None:
            return f"bad scan: {self._bad}"
        age = self.scan_age(now)
        if not age <= self.config.source_timeout_s:  # NaN: stale
            return f"last scan {age:.3f} s old > source_timeout_s {self.config.source_timeout_s}"
        return None

    def clamp(self, cmd: Twist) -> tuple[Twist, float]:
        """``cmd`` scaled by one factor so that |linear_x| <= max_linear and |angular_z| <=
        max_angular, and the factor (1: unchanged). ``cmd`` must be finite."""
        ratio = 1.0
        if self.max_linear is not None and abs(cmd.linear_x) > self.max_linear:
            ratio = self.max_linear / abs(cmd.linear_x)
        if self.max_angular is not None and abs(cmd.angular_z) > self.max_angular:
            ratio = min(ratio, self.max_angular / abs(cmd.angular_z))
        if ratio == 1.0:
            return cmd, 1.0
        out = Twist(cmd.linear_x * ratio, cmd.angular_z * ratio)
        # A product rounded up past the limit (1e308 * tiny) is set to the limit itself.
        lin = (
            out.linear_x
            if self.max_linear is None
            else float(np.clip(out.linear_x, -self.max_linear, self.max_linear))
        )
        ang = (
            out.angular_z
            if self.max_angular is None
            else float(np.clip(out.angular_z, -self.max_angular, self.max_angular))
        )
        return Twist(lin, ang), ratio

    # -- commands

    def time_to_collision(self, zone: ApproachZone, cmd: Twist) -> float | None:
        """First time (s) at which >= min_points scan points lie inside the zone's footprint
        moved along the arc of ``cmd``, or None if none within ``time_before_collision_s``."""
        shape = self._shapes[zone.name]
        horizon = zone.time_before_collision_s
        v, w = cmd.linear_x, cmd.angular_z
        # The footprint's points stay within shape.bound of the robot origin, which moves at
        # most |v| * horizon: farther points can never be hit.
        reach = abs(v) * horizon + shape.bound
        near = self._px * self._px + self._py * self._py <= reach * reach
        # ... and within shape.bound of the path's line or circle (centre (0, v/w)).
        if abs(w) > 1e-9 and abs(v / w) < 1e3:
            radius = v / w
            near &= np.abs(np.hypot(self._px, self._py - radius) - abs(radius)) <= shape.bound
        else:
            near &= np.abs(self._py) <= shape.bound
        if np.count_nonzero(near) < zone.min_points:
            return None
        px, py = self._px[near], self._py[near]
        n_steps = math.ceil(horizon / zone.simulation_time_step_s - 1e-9)
        t = np.minimum(np.arange(n_steps + 1) * zone.simulation_time_step_s, horizon)
        if v == 0.0 and w == 0.0:
            t = t[:1]
        x, y, yaw = arc_poses(v, w, t)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        dx, dy = px[None, :] - x[:, None], py[None, :] - y[:, None]
        # Points in the robot frame at each future pose.
        qx, qy = c * dx + s * dy, c * dy - s * dx
        counts = shape.contains(qx, qy).sum(axis=1)
        hit = np.flatnonzero(counts >= zone.min_points)
        return float(t[hit[0]]) if hit.size else None

    def step(self, cmd: Twist, now: float) -> Verdict:
        """The command made safe against the latest scan, at time ``now`` (s, same clock as the
        scan stamps)."""
        verdict = self._decide(cmd, now)
        self.totals.by_action[verdict.action] += 1
        return verdict

    def _decide(self, cmd: Twist, now: float) -> Verdict:
        if not cmd.is_finite():
            return Verdict(STOP, "invalid_cmd", 0.0, reason=f"non-finite command {cmd}")
        why = self.stop_reason(now)
        if why is not None:
            action = "no_scan" if self._last_stamp is None else "timeout"
            if self._bad is not None:
                action = "bad_scan"
            else:
                self.totals.timeouts += 1
            return Verdict(STOP, action, 0.0, reason=why)
        cmd, clamp = self.clamp(cmd)
        if clamp < 1.0:
            self.totals.clamped += 1
        verdict = self._zones(cmd)
        if clamp == 1.0:
            return verdict
        limits = f"clamped to max_linear {self.max_linear}, max_angular {self.max_angular}"
        return dataclasses.replace(
            verdict,
            ratio=verdict.ratio * clamp,
            clamped=True,
            reason=f"{verdict.reason}; {limits}" if verdict.reason else limits,
        )

    def _zones(self, cmd: Twist) -> Verdict:
        """The most restrictive acting zone's verdict on ``cmd`` (finite, clamped)."""

        best: tuple[float, int, str, str, float | None] | None = None
        for zone in self.config.zones:
            ttc = None
            if zone.action == "approach":
                ttc = self.time_to_collision(zone, cmd)
                if ttc is None:
                    continue
                ratio = ttc / zone.time_before_collision_s
            elif not self._states[zone.name].active:
                continue
            elif zone.action == "stop":
                ratio = 0.0
            elif zone.action == "slowdown":
                ratio = zone.slowdown_ratio
            else:
                ratio = 1.0
                if abs(cmd.linear_x) > zone.linear_limit_mps:
                    ratio = zone.linear_limit_mps / abs(cmd.linear_x)
                if abs(cmd.angular_z) > zone.angular_limit_radps:
                    ratio = min(ratio, zone.angular_limit_radps / abs(cmd.angular_z))
            cand = (ratio, _PRIORITY[zone.action], zone.name, zone.action, ttc)
            if best is None or cand[:2] < best[:2]:
                best = cand
        if best is None or best[0] >= 1.0:
            return Verdict(cmd, "none", 1.0)
        ratio, _, name, action, ttc = best
        out = STOP if ratio == 0.0 else Twist(cmd.linear_x * ratio, cmd.angular_z * ratio)
        reason = f"zone {name} ({action})"
        if ttc is not None:
            reason += f": time to collision {ttc:.2f} s"
        return Verdict(out, action, ratio, zone=name, time_to_collision_s=ttc, reason=reason)


# --------------------------------------------------------------------------------------------
# Hazards reported by the robot's base (a Create 3's /hazard_detection)
# --------------------------------------------------------------------------------------------

#: irobot_create_msgs/HazardDetection's type constants, by the name ``hazard_stop`` uses.
HAZARD_TYPES: dict[str, int] = {
    "backup_limit": 0,
    "bump": 1,
    "cliff": 2,
    "stall": 3,
    "wheel_drop": 4,
    "object_proximity": 5,
}
#: The hazards that stop the robot by default: it touched something, or a wheel is over an
#: edge or off the floor. backup_limit and stall are the base's own business (it already
#: refuses to back up further); object_proximity is the IR sensors' early warning.
DEFAULT_HAZARD_STOP = ("bump", "cliff", "wheel_drop")


def parse_hazard_types(text: str, where: str) -> frozenset[int]:
    """A comma-separated list of hazard names (:data:`HAZARD_TYPES`) as type numbers;
    ConfigError naming ``where`` for an unknown name."""
    names = [t.strip().lower() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in HAZARD_TYPES]
    if bad:
        raise ConfigError(
            f"{where}: unknown hazard {', '.join(bad)}; choose from {', '.join(HAZARD_TYPES)}"
        )
    return frozenset(HAZARD_TYPES[n] for n in names)


class HazardStop:
    """A stop source fed by the base's hazard reports (bump, cliff, wheel drop).

    ``update(types, now)`` takes one report (the type numbers of its detections, s on the
    caller's clock). The robot is stopped from a report holding a stop type until ``hold_s``
    after the last such report, or at once when a report holds none: a base that reports
    hazards only while they last (and one that reports every cycle) both release it. A report
    from the future (a stamp more than ``future_tolerance_s`` ahead) is refused by the caller.
    """

    def __init__(self, stop_types: frozenset[int], hold_s: float) -> None:
        self.stop_types = stop_types
        self.hold_s = float(hold_s)
        self.last_hazard: float | None = None
        self.active: list[str] = []
        self.reports = 0
        self.stops = 0  # reports that held a stop type
        self.seen: dict[str, int] = {}

    def update(self, types: list[int], now: float) -> bool:
        """One report; True when it holds a stop type (the caller stops now)."""
        self.reports += 1
        names = [n for n, v in HAZARD_TYPES.items() if v in types]
        for name in names:
            self.seen[name] = self.seen.get(name, 0) + 1
        stopping = [n for n in names if HAZARD_TYPES[n] in self.stop_types]
        if stopping:
            self.stops += 1
            self.last_hazard = now
            self.active = stopping
            return True
        self.last_hazard = None  # an all-clear report releases the stop at once
        self.active = []
        return False

    def stop_reason(self, now: float) -> str | None:
        """Why the robot must stop now (``hazard: bump``), or None."""
        if self.last_hazard is None or not now - self.last_hazard <= self.hold_s:
            return None
        return f"hazard: {', '.join(self.active)}"
