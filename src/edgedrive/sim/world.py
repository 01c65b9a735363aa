"""World files: the floor, the guide line and distractors, in YAML, validated.

World frame: x, y on the floor in m, origin at the floor's centre, z up (REP 103).
Colours are ``[r, g, b]`` with components 0..255.

A world file looks like::

    name: oval
    floor: {size: [4.0, 3.0], texture: wood, color: [196, 160, 120]}
    line:
      closed: true
      width: 0.02          # m; electrical tape is 0.018-0.025
      color: [20, 20, 20]
      waypoints: [[1.4, 0.0], [0.99, 0.64], ...]
    distractors:
      - {type: patch, center: [0.5, 0.2], size: [0.1, 0.05], yaw_deg: 30, color: [40, 40, 40]}
    start: {s: 0.0}
    signs:                 # road signs on thin posts (the TurtleBot 4 sign course's classes)
      - {class_name: stop, s: 2.0, offset: -0.3}      # beside the line, facing the robot
      - {class_name: bump, x: 0.5, y: 1.0, yaw_deg: 180}
    obstacles:             # boxes, cylinders and walls; any of them may move
      - {type: box, center: [1.0, 0.0], size: [0.15, 0.15, 0.15], yaw_deg: 10}
      - type: box
        center: [0.0, -0.4]
        size: [0.12, 0.12, 0.12]
        motion: {waypoints: [[0.0, 0.4]], speed: 0.1}   # back and forth across the line
      - {type: cylinder, center: [-1.0, 0.3], radius: 0.05, height: 0.2}
      - {type: wall, start: [-1.5, -1.0], end: [-0.5, -1.0], height: 0.3}

A floor may instead be a photograph of a real floor, rectified top-down (what
``edgedrive world from-photos`` writes)::

    floor: {size: [3.2, 2.4], image: floor.png, image_resolution: 0.002}

``image`` is a PNG or JPEG path relative to the world file (an ``s3://``/``gs://`` world finds it
beside itself in the same upload); its columns run along world +x and its rows along world -y,
covering the floor rectangle exactly: ``image_resolution`` m per pixel times its size in pixels
must equal ``floor.size`` (within a pixel). The guide line is drawn over it as over any floor.

Every number must be finite, and a world is bounded so that loading and simulating it stays
quick: at most :data:`MAX_WAYPOINTS` waypoints per line, :data:`MAX_ITEMS` distractors, signs
and obstacles each, a line at most :data:`MAX_LINE_LENGTH_M` long (through its waypoints) and
at least :data:`MIN_LINE_LENGTH_M`, consecutive waypoints at least :data:`MIN_WAYPOINT_GAP_M`
apart, sizes at most :data:`MAX_SIZE_M`, angles within +-:data:`MAX_ANGLE_DEG`, arc lengths
at most :data:`MAX_ARC_M` and times at most :data:`MAX_TIME_S`. (The YAML file itself is
bounded by :func:`edgedrive.config.load_yaml`.)
"""

from __future__ import annotations

import math
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Final, Literal

from pydantic import Field, model_validator

from edgedrive.config import ConfigError, StrictModel, load_model, load_yaml, validate
from edgedrive.signs import SIGN_CLASSES
from edgedrive.sim.path import Path as LinePath
from edgedrive.sim.sign_faces import SIGN_POST_HEIGHT_M, SIGN_SIZE_M
from edgedrive.sim.textures import MAX_FLOOR_IMAGE_PX, FloorTexture, floor_image_size

MAX_WAYPOINTS: Final = 5000  # per line (guide line, crossing line, motion route)
MAX_ITEMS: Final = 200  # distractors, signs, obstacles: each list
MAX_LINE_LENGTH_M: Final = 1000.0  # through the waypoints; the path is sampled every 5 mm
MIN_LINE_LENGTH_M: Final = 0.1
MIN_WAYPOINT_GAP_M: Final = 0.001  # consecutive waypoints closer than this make no direction
MAX_SIZE_M: Final = 50.0  # the largest floor side; no object or offset needs more
MAX_ANGLE_DEG: Final = 360.0
MAX_ARC_M: Final = 1.0e5  # arc lengths along the line (s, phase); closed lines wrap
MAX_TIME_S: Final = 86400.0  # a day, as `record --duration`

