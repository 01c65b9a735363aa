"""Vertical objects of a world: road signs on posts and obstacles (boxes, cylinders, walls).

Geometry (:class:`WorldObjects`): where every object is at a simulated time t (s), what the
lidar sees of it (segments and circles, m) and how far the robot's footprint is from it. The
camera's view of them (drawing and :class:`SignTruth`) is :mod:`edgedrive.sim.object_render`.

Frames: world x, y on the floor, z up (REP 103), m. A sign's face looks towards its yaw (the
face normal); seen from the front, its texture's columns run to the face's right.

:class:`SignTruth` is the geometry of one sign in view, as the camera sees it: its box, how
much of it is visible, from which angle. The simulator reports geometry only; what counts as
a label, an ignore region or nothing is decided by one rule in
:func:`edgedrive.sim.sign_data.classify_sign`.

The lidar sees a box or a wall as the four edges of its footprint, a cylinder as a circle and
a sign as its post only (a circle of ``post_radius``): a 2D lidar's beam plane is assumed to
pass below the face. The robot's collision footprint is a circle of the robot spec's
``footprint_radius`` about the base origin, tested against the same footprints (posts
included) and against the arena walls when the world has them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from edgedrive.geometry import wrap_angle
from edgedrive.signs import sign_index
from edgedrive.sim.world import (
    BoxObstacleSpec,
    CylinderObstacleSpec,
    MotionSpec,
    SignSpec,
    WallObstacleSpec,
    WorldSpec,
)

# -- ground truth records ----------------------------------------------------------------------


@dataclass(frozen=True)
class SignTruth:
    """One sign in view (front or back of its face at least partly inside the image and in
    front of the near plane), as the camera sees it.

    ``box_xyxy`` is the exact bounding box of the sign's *shape* (the face's alpha > 0.5, not
    the square plate), in pixel-edge coordinates (pixel (i, j) covers [i, i+1) x [j, j+1), so
    a box over the whole image is (0, 0, W, H)), clipped to the image: the full (amodal) box,
    parts hidden behind nearer objects inside it. ``visible_fraction`` is the share of the
    shape's area the camera sees: pixels left after nearer objects are drawn over it, times
    the share of the projected face inside the image. ``legend_visible_fraction`` is the same
    for the face's legend (:func:`~edgedrive.sim.sign_faces.legend_box`: a speed sign's
    leading digit), None for faces without one.
    """

    index: int  # position in the world's ``signs`` list
    class_id: int  # index in edgedrive.signs.SIGN_CLASSES
    class_name: str
    box_xyxy: tuple[float, float, float, float]  # px, pixel edges, clipped to the image
    visible_fraction: float  # 0..1, after occlusion and truncation
    distance_m: float  # camera centre to the face centre, m
    depth_m: float  # the face centre along the optical axis, m
    facing: bool  # the camera sees the front of the face
    view_angle_deg: float  # between the face normal and the direction to the camera
    truncated: bool  # part of the face lies outside the image
    # 0..1, the same for the face's legend (sign_faces.legend_box: the speed signs' leading
    # digit); None for faces without one, or when it was not computed.
    legend_visible_fraction: float | None = None

    @property
    def width_px(self) -> float:
        return self.box_xyxy[2] - self.box_xyxy[0]

    @property
    def height_px(self) -> float:
        return self.box_xyxy[3] - self.box_xyxy[1]


@dataclass(frozen=True)
class ObstacleState:
    """Where an obstacle is at one step: centre (m) and yaw (rad) in the world frame."""

    index: int  # position in the world's ``obstacles`` list
    kind: str  # box, cylinder or wall
    x: float
    y: float
    yaw: float
    moving: bool


# -- geometry ----------------------------------------------------------------------------------


class Route:
    """An obstacle's motion as a pure function of time: its centre along a polyline."""

    def __init__(self, start: tuple[float, float], spec: MotionSpec):
        pts = [start, *spec.waypoints]
        if spec.mode == "loop":
            pts.append(start)
        self.points = np.array(pts, np.float64)
        seg = np.hypot(*np.diff(self.points, axis=0).T)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.cum[-1])
        self.spec = spec

    def position(self, t: float) -> tuple[float, float]:
        """The centre (m) at time ``t`` (s)."""
        sp = self.spec
        d = sp.phase + sp.speed * max(t - sp.start_time, 0.0)
        if self.length <= 0:
            d = 0.0
        elif sp.mode == "loop":
            d = d % self.length
        elif sp.mode == "ping_pong":
            d = d % (2 * self.length)
            d = 2 * self.length - d if d > self.length else d
        else:
            d = min(d, self.length)
        return (
            float(np.interp(d, self.cum, self.points[:, 0])),
            float(np.interp(d, self.cum, self.points[:, 1])),
        )


