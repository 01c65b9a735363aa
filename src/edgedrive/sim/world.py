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
"""

from __future__ import annotations

from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from edgedrive.config import ConfigError, StrictModel, load_model
from edgedrive.sim.path import Path as LinePath
from edgedrive.sim.textures import FloorTexture

Channel = Annotated[int, Field(ge=0, le=255)]
RGB = tuple[Channel, Channel, Channel]
XY = tuple[float, float]
Positive = Annotated[float, Field(gt=0)]


class FloorSpec(StrictModel):
    """The floor rectangle, centred on the world origin."""

    size: tuple[Annotated[float, Field(gt=0.2, le=50.0)], Annotated[float, Field(gt=0.2, le=50.0)]]
    texture: FloorTexture = FloorTexture.plain
    color: RGB = (200, 196, 188)
    texture_scale: Annotated[float, Field(gt=0.05, le=20.0)] = 1.0
    beyond_color: RGB = (70, 70, 72)  # what the camera sees past the floor's edge
    wall_color: RGB = (215, 215, 210)  # the background above the horizon


class LineSpec(StrictModel):
    """The guide line: a centreline through waypoints (m), smoothed, with a tape width (m)."""

    waypoints: list[XY] = Field(min_length=2)
    closed: bool = True
    width: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02
    color: RGB = (22, 22, 22)


class PatchSpec(StrictModel):
    """A rectangle of tape or paper on the floor."""

    type: Literal["patch"]
    center: XY
    size: tuple[Positive, Positive]
    yaw_deg: float = 0.0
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
    waypoints: list[XY] = Field(min_length=2)
    width: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02
    color: RGB = (22, 22, 22)


class BorderSpec(StrictModel):
    """A lane border drawn parallel to the guide line at a lateral offset (m, > 0 = left)."""

    type: Literal["border"]
    offset: float
    width: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02
    color: RGB = (230, 230, 230)


Distractor = Annotated[
    PatchSpec | StainSpec | CrossingLineSpec | BorderSpec, Field(discriminator="type")
]


class StartSpec(StrictModel):
    """Where an episode starts: arc length along the line (m), a lateral offset (m, > 0 left)
    and a heading offset from the line's tangent (deg)."""

    s: Annotated[float, Field(ge=0)] = 0.0
    lateral_offset: Annotated[float, Field(ge=-0.5, le=0.5)] = 0.0
    yaw_offset_deg: Annotated[float, Field(ge=-90, le=90)] = 0.0


class WorldSpec(StrictModel):
    """A simulator world. Signs and obstacles are added by later schema versions."""

    name: str
    description: str = ""
    floor: FloorSpec
    line: LineSpec
    distractors: list[Distractor] = Field(default_factory=list)
    walls: bool = True  # arena walls along the floor's edge, seen by the lidar
    start: StartSpec = StartSpec()

    @model_validator(mode="after")
    def _check_geometry(self) -> WorldSpec:
        hx, hy = self.floor.size[0] / 2, self.floor.size[1] / 2
        if self.line.closed and len(self.line.waypoints) < 3:
            raise ValueError("line.waypoints: a closed line needs at least 3 waypoints")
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
        return self

    @cached_property
    def path(self) -> LinePath:
        return LinePath(self.line.waypoints, closed=self.line.closed)


BUILTIN_WORLDS = ("oval", "figure8", "test_track")


def builtin_world_path(name: str) -> Path:
    return Path(str(resources.files("edgedrive.sim") / "worlds" / f"{name}.yaml"))


def load_world(name_or_path: str | Path) -> WorldSpec:
    """Load a built-in world by name, or a world YAML file by path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return load_model(WorldSpec, p)
    if str(name_or_path) in BUILTIN_WORLDS:
        return load_model(WorldSpec, builtin_world_path(str(name_or_path)))
    raise ConfigError(
        f"unknown world {str(name_or_path)!r}: give a YAML file path or one of {', '.join(BUILTIN_WORLDS)}"
    )