Channel = Annotated[int, Field(ge=0, le=255)]
RGB = tuple[Channel, Channel, Channel]
XY = tuple[float, float]
Positive = Annotated[float, Field(gt=0, le=MAX_SIZE_M)]
Angle = Annotated[float, Field(ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)]
Offset = Annotated[float, Field(ge=-MAX_SIZE_M, le=MAX_SIZE_M)]
Arc = Annotated[float, Field(ge=0, le=MAX_ARC_M)]
Waypoints = Annotated[list[XY], Field(min_length=2, max_length=MAX_WAYPOINTS)]


def check_polyline(where: str, pts: list[XY], closed: bool, min_length: float) -> None:
    """Raise ValueError unless consecutive points are apart and the total length is in range.

    Checked before the line is smoothed and sampled, which would divide by a zero length or
    allocate one sample per 5 mm of an absurd length.
    """
    seq = [*pts, pts[0]] if closed else list(pts)
    total = 0.0
    for k in range(len(seq) - 1):
        gap = math.dist(seq[k], seq[k + 1])
        if gap < MIN_WAYPOINT_GAP_M:
            j = (k + 1) % len(pts)
            raise ValueError(
                f"{where}[{k}] and [{j}] are {gap:.4g} m apart; consecutive waypoints must be at "
                f"least {MIN_WAYPOINT_GAP_M} m apart"
            )
        total += gap
    if not min_length <= total <= MAX_LINE_LENGTH_M:
        raise ValueError(
            f"{where}: the line through the waypoints is {total:.4g} m long; expected "
            f"{min_length:g} to {MAX_LINE_LENGTH_M:g} m"
        )


class FloorSpec(StrictModel):
    """The floor rectangle, centred on the world origin."""

    size: tuple[Annotated[float, Field(gt=0.2, le=50.0)], Annotated[float, Field(gt=0.2, le=50.0)]]
    texture: FloorTexture = FloorTexture.plain
    color: RGB = (200, 196, 188)
    texture_scale: Annotated[float, Field(gt=0.05, le=20.0)] = 1.0
    beyond_color: RGB = (70, 70, 72)  # what the camera sees past the floor's edge
    wall_color: RGB = (215, 215, 210)  # the background above the horizon
    # A top-down photo of the floor instead of the procedural texture (path relative to the
    # world file; load_world makes it absolute), at image_resolution m per pixel.
    image: Annotated[str, Field(min_length=1, max_length=4096)] | None = None
    image_resolution: Annotated[float, Field(ge=0.0002, le=0.05)] | None = None

    @model_validator(mode="after")
    def _check_image(self) -> FloorSpec:
        if self.image is None:
            if self.image_resolution is not None:
                raise ValueError("image_resolution: given without an image")
            return self
        if self.image_resolution is None:
            raise ValueError(
                f"image: {self.image}: give image_resolution, the image's metres per pixel"
            )
        if self.texture != FloorTexture.plain:
            raise ValueError(
                f"image: {self.image}: give either an image or a procedural texture "
                f"({self.texture}), not both"
            )
        try:
            w_px, h_px = floor_image_size(self.image)
        except ValueError as err:
            raise ValueError(f"image: {err}") from None
        res = self.image_resolution
        want = (round(self.size[0] / res), round(self.size[1] / res))
        if abs(w_px - self.size[0] / res) > 1.0 or abs(h_px - self.size[1] / res) > 1.0:
            raise ValueError(
                f"image: {self.image} is {w_px}x{h_px} px, at {res:g} m/px "
                f"{w_px * res:.4g} x {h_px * res:.4g} m, but floor.size is "
                f"[{self.size[0]:g}, {self.size[1]:g}] m (expected {want[0]}x{want[1]} px)"
            )
        if w_px * h_px > MAX_FLOOR_IMAGE_PX:
            raise ValueError(
                f"image: {self.image} is {w_px}x{h_px} px, more than {MAX_FLOOR_IMAGE_PX:,} "
                "pixels; use a coarser image_resolution"
            )
        return self
        if self.image_resolution is None:
            raise ValueError(
                f"image {self.image}: give image_resolution, the image's metres per pixel"
            )
        if self.texture != FloorTexture.plain:
            raise ValueError(
                f"image {self.image}: give either an image or a procedural texture "
                f"({self.texture}), not both"
            )
        w_px, h_px = floor_image_size(self.image)  # ValueError naming the file
        res = self.image_resolution
        want = (round(self.size[0] / res), round(self.size[1] / res))
        if abs(w_px - self.size[0] / res) > 1.0 or abs(h_px - self.size[1] / res) > 1.0:
            raise ValueError(
                f"image {self.image}: {w_px}x{h_px} px at {res:g} m/px covers "
                f"{w_px * res:.4g} x {h_px * res:.4g} m, but floor.size is "
                f"[{self.size[0]:g}, {self.size[1]:g}] m (expected {want[0]}x{want[1]} px)"
            )
        if w_px * h_px > MAX_FLOOR_IMAGE_PX:
            raise ValueError(
                f"image {self.image}: {w_px}x{h_px} px is more than {MAX_FLOOR_IMAGE_PX:,} "
                "pixels; use a coarser image_resolution"
            )
        return self