@dataclass
class Obstacle:
    """An obstacle's footprint: a box (half sizes hx along yaw, hy across) or a cylinder."""

    index: int
    kind: str  # box, cylinder, wall
    x0: float  # position at rest (no motion) / the route's start, m
    y0: float
    yaw: float
    height: float
    color: tuple[int, int, int]  # RGB
    hx: float = 0.0
    hy: float = 0.0
    radius: float = 0.0
    route: Route | None = None
    x: float = 0.0
    y: float = 0.0

    def __post_init__(self) -> None:
        self.x, self.y = self.x0, self.y0

    @property
    def round(self) -> bool:
        return self.kind == "cylinder"

    def segments(self) -> np.ndarray:
        """The footprint's four edges at the current position, (4, 4) of x1, y1, x2, y2."""
        c = self._corners()
        return np.hstack([c, np.roll(c, -1, axis=0)])

    def _corners(self) -> np.ndarray:
        ca, sa = math.cos(self.yaw), math.sin(self.yaw)
        loc = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], np.float64) * (self.hx, self.hy)
        return loc @ np.array([[ca, sa], [-sa, ca]]) + (self.x, self.y)

    def distance(self, px: float, py: float) -> float:
        """Signed distance (m) from a floor point to the footprint (< 0 inside)."""
        dx, dy = px - self.x, py - self.y
        if self.round:
            return math.hypot(dx, dy) - self.radius
        ca, sa = math.cos(self.yaw), math.sin(self.yaw)
        qx, qy = abs(ca * dx + sa * dy) - self.hx, abs(-sa * dx + ca * dy) - self.hy
        outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
        return outside + min(max(qx, qy), 0.0)


@dataclass
class PlacedSign:
    """A sign resolved to a world pose: post at (x, y) m, face normal ``yaw`` rad."""

    index: int
    spec: SignSpec
    class_id: int
    x: float
    y: float
    yaw: float


def resolve_sign(world: WorldSpec, i: int) -> PlacedSign:
    """World pose of ``world.signs[i]`` (see :class:`~edgedrive.sim.world.SignSpec`)."""
    sg = world.signs[i]
    path = world.path
    if sg.s is not None:
        p = path.point_at(sg.s)
        tangent = path.yaw_at(sg.s)
        x = float(p[0] - sg.offset * math.sin(tangent))
        y = float(p[1] + sg.offset * math.cos(tangent))
    else:
        x, y = float(sg.x), float(sg.y)  # type: ignore[arg-type]
        tangent = path.project((x, y)).tangent_yaw
    yaw = math.radians(sg.yaw_deg) if sg.yaw_deg is not None else tangent + math.pi
    yaw += math.radians(sg.yaw_offset_deg)
    return PlacedSign(i, sg, sign_index(sg.class_name), x, y, wrap_angle(yaw))


def _obstacle(i: int, spec) -> Obstacle:
    if isinstance(spec, WallObstacleSpec):
        (x1, y1), (x2, y2) = spec.start, spec.end
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        ob = Obstacle(
            i, "wall", cx, cy, math.atan2(y2 - y1, x2 - x1), spec.height, spec.color,
            hx=math.hypot(x2 - x1, y2 - y1) / 2, hy=spec.thickness / 2,
        )  # fmt: skip
    elif isinstance(spec, BoxObstacleSpec):
        ob = Obstacle(
            i, "box", *spec.center, math.radians(spec.yaw_deg), spec.size[2], spec.color,
            hx=spec.size[0] / 2, hy=spec.size[1] / 2,
        )  # fmt: skip
    elif isinstance(spec, CylinderObstacleSpec):
        ob = Obstacle(i, "cylinder", *spec.center, 0.0, spec.height, spec.color, radius=spec.radius)
    else:  # pragma: no cover - the schema admits no other type
        raise TypeError(f"obstacles[{i}]: unknown obstacle {spec!r}")
    if spec.motion is not None:
        ob.route = Route((ob.x0, ob.y0), spec.motion)
    return ob


class WorldObjects:
    """The signs and obstacles of a world, moved to a simulated time by :meth:`update`."""

    def __init__(self, world: WorldSpec):
        self.world = world
        self.signs = [resolve_sign(world, i) for i in range(len(world.signs))]
        self.obstacles = [_obstacle(i, o) for i, o in enumerate(world.obstacles)]
        self.moving = [o for o in self.obstacles if o.route is not None]
        self.t = 0.0
        self.update(0.0)

    def __bool__(self) -> bool:
        return bool(self.signs or self.obstacles)

    def update(self, t: float) -> None:
        """Move every moving obstacle to its position at time ``t`` (s)."""
        self.t = t
        for o in self.moving:
            o.x, o.y = o.route.position(t)  # type: ignore[union-attr]

    @staticmethod
    def _lidar(obstacles, signs) -> tuple[np.ndarray, np.ndarray]:
        segs = [o.segments() for o in obstacles if not o.round]
        circ = [(o.x, o.y, o.radius) for o in obstacles if o.round]
        circ += [(s.x, s.y, s.spec.post_radius) for s in signs]
        return (
            np.vstack(segs) if segs else np.zeros((0, 4)),
            np.array(circ, np.float64).reshape(-1, 3),
        )

    def static_lidar_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Segments (S, 4) and circles (C, 3) of everything that never moves (posts included)."""
        return self._lidar([o for o in self.obstacles if o.route is None], self.signs)

    def moving_lidar_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Segments and circles of the moving obstacles at the current time."""
        return self._lidar(self.moving, [])

    def clearance(self, x: float, y: float, radius: float) -> float:
        """Distance (m) from a robot footprint circle at (x, y) to the nearest obstacle, sign
        post or arena wall; <= 0 is a collision, inf when there is nothing."""
        d = math.inf
        for o in self.obstacles:
            d = min(d, o.distance(x, y))
        for s in self.signs:
            d = min(d, math.hypot(x - s.x, y - s.y) - s.spec.post_radius)
        if self.world.walls:
            hx, hy = self.world.floor.size[0] / 2, self.world.floor.size[1] / 2
            d = min(d, hx - abs(x), hy - abs(y))
        return d - radius

    def states(self) -> list[ObstacleState]:
        return [
            ObstacleState(o.index, o.kind, o.x, o.y, o.yaw, o.route is not None)
            for o in self.obstacles
        ]
