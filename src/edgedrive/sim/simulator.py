"""The lock-step simulator: robot kinematics, camera, lidar and ground truth on a simulated clock.

One :meth:`Simulator.step` advances the clock by one camera period (1/rate_hz s) and returns an
:class:`Observation`: the camera frame, a lidar scan when one is due, odometry and ground truth.
Nothing here waits on a wall clock, so it runs as fast as the CPU allows.

Ground truth of the line point (the contract's label convention)
----------------------------------------------------------------
The label is where the guide line's centreline crosses the middle row of the line-follower crop
(row 112 of the 960x224 crop, row 272 of the frame), in crop pixels (x right, y down):

* The centreline ahead of the robot is projected into the image, in the order it would be driven.
  The first place where it crosses the middle row inside the image is the label; y is then 112.
* If it does not cross the middle row inside the image (a sharp turn, the line leaving the view),
  the label is the visible centreline point inside the crop closest to the middle row (the first
  along the path among equals), so y differs from 112 — what a person clicking the line would do.
* If no part of the centreline lies inside the crop, ``line_visible`` is false and the label is
  NaN. Dataset builders count such frames and skip them for the line task. The label is
  geometric: an obstacle standing on the line hides it in the image but not in the label.

Signs, obstacles and collisions
-------------------------------
The world's signs and obstacles (:mod:`edgedrive.sim.objects`) are drawn by the camera and seen
by the lidar; moving obstacles follow their motion as a function of the simulated clock. Each
observation carries ``signs`` (one :class:`~edgedrive.sim.objects.SignTruth` per sign in view,
with its box, visible fraction, distance and the label rule documented in that module) and
``obstacles`` (where each obstacle is). The robot's footprint circle is tested against the
obstacles, sign posts and arena walls every step: ``GroundTruth.collision`` is true while it
touches one, ``collisions`` counts the contacts since reset (a contact that lasts several
steps counts once) and ``clearance_m`` is the distance to the nearest one. By default a
collision is only reported (the robot drives through, so an evaluation can count it); with
``stop_on_collision`` a step that would move the robot deeper into an obstacle is undone and the
robot stopped.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from edgedrive.camera import Camera, CameraSpec, load_camera
from edgedrive.geometry import wrap_angle
from edgedrive.sim.conditions import ConditionSpec, get_condition, sample
from edgedrive.sim.lidar import Lidar, LidarSpec
from edgedrive.sim.object_render import ObjectLayer
from edgedrive.sim.objects import ObstacleState, SignTruth, WorldObjects
from edgedrive.sim.render import Renderer, Scene
from edgedrive.sim.robots import Car, CarSpec, DiffDrive, RobotSpec, load_robot, make_robot
from edgedrive.sim.world import WorldSpec, load_world
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Pose2D, Twist

_LOOK_BEHIND_M = 0.1
_LOOK_AHEAD_MAX_M = 2.5  # for cameras whose crop reaches the horizon


@dataclass(frozen=True)
class GroundTruth:
    """What the simulator knows exactly at one step. Lengths in m, angles in rad, points in px."""

    stamp: float
    pose: Pose2D
    cross_track_error_m: float  # signed distance base->centreline, > 0 when left of the line
    heading_error_rad: float  # robot yaw minus the line's direction, in [-pi, pi)
    s_m: float  # arc length of the closest centreline point
    progress_m: float  # distance driven along the line since reset (can go down when reversing)
    laps: (
        int  # completed laps (closed lines) since reset; 1 once the end of an open line is reached
    )
    curvature: float  # 1/m of the line at s, > 0 turning left
    line_visible: bool  # some of the centreline is inside the line-follower crop
    line_x_px: float  # label in crop pixels, NaN when not visible
    line_y_px: float
    line_on_mid_row: bool  # the label lies on the crop's middle row
    world: str
    condition: str
    collision: bool = False  # the robot's footprint touches an obstacle, sign post or wall
    collisions: int = 0  # contacts since reset, each counted once however long it lasts
    clearance_m: float = math.inf  # footprint to the nearest obstacle, post or wall, m

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pose"] = {"x": self.pose.x, "y": self.pose.y, "yaw": self.pose.yaw}
        return d

    def message_fields(self) -> dict:
        """The fields of its edgedrive_msgs/GroundTruth message (``messages.TRUTH_FIELDS``)."""
        return {
            "x": self.pose.x,
            "y": self.pose.y,
            "yaw": self.pose.yaw,
            "cross_track_error_m": self.cross_track_error_m,
            "heading_error_rad": self.heading_error_rad,
            "progress_m": self.progress_m,
            "lap": self.laps,
            "line_visible": self.line_visible,
            "line_x_px": self.line_x_px,
            "line_y_px": self.line_y_px,
            "world": self.world,
            "condition": self.condition,
        }


@dataclass
class Observation:
    """One step's outputs. ``scan`` is None on steps where the lidar has no new scan."""

    step: int
    stamp: float
    image: Image | None
    scan: LaserScan | None
    odom: Odometry
    truth: GroundTruth
    signs: list[SignTruth] = field(default_factory=list)  # signs in view, by index
    obstacles: list[ObstacleState] = field(default_factory=list)