class LineSpec(StrictModel):
    """The guide line: a centreline through waypoints (m), smoothed, with a tape width (m)."""

    waypoints: Waypoints
    closed: bool = True
    width: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02
    color: RGB = (22, 22, 22)


class PatchSpec(StrictModel):
    """A rectangle of tape or paper on the floor."""

    type: Literal["patch"]
    center: XY
    size: tuple[Positive, Positive]
    yaw_deg: Angle = 0.0
    color: RGB = (30, 30, 30)


class StainSpec(StrictModel):
    """A soft-edged stain (water, oil, dirt)."""

    type: Literal["stain"]
    center: XY
    radius: Annotated[float, Field(gt=0, le=5.0)]
    color: RGB = (120, 110, 100)
    softness: Annotated[float, Field(ge=0, le=1)] = 0.5


class CrossingLineSpec(StrictModel):
    """A second tape line, e.g. one that crosses the guide line."""

    type: Literal["crossing_line"]
    waypoints: Waypoints
    width: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02
    color: RGB = (22, 22, 22)


class BorderSpec(StrictModel):
    """A lane border drawn parallel to the guide line at a lateral offset (m, > 0 = left)."""

    type: Literal["border"]
    offset: Offset
    width: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02
    color: RGB = (230, 230, 230)


Distractor = Annotated[
    PatchSpec | StainSpec | CrossingLineSpec | BorderSpec, Field(discriminator="type")
]


class StartSpec(StrictModel):
    """Where an episode starts: arc length along the line (m), a lateral offset (m, > 0 left)
    and a heading offset from the line's tangent (deg)."""

    s: Arc = 0.0
    lateral_offset: Annotated[float, Field(ge=-0.5, le=0.5)] = 0.0
    yaw_offset_deg: Annotated[float, Field(ge=-90, le=90)] = 0.0


SignClass = Literal[SIGN_CLASSES]  # type: ignore[valid-type]


class SignSpec(StrictModel):
    """A road sign: a square face of ``size`` m on a thin post, its bottom edge ``post_height``
    m above the floor.

    Placed either by arc length ``s`` along the line (m) and a lateral ``offset`` (m, > 0 left of
    the direction of travel), or by world ``x``, ``y`` (m). ``yaw_deg`` is the world direction the
    face looks towards (its normal); by default the face looks back along the line at the point
    nearest the sign, i.e. at a robot driving towards it. ``yaw_offset_deg`` turns it from there.
    """

    class_name: SignClass
    s: Arc | None = None
    offset: Offset = 0.3
    x: float | None = None
    y: float | None = None
    yaw_deg: Angle | None = None
    yaw_offset_deg: Angle = 0.0
    size: Annotated[float, Field(gt=0.02, le=1.0)] = SIGN_SIZE_M
    post_height: Annotated[float, Field(ge=0, le=2.0)] = SIGN_POST_HEIGHT_M
    post_radius: Annotated[float, Field(gt=0.002, le=0.1)] = 0.008
    post_color: RGB = (150, 150, 155)
    back_color: RGB = (170, 170, 175)  # what is seen from behind

    @model_validator(mode="after")
    def _placement(self) -> SignSpec:
        by_s, by_xy = self.s is not None, (self.x is not None, self.y is not None)
        if by_s and any(by_xy):
            raise ValueError("give either s (with offset) or x and y, not both")
        if not by_s and not all(by_xy):
            raise ValueError("give s (arc length along the line, m) or both x and y (m)")
        return self


