"""The closed-loop sign scenarios: worlds, start poses and what the robot is expected to do.

One :class:`Scenario` is a world, a start pose, how long to drive and what must happen: the
signs acted on in order, the checkpoints passed, an obstacle stop, a stale-scan stop.
:func:`all_scenarios` lists the ones the sign demo drives: one per sign class on a straight,
a static and a crossing obstacle, a stale lidar, and the built-in sign course
(``sim/worlds/signs_route.yaml``). Lengths in m, angles in rad (start yaw) or deg (sign
facing), times in s. :mod:`edgedrive.eval.sign_scenarios` drives them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from edgedrive.signs import SIGN_CLASSES
from edgedrive.sim.world import (
    BoxObstacleSpec,
    FloorSpec,
    LineSpec,
    MotionSpec,
    SignSpec,
    WorldSpec,
    load_world,
)

COURSE_WORLD = "signs_route"
SIGN_LATERAL_M = -0.3  # signs stand 0.3 m to the right of the robot's path


@dataclass
class Scenario:
    """A world, a start pose (x, y m; yaw rad) and what should happen."""

    name: str
    world: WorldSpec
    start: tuple[float, float, float]
    duration_s: float
    expected_signs: list[str] = field(default_factory=list)  # in the order they should act
    checkpoints: list[tuple[float, float]] = field(default_factory=list)
    checkpoint_radius_m: float = 0.3
    stale_scan_after_s: float | None = None
    expect_obstacle_stop: bool = False
    # Stop early once every checkpoint is passed, every expected sign acted on and the robot has
    # been driving on (not approaching, turning or stopped at a sign) for this long (s).
    end_after_done_s: float | None = None
    condition: str = "nominal"
    description: str = ""


def _straight_world(name: str, signs: list[SignSpec], obstacles: list | None = None) -> WorldSpec:
    """A 5 x 3.4 m grey floor with a tape line along x (y = 0), arena walls."""
    return WorldSpec(
        name=name,
        floor=FloorSpec(size=(5.0, 3.4), texture="noise", color=(172, 172, 168)),  # type: ignore[arg-type]
        line=LineSpec(waypoints=[(-2.4, 0.0), (2.4, 0.0)], closed=False),
        signs=signs,
        obstacles=obstacles or [],
    )


def _sign_at(cls: str, x: float, y: float = SIGN_LATERAL_M, facing_deg: float = 180.0) -> SignSpec:
    return SignSpec(class_name=cls, x=x, y=y, yaw_deg=facing_deg)  # type: ignore[arg-type]


_SIGN_X = 0.0
_START = (-1.5, 0.0, 0.0)


def sign_scenario(cls: str) -> Scenario:
    """One sign of class ``cls`` on a straight, 0.3 m right of the path, 1.5 m ahead."""
    if cls not in SIGN_CLASSES:
        raise ValueError(f"unknown sign class {cls!r}; expected one of {list(SIGN_CLASSES)}")
    world = _straight_world(f"sign_{cls}", [_sign_at(cls, _SIGN_X)])
    duration = {"bump": 34.0, "stop": 14.0}.get(cls, 16.0)
    return Scenario(
        f"sign_{cls}",
        world,
        _START,
        duration,
        expected_signs=[cls],
        description=f"{cls} sign 1.5 m ahead, 0.3 m right of the path",
    )


def obstacle_scenario(leave_at_s: float = 10.0) -> Scenario:
    """A box on the path 1.3 m ahead that slides out of the way at ``leave_at_s``."""
    box = BoxObstacleSpec(
        type="box",
        center=(-0.2, 0.0),
        size=(0.14, 0.14, 0.15),
        motion=MotionSpec(waypoints=[(-0.2, 1.0)], speed=0.4, mode="once", start_time=leave_at_s),
    )
    world = _straight_world("static_obstacle", [], [box])
    return Scenario(
        "static_obstacle",
        world,
        _START,
        leave_at_s + 8.0,
        checkpoints=[(1.0, 0.0)],
        expect_obstacle_stop=True,
        description=f"box on the path 1.3 m ahead; it moves away at t = {leave_at_s:.0f} s",
    )


def crossing_scenario() -> Scenario:
    """A box crossing the path ahead once (right to left) at 0.15 m/s."""
    box = BoxObstacleSpec(
        type="box",
        center=(-0.2, -1.0),
        size=(0.12, 0.12, 0.15),
        color=(200, 60, 50),
        motion=MotionSpec(waypoints=[(-0.2, 1.2)], speed=0.15, mode="once"),
    )
    world = _straight_world("crossing_obstacle", [], [box])
    return Scenario(
        "crossing_obstacle",
        world,
        _START,
        20.0,
        checkpoints=[(0.5, 0.0), (1.5, 0.0)],
        description="a box crosses the path 1.3 m ahead at 0.15 m/s",
    )


def stale_scan_scenario(stale_after_s: float = 3.0) -> Scenario:
    """Scans stop reaching the monitor at ``stale_after_s``: the robot must stop."""
    world = _straight_world("stale_scan", [])
    return Scenario(
        "stale_scan",
        world,
        _START,
        stale_after_s + 4.0,
        stale_scan_after_s=stale_after_s,
        description=f"no scans reach the collision monitor after t = {stale_after_s:.0f} s",
    )


# Checkpoints of the built-in course (sim/worlds/signs_route.yaml), in driving order.
COURSE_START = (-2.8, -2.2, 0.0)
COURSE_SIGNS = [
    "speed_30",
    "left_turn",
    "bump",
    "right_turn",
    "speed_10",
    "straight",
    "left_turn",
    "stop",
]
COURSE_CHECKPOINTS = [
    (-1.6, -2.2),
    (-0.4, -2.2),
    (-0.4, -0.9),
    (-0.4, 0.5),
    (1.1, 0.5),
    (2.6, 0.5),
    (2.6, 1.7),
]


def course_scenario(world: str | WorldSpec = COURSE_WORLD) -> Scenario:
    """The sign course: four straights, three turns, speed, bump and straight signs, a stop."""
    w = load_world(world) if isinstance(world, str) else world
    return Scenario(
        "sign_course",
        w,
        COURSE_START,
        150.0,
        expected_signs=list(COURSE_SIGNS),
        checkpoints=list(COURSE_CHECKPOINTS),
        end_after_done_s=1.5,
        description="east, left, north, right, east, left, north to a stop sign",
    )


def all_scenarios() -> list[Scenario]:
    """Every scenario the demo drives: one per sign class, the obstacles, stale scan, course."""
    return [
        *(sign_scenario(c) for c in SIGN_CLASSES),
        obstacle_scenario(),
        crossing_scenario(),
        stale_scan_scenario(),
        course_scenario(),
    ]