class Simulator:
    """A world, a robot with a camera and a lidar, and a condition for the appearance."""

    def __init__(
        self,
        world: WorldSpec | str | Path = "oval",
        robot: RobotSpec | str = "originbot",
        camera: CameraSpec | str = "originbot_x3",
        lidar: LidarSpec | None = None,
        condition: str = "nominal",
        seed: int = 0,
        render: bool = True,
        render_rows: tuple[int, int] | None = None,
        conditions_file: str | None = None,
        texture_resolution: float = 0.002,
        stop_on_collision: bool = False,
        sign_truth: bool = True,
    ):
        self.world = load_world(world) if isinstance(world, str | Path) else world
        self.robot_spec = load_robot(robot) if isinstance(robot, str) else robot
        self.camera = Camera(load_camera(camera) if isinstance(camera, str) else camera)
        self.lidar_spec = lidar if lidar is not None else LidarSpec()
        self.conditions_file = conditions_file
        self.condition = condition
        self.condition_spec: ConditionSpec = get_condition(condition, conditions_file)
        self.render_enabled = render
        self.render_rows = render_rows
        self.texture_resolution = texture_resolution
        self.path = self.world.path
        self.dt = 1.0 / self.camera.spec.rate_hz
        self.crop_rows = self.camera.line_crop_rows()
        self._look_ahead = self._crop_reach()
        self._seed = seed
        self.stop_on_collision = stop_on_collision
        self.objects = WorldObjects(self.world)
        # Sign ground truth without colours, for frames rendered in part or not at all.
        self._sign_layer = (
            ObjectLayer(self.objects, self.camera) if sign_truth and self.objects.signs else None
        )
        self._segments, self._circles = self._static_geometry()
        self._episode = 0
        self.reset(seed=seed)

    def _crop_reach(self) -> float:
        """How far along the line (m) the label search must look: the farthest floor point in
        the crop, plus the camera's offset and a margin (the line may curve back into view)."""
        cam = self.camera
        top = self.crop_rows[0]
        corners = cam.pixel_to_floor(
            (0.0, 0.0, 0.0), np.array([[0.0, top], [cam.width - 1.0, top]])
        )
        if not np.isfinite(corners).all():
            return _LOOK_AHEAD_MAX_M
        return float(
            min(np.hypot(corners[:, 0], corners[:, 1]).max() * 1.5 + 0.2, _LOOK_AHEAD_MAX_M)
        )

    @property
    def is_car(self) -> bool:
        return isinstance(self.robot_spec, CarSpec)

    def _static_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        segs = []
        if self.world.walls:
            hx, hy = self.world.floor.size[0] / 2, self.world.floor.size[1] / 2
            c = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
            segs = [(*c[i], *c[(i + 1) % 4]) for i in range(4)]
        walls = np.array(segs, np.float64).reshape(-1, 4)
        o_segs, o_circles = self.objects.static_lidar_geometry()
        return np.vstack([walls, o_segs]), o_circles

    # -- episode ---------------------------------------------------------------------------

    def start_pose(
        self, s: float | None = None, lateral: float | None = None, yaw_offset: float = 0.0
    ):
        st = self.world.start
        s = st.s if s is None else s
        lateral = st.lateral_offset if lateral is None else lateral
        p = self.path.point_at(s)
        yaw = self.path.yaw_at(s)
        n = np.array([-math.sin(yaw), math.cos(yaw)])
        xy = p + lateral * n
        return (
            float(xy[0]),
            float(xy[1]),
            wrap_angle(yaw + math.radians(st.yaw_offset_deg) + yaw_offset),
        )

    def reset(
        self,
        seed: int | None = None,
        condition: str | None = None,
        pose: tuple[float, float, float] | None = None,
        s: float | None = None,
        rebuild_scene: bool = True,
    ) -> Observation:
        """Start an episode: a new appearance sample (unless ``rebuild_scene`` is False) and a
        start pose (the world's start, arc length ``s``, or an explicit ``pose``)."""
        if seed is not None:
            self._seed = seed
            self._episode = 0
        self.rng = np.random.default_rng([self._seed, self._episode])
        self._episode += 1
        if condition is not None and condition != self.condition:
            self.condition = condition
            self.condition_spec = get_condition(condition, self.conditions_file)
            rebuild_scene = True
        if rebuild_scene or not hasattr(self, "scene"):
            self.appearance = sample(self.condition, self.condition_spec, self.rng)
            if self.render_enabled:
                self.scene = Scene(self.world, self.appearance, self.rng, self.texture_resolution)
                self.renderer = Renderer(self.camera, self.scene, self.rng, self.objects)
        self.robot: DiffDrive | Car = make_robot(self.robot_spec, self.rng)
        self.lidar = Lidar(self.lidar_spec, self.rng)
        start = pose if pose is not None else self.start_pose(s)
        self.robot.reset(start)
        self.t = 0.0
        self.step_count = 0
        proj = self.path.project(start[:2])
        self._s = proj.s
        self._progress = 0.0
        self._scans = 0
        self.collided = False
        self._collisions = 0
        self._in_contact = False
        self._blocked = False
        self.objects.update(0.0)
        return self._observe()

    # -- stepping --------------------------------------------------------------------------

    def step(self, cmd: Twist | CarCommand) -> Observation:
        """Apply ``cmd`` for one camera period and return the new observation."""
        if self.is_car:
            if not isinstance(cmd, CarCommand):
                raise TypeError(
                    f"robot {self.robot_spec.name!r} is a car: send a CarCommand, not {type(cmd).__name__}"
                )
        elif not isinstance(cmd, Twist):
            raise TypeError(
                f"robot {self.robot_spec.name!r} is a differential drive: send a Twist, not {type(cmd).__name__}"
            )
        before = self.robot.pose.copy()
        self.robot.step(cmd, self.dt)  # type: ignore[arg-type]
        self.step_count += 1
        self.t = self.step_count * self.dt  # no accumulated float drift
        self.objects.update(self.t)
        self._blocked = False
        if self.stop_on_collision:
            after = self._clearance(self.robot.pose)
            # Undo only moves into an obstacle, so a robot an obstacle ran into can back out.
            if after <= 0 and after < self._clearance(before):
                self.robot.pose = before
                self.robot.v = 0.0
                if isinstance(self.robot, DiffDrive):
                    self.robot.w = 0.0
                self.robot._actual = (0.0, 0.0)
                self._blocked = True
        return self._observe()

    def _clearance(self, pose) -> float:
        return self.objects.clearance(
            float(pose[0]), float(pose[1]), self.robot_spec.footprint_radius
        )

    def _track(self, xy: np.ndarray):
        # One step moves the robot a few cm; 0.3 m either side keeps the tracking local (at a
        # crossing the other branch is far away along the line) and cheap.
        proj = self.path.project(xy, near_s=self._s, window=0.3)
        ds = proj.s - self._s
        if self.path.closed:
            ds = (ds + self.path.length / 2) % self.path.length - self.path.length / 2
        self._progress += ds
        self._s = proj.s
        return proj

    def _observe(self) -> Observation:
        pose = tuple(float(v) for v in self.robot.pose)
        proj = self._track(np.array(pose[:2]))
        lx, ly, visible, on_row = self.line_label(pose, proj.s)
        clearance = self._clearance(pose)
        contact = clearance <= 0 or self._blocked
        if contact and not self._in_contact:
            self._collisions += 1
        self._in_contact = contact
        self.collided = self.collided or contact
        laps = (
            int(self._progress // self.path.length)
            if self.path.closed
            # An open line is done when its end is reached, from wherever the episode started.
            else int(proj.s >= self.path.length - 0.01)
        )
        truth = GroundTruth(
            stamp=self.t,
            pose=Pose2D(*pose),
            cross_track_error_m=proj.signed_distance,
            heading_error_rad=wrap_angle(pose[2] - proj.tangent_yaw),
            s_m=proj.s,
            progress_m=self._progress,
            laps=max(laps, 0),
            curvature=self.path.curvature_at(proj.s),
            line_visible=visible,
            line_x_px=lx,
            line_y_px=ly,
            line_on_mid_row=on_row,
            world=self.world.name,
            condition=self.condition,
            collision=contact,
            collisions=self._collisions,
            clearance_m=clearance,
        )
        v, w = self.robot.velocity
        odom = Odometry(stamp=self.t, pose=Pose2D(*pose), linear_x=v, angular_z=w)
        image = None
        signs: list[SignTruth] = []
        drawn_truth = False
        if self.render_enabled:
            frame = self.renderer.render(pose, angular_z=w, rows=self.render_rows)
            image = Image(stamp=self.t, data=frame, encoding="bgr8")
            rows = self.render_rows
            layer = self.renderer.objects
            if layer is not None and (rows is None or tuple(rows) == (0, self.camera.height)):
                signs, drawn_truth = layer.last_signs, True
        if self._sign_layer is not None and not drawn_truth:
            signs = self._sign_layer.sign_truth(pose)
        elif self._sign_layer is None:
            signs = []
        scan = None
        # Count scans rather than summing periods, so float drift never skips one.
        if self.t + 1e-9 >= self._scans / self.lidar_spec.rate_hz:
            segs, circles = self._segments, self._circles
            if self.objects.moving:
                m_segs, m_circles = self.objects.moving_lidar_geometry()
                segs, circles = np.vstack([segs, m_segs]), np.vstack([circles, m_circles])
            scan = self.lidar.scan(self.t, pose, segs, circles)
            self._scans += 1
        obstacles = self.objects.states() if self.objects.obstacles else []
        return Observation(self.step_count, self.t, image, scan, odom, truth, signs, obstacles)

    # -- ground truth ----------------------------------------------------------------------

    def line_label(
        self, pose: tuple[float, float, float], s0: float
    ) -> tuple[float, float, bool, bool]:
        """The line point in crop pixels (see the module docstring): x, y, visible, on_mid_row."""
        pts, _ = self.path.window(s0, _LOOK_BEHIND_M, self._look_ahead)
        # Every 2nd point (1 cm): a line's image is smooth at that scale, and the crossing of the
        # middle row is interpolated between neighbours anyway.
        pts = pts[::2]
        uvz = self.camera.project(pose, np.column_stack([pts, np.zeros(len(pts))]))
        top, bottom = self.crop_rows
        w = self.camera.width
        mid = top + (bottom - top) // 2
        front = uvz[:, 2] > 0.02
        u, v = uvz[:, 0], uvz[:, 1]
        inside = front & (u >= 0) & (u <= w - 1) & (v >= top) & (v <= bottom - 1)
        if not inside.any():
            return math.nan, math.nan, False, False
        d = v - mid
        pair = front[:-1] & front[1:] & (np.sign(d[:-1]) != np.sign(d[1:]))
        for i in np.flatnonzero(pair):
            f = d[i] / (d[i] - d[i + 1])
            uc = u[i] + f * (u[i + 1] - u[i])
            if 0 <= uc <= w - 1:
                return float(uc), float(mid - top), True, True
        idx = np.flatnonzero(inside)
        j = idx[np.argmin(np.abs(d[idx]))]  # argmin keeps the first along the path among equals
        return float(u[j]), float(v[j] - top), True, False