class MotionSpec(StrictModel):
    """How an obstacle moves: its centre goes from its start position through ``waypoints``
    (world m) at ``speed`` m/s. ``ping_pong`` turns back at the last waypoint, ``loop`` returns
    to the start and repeats, ``once`` stops at the last waypoint. ``phase`` (m) is how far
    along that route it already is at t = 0; ``start_time`` (s) delays the start."""

    waypoints: list[XY] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    speed: Annotated[float, Field(gt=0, le=5.0)]
    mode: Literal["ping_pong", "loop", "once"] = "ping_pong"
    phase: Arc = 0.0
    start_time: Annotated[float, Field(ge=0, le=MAX_TIME_S)] = 0.0


class BoxObstacleSpec(StrictModel):
    """A box standing on the floor: footprint ``size[0]`` along its yaw x ``size[1]``, height
    ``size[2]`` (m)."""

    type: Literal["box"]
    center: XY
    size: tuple[Positive, Positive, Positive]
    yaw_deg: Angle = 0.0
    color: RGB = (176, 134, 86)  # cardboard
    motion: MotionSpec | None = None


class CylinderObstacleSpec(StrictModel):
    """An upright cylinder (a bin, a bottle, a person's leg), radius and height in m."""

    type: Literal["cylinder"]
    center: XY
    radius: Annotated[float, Field(gt=0.005, le=5.0)]
    height: Positive
    color: RGB = (60, 110, 170)
    motion: MotionSpec | None = None


class WallObstacleSpec(StrictModel):
    """A straight wall from ``start`` to ``end`` (m), ``thickness`` and ``height`` in m. With a
    motion, the waypoints are positions of the wall's midpoint."""

    type: Literal["wall"]
    start: XY
    end: XY
    height: Positive = 0.3
    thickness: Annotated[float, Field(gt=0.002, le=1.0)] = 0.02
    color: RGB = (225, 222, 215)
    motion: MotionSpec | None = None

    @model_validator(mode="after")
    def _length(self) -> WallObstacleSpec:
        if math.dist(self.start, self.end) < 0.01:
            raise ValueError("a wall needs start and end at least 0.01 m apart")
        return self

    @property
    def center(self) -> XY:
        return ((self.start[0] + self.end[0]) / 2, (self.start[1] + self.end[1]) / 2)


Obstacle = Annotated[
    BoxObstacleSpec | CylinderObstacleSpec | WallObstacleSpec, Field(discriminator="type")
]


class WorldSpec(StrictModel):
    """A simulator world: floor, guide line, distractors, signs and obstacles."""

    name: str
    description: str = ""
    floor: FloorSpec
    line: LineSpec
    distractors: list[Distractor] = Field(default_factory=list, max_length=MAX_ITEMS)
    walls: bool = True  # arena walls along the floor's edge, seen by the lidar
    start: StartSpec = StartSpec()
    signs: list[SignSpec] = Field(default_factory=list, max_length=MAX_ITEMS)
    obstacles: list[Obstacle] = Field(default_factory=list, max_length=MAX_ITEMS)

    @model_validator(mode="after")
    def _check_geometry(self) -> WorldSpec:
        hx, hy = self.floor.size[0] / 2, self.floor.size[1] / 2
        if self.line.closed and len(self.line.waypoints) < 3:
            raise ValueError("line.waypoints: a closed line needs at least 3 waypoints")
        check_polyline("line.waypoints", self.line.waypoints, self.line.closed, MIN_LINE_LENGTH_M)
        for j, d in enumerate(self.distractors):
            if isinstance(d, CrossingLineSpec):
                check_polyline(f"distractors[{j}].waypoints", d.waypoints, False, 0.0)
        for i, (x, y) in enumerate(self.line.waypoints):
            if not (-hx <= x <= hx and -hy <= y <= hy):
                raise ValueError(
                    f"line.waypoints[{i}]: ({x}, {y}) lies outside the floor "
                    f"(x in [{-hx}, {hx}], y in [{-hy}, {hy}] m)"
                )
        for j, d in enumerate(self.distractors):
            pts = d.waypoints if isinstance(d, CrossingLineSpec) else [getattr(d, "center", (0, 0))]
            for x, y in pts:
                if not (-hx <= x <= hx and -hy <= y <= hy):
                    raise ValueError(
                        f"distractors[{j}]: point ({x}, {y}) lies outside the floor "
                        f"(x in [{-hx}, {hx}], y in [{-hy}, {hy}] m)"
                    )
        if not self.line.closed and self.start.s > self.path.length:
            raise ValueError(
                f"start.s: {self.start.s} m is beyond the end of the line ({self.path.length:.2f} m)"
            )

        def inside(where: str, x: float, y: float) -> None:
            if not (-hx <= x <= hx and -hy <= y <= hy):
                raise ValueError(
                    f"{where}: point ({x}, {y}) lies outside the floor "
                    f"(x in [{-hx}, {hx}], y in [{-hy}, {hy}] m)"
                )

        for i, sg in enumerate(self.signs):
            if sg.s is not None:
                if not self.line.closed and sg.s > self.path.length:
                    raise ValueError(
                        f"signs[{i}].s: {sg.s} m is beyond the end of the line "
                        f"({self.path.length:.2f} m)"
                    )
                p = self.path.point_at(sg.s)
                yaw = self.path.yaw_at(sg.s)
                x = float(p[0] - sg.offset * math.sin(yaw))
                y = float(p[1] + sg.offset * math.cos(yaw))
                inside(f"signs[{i}] (s={sg.s}, offset={sg.offset})", x, y)
            else:
                inside(f"signs[{i}].x/y", sg.x, sg.y)  # type: ignore[arg-type]
        for i, ob in enumerate(self.obstacles):
            if isinstance(ob, WallObstacleSpec):
                inside(f"obstacles[{i}].start", *ob.start)
                inside(f"obstacles[{i}].end", *ob.end)
            else:
                inside(f"obstacles[{i}].center", *ob.center)
            if ob.motion is not None:
                for k, (x, y) in enumerate(ob.motion.waypoints):
                    inside(f"obstacles[{i}].motion.waypoints[{k}]", x, y)
        return self

    @cached_property
    def path(self) -> LinePath:
        return LinePath(self.line.waypoints, closed=self.line.closed)


BUILTIN_WORLDS = ("oval", "figure8", "test_track", "signs_course", "signs_route")


def builtin_world_path(name: str) -> Path:
    return Path(str(resources.files("edgedrive.sim") / "worlds" / f"{name}.yaml"))


def load_world(name_or_path: str | Path) -> WorldSpec:
    """Load a built-in world by name (a name wins over a file of that name), or a world YAML
    file by path or ``s3://``/``gs://`` URL."""
    from edgedrive.profile_source import local_file, names_a_file

    name = str(name_or_path)
    if name in BUILTIN_WORLDS:
        return load_model(WorldSpec, builtin_world_path(name))
    if names_a_file(name):
        data = load_yaml(local_file(name))  # a str: an s3:// URL keeps its //
        return validate(WorldSpec, _image_beside(data, name), source=name)
    raise ConfigError(
        f"unknown world {str(name_or_path)!r}: give a YAML file path or one of {', '.join(BUILTIN_WORLDS)}"
    )


def _image_beside(data: object, source: str) -> object:
    """``data`` with a relative ``floor.image`` made absolute beside the world file ``source``
    (for an ``s3://``/``gs://`` world, the object beside it, fetched into the local cache)."""
    floor = data.get("floor") if isinstance(data, dict) else None
    image = floor.get("image") if isinstance(floor, dict) else None
    if not isinstance(image, str) or not image or Path(image).is_absolute():
        return data
    from edgedrive.storage.urls import is_remote

    if is_remote(source):
        from edgedrive.storage.paths import input_file

        resolved = str(input_file(source.rsplit("/", 1)[0] + "/" + image))
    else:
        resolved = str(Path(source).resolve().parent / image)
    return {**data, "floor": {**floor, "image": resolved}}
