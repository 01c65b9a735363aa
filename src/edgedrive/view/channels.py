"""edgedrive types -> Foxglove messages, and the view's channels (ROS-free).

The simulator loop (:mod:`edgedrive.view.sim`) and the ROS bridge node
(:mod:`edgedrive.ros.nodes.view_bridge`) both log through :class:`ViewChannels`, so a channel
looks the same whichever feeds it. Channels (topic: schema):

==========================  ===========================  =====================================
topic                       schema                       what
==========================  ===========================  =====================================
/camera/image               foxglove.CompressedImage     the camera, JPEG
/camera/line                foxglove.ImageAnnotations    the line-follower crop and line point(s)
/camera/signs               foxglove.ImageAnnotations    sign detections: boxes, class, score
/scan                       foxglove.LaserScan           the lidar scan (frame ``laser``)
/odom                       foxglove.Odometry            pose and velocity (map -> base_link)
/tf                         foxglove.FrameTransforms     map -> base_link -> laser
/path                       foxglove.PosesInFrame        the driven path (map frame)
/cmd_vel/in                 edgedrive.Twist (JSON)       the command before the collision monitor
/cmd_vel/out                edgedrive.Twist (JSON)       the command after it
/collision_monitor/zones    foxglove.SceneUpdate         the monitor's zones (base_link frame)
/collision_monitor/state    edgedrive.MonitorState       action, zone, ratio, reason (JSON)
/map                        foxglove.SceneUpdate         floor, line, signs, obstacles (map)
/diagnostics                edgedrive.Diagnostics        per-source status and counters (JSON)
==========================  ===========================  =====================================

Units as in :mod:`edgedrive.types`: m, rad, s; image annotations in pixels of the camera
frame (x right, y down; the line point arrives in crop pixels and is moved down by the crop's
top row). Every ``log_*`` method does nothing (no JPEG encoding, no conversion) while no
client is subscribed to its channel. Non-finite numbers go out as JSON ``null``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from edgedrive.types import Detection, Image, LaserScan, Odometry, Pose2D, Twist

if TYPE_CHECKING:
    from edgedrive.control.collision import CollisionConfig
    from edgedrive.sim.objects import ObstacleState
    from edgedrive.sim.world import WorldSpec

MAP_FRAME = "map"
BASE_FRAME = "base_link"
LASER_FRAME = "laser"
JPEG_QUALITY = 80
#: The driven path keeps a pose every this many m, and at most this many poses.
PATH_SPACING_M = 0.02
PATH_MAX_POSES = 5000

TOPICS: Mapping[str, str] = {
    "camera": "/camera/image",
    "line": "/camera/line",
    "signs": "/camera/signs",
    "scan": "/scan",
    "odom": "/odom",
    "tf": "/tf",
    "path": "/path",
    "cmd_in": "/cmd_vel/in",
    "cmd_out": "/cmd_vel/out",
    "zones": "/collision_monitor/zones",
    "monitor": "/collision_monitor/state",
    "map": "/map",
    "diagnostics": "/diagnostics",
}

_NUM = {"type": ["number", "null"]}
TWIST_SCHEMA: Mapping[str, Any] = {
    "title": "edgedrive.Twist",
    "type": "object",
    "description": "A velocity command in the robot frame: linear_x m/s, angular_z rad/s.",
    "properties": {"stamp": _NUM, "linear_x": _NUM, "angular_z": _NUM},
    "required": ["stamp", "linear_x", "angular_z"],
}
MONITOR_SCHEMA: Mapping[str, Any] = {
    "title": "edgedrive.MonitorState",
    "type": "object",
    "description": "The collision monitor's verdict on the last command.",
    "properties": {
        "stamp": _NUM,
        "action": {"type": "string"},
        "zone": {"type": ["string", "null"]},
        "ratio": _NUM,
        "reason": {"type": "string"},
        "min_range_m": _NUM,
        "clamped": {"type": "boolean"},
        "advisory": {"type": "boolean"},
    },
    "required": ["stamp", "action", "ratio"],
}
DIAGNOSTICS_SCHEMA: Mapping[str, Any] = {
    "title": "edgedrive.Diagnostics",
    "type": "object",
    "description": "Status of each source: level 0 OK, 1 WARN, 2 ERROR, 3 STALE.",
    "properties": {
        "stamp": _NUM,
        "statuses": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "name": {"type": "string"},
                    "level": {"type": "integer"},
                    "message": {"type": "string"},
                    "values": {"type": "object"},
                },
                "required": ["name", "level", "message", "values"],
            },
        },
    },
    "required": ["stamp", "statuses"],
}

# RGBA 0..1
_GREEN = (0.1, 0.9, 0.2, 1.0)
_CYAN = (0.0, 0.8, 1.0, 1.0)
_MAGENTA = (1.0, 0.2, 0.9, 1.0)
_WHITE = (1.0, 1.0, 1.0, 1.0)
_ZONE_COLORS = {
    "stop": (1.0, 0.15, 0.1),
    "slowdown": (1.0, 0.6, 0.0),
    "limit": (0.95, 0.9, 0.1),
    "approach": (0.2, 0.5, 1.0),
}


def _fm() -> Any:
    import foxglove.messages as fm

    return fm


def _finite(v: Any) -> Any:
    """A JSON-safe value: non-finite floats become None (JSON has no NaN), recursively."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, Mapping):
        return {str(k): _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    if isinstance(v, np.generic):
        return _finite(v.item())
    return v


def timestamp(stamp_s: float) -> Any:
    """A foxglove Timestamp of ``stamp_s`` (s; clamped at 0, NaN as 0)."""
    fm = _fm()
    ns = round(stamp_s * 1e9) if math.isfinite(stamp_s) and stamp_s > 0 else 0
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _color(rgba: Sequence[float]) -> Any:
    r, g, b, *a = rgba
    return _fm().Color(r=float(r), g=float(g), b=float(b), a=float(a[0] if a else 1.0))


def _rgb255(rgb: Sequence[int], alpha: float = 1.0) -> Any:
    return _color((rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0, alpha))


def _quat_yaw(yaw: float) -> Any:
    return _fm().Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _pose(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> Any:
    fm = _fm()
    return fm.Pose(
        position=fm.Vector3(x=float(x), y=float(y), z=float(z)), orientation=_quat_yaw(yaw)
    )


# --- camera --------------------------------------------------------------------------------


def jpeg_of(image: Image, quality: int = JPEG_QUALITY) -> bytes:
    """The frame as JPEG bytes (bgr8, rgb8, mono8 or nv12 frames)."""
    data, enc = image.data, image.encoding
    if enc == "rgb8":
        data = cv2.cvtColor(data, cv2.COLOR_RGB2BGR)
    elif enc == "nv12":
        data = cv2.cvtColor(data, cv2.COLOR_YUV2BGR_NV12)
    elif enc not in ("bgr8", "mono8", "8UC1", "8UC3"):
        raise ValueError(f"the view cannot JPEG-encode a {enc!r} frame")
    ok, buf = cv2.imencode(".jpg", data, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"OpenCV failed to JPEG-encode a {enc} {data.shape} frame")
    return buf.tobytes()


def compressed_image(stamp_s: float, frame_id: str, data: bytes, fmt: str = "jpeg") -> Any:
    """A foxglove.CompressedImage of encoded bytes (``fmt``: jpeg or png)."""
    return _fm().CompressedImage(
        timestamp=timestamp(stamp_s), frame_id=frame_id, data=bytes(data), format=fmt
    )


def image_format(ros_format: str) -> str:
    """Foxglove's format name for a sensor_msgs/CompressedImage format string
    (``bgr8; jpeg compressed bgr8`` -> ``jpeg``)."""
    f = ros_format.lower()
    return "png" if "png" in f else "jpeg"


@dataclass(frozen=True)
class LinePoint:
    """A line point in crop pixels (x right, y down from the crop's top row), with its label."""

    x_px: float
    y_px: float
    label: str = "truth"


def line_annotations(
    stamp_s: float,
    crop_rows: tuple[int, int],
    width_px: int,
    points: Iterable[LinePoint] = (),
) -> Any:
    """The crop band (rows top..bottom of the frame) outlined, and each finite line point as a
    circle with its label: ground truth green, an estimate cyan. A point with a non-finite
    coordinate (a lost line) is ``<label>: lost`` written inside the band's top-left corner."""
    fm = _fm()
    ts = timestamp(stamp_s)
    top, bottom = crop_rows
    w = float(width_px)
    band = fm.PointsAnnotation(
        timestamp=ts,
        type=fm.PointsAnnotationType.LineLoop,
        points=[
            fm.Point2(x=0.0, y=top),
            fm.Point2(x=w, y=top),
            fm.Point2(x=w, y=bottom),
            fm.Point2(x=0.0, y=bottom),
        ],  # fmt: skip
        outline_color=_color((1.0, 0.8, 0.0, 1.0)),
        thickness=2.0,
    )
    circles, texts = [], []
    lost = 0
    for p in points:
        color = _color(_GREEN if p.label == "truth" else _CYAN)
        if not (math.isfinite(p.x_px) and math.isfinite(p.y_px)):
            texts.append(
                fm.TextAnnotation(
                    timestamp=ts,
                    position=fm.Point2(x=8.0, y=float(top) + 20.0 + 18.0 * lost),
                    text=f"{p.label}: lost",
                    font_size=14.0,
                    text_color=color,
                    background_color=_color((0, 0, 0, 0.5)),
                )  # fmt: skip
            )
            lost += 1
            continue
        x, y = float(p.x_px), float(p.y_px) + top
        pos = fm.Point2(x=x, y=y)
        circles.append(
            fm.CircleAnnotation(
                timestamp=ts,
                position=pos,
                diameter=18.0,
                thickness=3.0,
                outline_color=color,
                fill_color=_color((0, 0, 0, 0)),
            )  # fmt: skip
        )
        texts.append(
            fm.TextAnnotation(
                timestamp=ts,
                position=fm.Point2(x=x + 12, y=y - 12),
                text=p.label,
                font_size=14.0,
                text_color=color,
                background_color=_color((0, 0, 0, 0.5)),
            )  # fmt: skip
        )
    return fm.ImageAnnotations(circles=circles, points=[band], texts=texts)


def sign_annotations(stamp_s: float, detections: Iterable[Detection], source: str = "") -> Any:
    """Each detection's box (px, xyxy) outlined, with ``label score`` above it."""
    fm = _fm()
    ts = timestamp(stamp_s)
    color = _color(_MAGENTA)
    boxes, texts = [], []
    for d in detections:
        boxes.append(
            fm.PointsAnnotation(
                timestamp=ts,
                type=fm.PointsAnnotationType.LineLoop,
                points=[
                    fm.Point2(x=d.x1, y=d.y1),
                    fm.Point2(x=d.x2, y=d.y1),
                    fm.Point2(x=d.x2, y=d.y2),
                    fm.Point2(x=d.x1, y=d.y2),
                ],  # fmt: skip
                outline_color=color,
                thickness=2.0,
            )
        )
        name = d.label or str(d.class_id)
        text = f"{name} {d.confidence:.2f}" + (f" ({source})" if source else "")
        texts.append(
            fm.TextAnnotation(
                timestamp=ts,
                position=fm.Point2(x=d.x1, y=max(d.y1 - 4.0, 12.0)),
                text=text,
                font_size=14.0,
                text_color=_color(_WHITE),
                background_color=color,
            )  # fmt: skip
        )
    return fm.ImageAnnotations(points=boxes, texts=texts)


# --- scan, odometry, transforms, path ------------------------------------------------------


def laser_scan(scan: LaserScan) -> Any:
    """A foxglove.LaserScan in the scan's own frame (ranges m; NaN and inf kept as they are:
    Foxglove draws no point for them)."""
    ranges = np.asarray(scan.ranges, dtype=np.float64).reshape(-1)
    end = scan.angle_min + scan.angle_increment * max(len(ranges) - 1, 0)
    return _fm().LaserScan(
        timestamp=timestamp(scan.stamp),
        frame_id=scan.frame_id or LASER_FRAME,
        pose=_pose(0.0, 0.0),
        start_angle=float(scan.angle_min),
        end_angle=float(end),
        ranges=ranges.tolist(),
    )


def odometry(odom: Odometry, frame: str = MAP_FRAME, body: str = BASE_FRAME) -> Any:
    fm = _fm()
    return fm.Odometry(
        timestamp=timestamp(odom.stamp),
        frame_id=frame,
        body_frame_id=body,
        pose=_pose(odom.pose.x, odom.pose.y, odom.pose.yaw),
        linear_velocity=fm.Vector3(x=float(odom.linear_x), y=0.0, z=0.0),
        angular_velocity=fm.Vector3(x=0.0, y=0.0, z=float(odom.angular_z)),
    )


def _transform(stamp_s: float, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    fm = _fm()
    return fm.FrameTransform(
        timestamp=timestamp(stamp_s), parent_frame_id=parent, child_frame_id=child,
        translation=fm.Vector3(x=float(x), y=float(y), z=0.0), rotation=_quat_yaw(yaw),
    )  # fmt: skip


def transforms(
    stamp_s: float, pose: Pose2D, lidar: tuple[float, float, float] | None = None,
    laser_frame: str = LASER_FRAME,
) -> Any:  # fmt: skip
    """map -> base_link at ``pose``, and base_link -> laser at the lidar's mounting (x m, y m,
    yaw rad) when given."""
    tfs = [_transform(stamp_s, MAP_FRAME, BASE_FRAME, pose.x, pose.y, pose.yaw)]
    if lidar is not None:
        tfs.append(_transform(stamp_s, BASE_FRAME, laser_frame, *lidar))
    return _fm().FrameTransforms(transforms=tfs)


class PathTrace:
    """The driven path: a pose every :data:`PATH_SPACING_M` m, the newest
    :data:`PATH_MAX_POSES` kept."""

    def __init__(self, spacing_m: float = PATH_SPACING_M, max_poses: int = PATH_MAX_POSES):
        self.spacing_m, self.max_poses = spacing_m, max_poses
        self.poses: list[Pose2D] = []
        self.changed = False

    def add(self, pose: Pose2D) -> bool:
        """Add ``pose`` if it is far enough from the last one; whether it was added."""
        if not (math.isfinite(pose.x) and math.isfinite(pose.y)):
            return False
        if self.poses:
            last = self.poses[-1]
            if math.hypot(pose.x - last.x, pose.y - last.y) < self.spacing_m:
                return False
        self.poses.append(pose)
        if len(self.poses) > self.max_poses:
            del self.poses[: len(self.poses) - self.max_poses]
        self.changed = True
        return True

    def message(self, stamp_s: float) -> Any:
        self.changed = False
        return _fm().PosesInFrame(
            timestamp=timestamp(stamp_s), frame_id=MAP_FRAME,
            poses=[_pose(p.x, p.y, p.yaw) for p in self.poses],
        )  # fmt: skip


# --- commands, monitor, diagnostics (JSON) -------------------------------------------------


def twist_json(stamp_s: float, cmd: Twist) -> dict[str, Any]:
    return _finite({"stamp": stamp_s, "linear_x": cmd.linear_x, "angular_z": cmd.angular_z})


def monitor_json(state: Mapping[str, Any], advisory: bool = False) -> dict[str, Any]:
    """The collision monitor's state (the node's ``~/state`` JSON, or a Verdict's fields)."""
    out = {
        "stamp": state.get("stamp"),
        "action": str(state.get("action", "")),
        "zone": state.get("zone"),
        "ratio": state.get("ratio"),
        "reason": str(state.get("reason", "")),
        "min_range_m": state.get("min_range_m"),
        "clamped": bool(state.get("clamped", False)),
        "advisory": bool(advisory),
    }
    return _finite(out)


def diagnostics_json(stamp_s: float, statuses: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """``statuses``: ``name``, ``level`` (0 OK, 1 WARN, 2 ERROR, 3 STALE), ``message``, ``values``."""
    out = [
        {
            "name": str(s.get("name", "")),
            "level": int(s.get("level", 0)),
            "message": str(s.get("message", "")),
            "values": {str(k): v for k, v in dict(s.get("values", {})).items()},
        }
        for s in statuses
    ]
    return _finite({"stamp": stamp_s, "statuses": out})


# --- collision zones and the map (scenes) --------------------------------------------------


def _ring(points: np.ndarray, z: float = 0.01) -> list[Any]:
    fm = _fm()
    return [fm.Point3(x=float(x), y=float(y), z=z) for x, y in points]


def shape_outline(shape: Any, n: int = 48) -> np.ndarray:
    """A zone shape (polygon, circle or sector, base frame) as a closed ring of (x, y) m."""
    kind = shape.type
    if kind == "polygon":
        return np.asarray(shape.points_m, dtype=np.float64)
    if kind == "circle":
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        cx, cy = shape.center_m
        return np.column_stack([cx + shape.radius_m * np.cos(a), cy + shape.radius_m * np.sin(a)])
    if kind == "sector":
        a = np.radians(np.linspace(shape.angle_min_deg, shape.angle_max_deg, n))
        outer = np.column_stack([np.cos(a), np.sin(a)]) * shape.range_max_m
        if shape.range_min_m > 0:
            inner = np.column_stack([np.cos(a[::-1]), np.sin(a[::-1])]) * shape.range_min_m
        else:
            inner = np.zeros((1, 2))
        return np.vstack([outer, inner])
    raise ValueError(f"unknown zone shape {kind!r}")


def zones_scene(
    stamp_s: float, config: CollisionConfig, active: Iterable[str] = (), frame: str = BASE_FRAME
) -> Any:
    """The monitor's zones as outlines in the base frame; an acting zone bold and opaque."""
    fm = _fm()
    on = set(active)
    ents = []
    for zone in config.zones:
        rgb = _ZONE_COLORS.get(zone.action, (0.8, 0.8, 0.8))
        hot = zone.name in on
        line = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineLoop,
            pose=_pose(0.0, 0.0),
            thickness=0.012 if hot else 0.005,
            points=_ring(shape_outline(zone.shape)),
            color=_color((*rgb, 1.0 if hot else 0.45)),
        )
        ents.append(
            fm.SceneEntity(
                timestamp=timestamp(stamp_s),
                frame_id=frame,
                id=f"zone/{zone.name}",
                frame_locked=True,
                lines=[line],
                metadata=[
                    fm.KeyValuePair(key="action", value=zone.action),
                    fm.KeyValuePair(key="active", value=str(hot).lower()),
                ],
            )  # fmt: skip
        )
    return fm.SceneUpdate(entities=ents)


def _obstacle_primitives(ob: Any, x: float, y: float, yaw: float) -> dict[str, list[Any]]:
    """An obstacle (:class:`edgedrive.sim.objects.Obstacle`) at (x, y, yaw) as primitives."""
    fm = _fm()
    color = _rgb255(ob.color)
    z = ob.height / 2
    if ob.round:
        d = 2 * ob.radius
        return {"cylinders": [fm.CylinderPrimitive(
            pose=_pose(x, y, 0.0, z), size=fm.Vector3(x=d, y=d, z=ob.height),
            bottom_scale=1.0, top_scale=1.0, color=color)]}  # fmt: skip
    return {"cubes": [fm.CubePrimitive(
        pose=_pose(x, y, yaw, z), size=fm.Vector3(x=2 * ob.hx, y=2 * ob.hy, z=ob.height),
        color=color)]}  # fmt: skip


class WorldMap:
    """A world's top-down map as scenes in the map frame: the floor, the guide line, the
    signs (post, plate, class name) and the obstacles, the moving ones where they are."""

    def __init__(self, world: WorldSpec) -> None:
        from edgedrive.sim.objects import WorldObjects

        self.world = world
        self.objects = WorldObjects(world)

    def static_scene(self, stamp_s: float) -> Any:
        """Everything that does not move, as one entity (``map/static``)."""
        fm = _fm()
        w = self.world
        sx, sy = w.floor.size
        cubes = [fm.CubePrimitive(pose=_pose(0.0, 0.0, 0.0, -0.002),
                                  size=fm.Vector3(x=sx, y=sy, z=0.002),
                                  color=_rgb255(w.floor.color))]  # fmt: skip
        pts = w.path.points[:: max(1, len(w.path.points) // 400)]
        lines = [fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineLoop if w.path.closed else fm.LinePrimitiveLineType.LineStrip,
            pose=_pose(0.0, 0.0), thickness=max(w.line.width, 0.01), points=_ring(pts, 0.001),
            color=_rgb255(w.line.color))]  # fmt: skip
        cylinders, texts = [], []
        for s in self.objects.signs:
            spec = s.spec
            h = spec.post_height
            cylinders.append(fm.CylinderPrimitive(
                pose=_pose(s.x, s.y, 0.0, h / 2),
                size=fm.Vector3(x=2 * spec.post_radius, y=2 * spec.post_radius, z=h),
                bottom_scale=1.0, top_scale=1.0, color=_rgb255(spec.post_color)))  # fmt: skip
            cubes.append(fm.CubePrimitive(
                pose=_pose(s.x, s.y, s.yaw, h + spec.size / 2),
                size=fm.Vector3(x=0.005, y=spec.size, z=spec.size),
                color=_color(_MAGENTA)))  # fmt: skip
            texts.append(fm.TextPrimitive(
                pose=_pose(s.x, s.y, 0.0, h + spec.size + 0.05), billboard=True,
                font_size=14.0, scale_invariant=True, color=_color(_WHITE),
                text=spec.class_name))  # fmt: skip
        for ob in self.objects.obstacles:
            if ob.route is None:
                prim = _obstacle_primitives(ob, ob.x0, ob.y0, ob.yaw)
                cubes += prim.get("cubes", [])
                cylinders += prim.get("cylinders", [])
        ent = fm.SceneEntity(
            timestamp=timestamp(stamp_s), frame_id=MAP_FRAME, id="map/static",
            cubes=cubes, cylinders=cylinders, lines=lines, texts=texts,
            metadata=[fm.KeyValuePair(key="world", value=w.name)],
        )  # fmt: skip
        return fm.SceneUpdate(entities=[ent])

    @property
    def has_moving(self) -> bool:
        return bool(self.objects.moving)

    def moving_scene(self, stamp_s: float, states: Sequence[ObstacleState] | None = None) -> Any:
        """The moving obstacles (``map/moving``): at ``states`` (the simulator's), else where
        their motion puts them at ``stamp_s``."""
        fm = _fm()
        if states is None:
            self.objects.update(stamp_s)
            where = {o.index: (o.x, o.y, o.yaw) for o in self.objects.moving}
        else:
            where = {s.index: (s.x, s.y, s.yaw) for s in states if s.moving}
        cubes, cylinders = [], []
        for ob in self.objects.moving:
            if ob.index in where:
                prim = _obstacle_primitives(ob, *where[ob.index])
                cubes += prim.get("cubes", [])
                cylinders += prim.get("cylinders", [])
        ent = fm.SceneEntity(
            timestamp=timestamp(stamp_s), frame_id=MAP_FRAME, id="map/moving",
            cubes=cubes, cylinders=cylinders,
        )  # fmt: skip
        return fm.SceneUpdate(entities=[ent])


# --- the channels --------------------------------------------------------------------------


class ViewChannels:
    """The view's channels (:data:`TOPICS`) on a foxglove ``context``, with one ``log_*``
    method per kind of data. Each returns whether it sent something (False while no client
    is subscribed: nothing is converted then). :attr:`sent` counts messages by channel key."""

    def __init__(self, context: Any, jpeg_quality: int = JPEG_QUALITY) -> None:
        import foxglove
        import foxglove.channels as fc

        self.jpeg_quality = int(jpeg_quality)
        t = TOPICS
        kw = {"context": context}
        self.ch: dict[str, Any] = {
            "camera": fc.CompressedImageChannel(t["camera"], **kw),
            "line": fc.ImageAnnotationsChannel(t["line"], **kw),
            "signs": fc.ImageAnnotationsChannel(t["signs"], **kw),
            "scan": fc.LaserScanChannel(t["scan"], **kw),
            "odom": fc.OdometryChannel(t["odom"], **kw),
            "tf": fc.FrameTransformsChannel(t["tf"], **kw),
            "path": fc.PosesInFrameChannel(t["path"], **kw),
            "cmd_in": foxglove.Channel(t["cmd_in"], schema=dict(TWIST_SCHEMA), **kw),
            "cmd_out": foxglove.Channel(t["cmd_out"], schema=dict(TWIST_SCHEMA), **kw),
            "zones": fc.SceneUpdateChannel(t["zones"], **kw),
            "monitor": foxglove.Channel(t["monitor"], schema=dict(MONITOR_SCHEMA), **kw),
            "map": fc.SceneUpdateChannel(t["map"], **kw),
            "diagnostics": foxglove.Channel(
                t["diagnostics"], schema=dict(DIAGNOSTICS_SCHEMA), **kw
            ),
        }
        self.sent: dict[str, int] = dict.fromkeys(self.ch, 0)
        self.path = PathTrace()

    def wanted(self, key: str) -> bool:
        """Whether a client is subscribed to channel ``key``."""
        return bool(self.ch[key].has_sinks())

    def _log(self, key: str, msg: Any) -> bool:
        if isinstance(msg, dict):
            msg = json.dumps(msg, allow_nan=False).encode()
        self.ch[key].log(msg)
        self.sent[key] += 1
        return True

    def log_camera(self, image: Image) -> bool:
        """A raw frame, JPEG-encoded here (only while someone watches)."""
        if not self.wanted("camera"):
            return False
        data = jpeg_of(image, self.jpeg_quality)
        return self._log("camera", compressed_image(image.stamp, image.frame_id, data))

    def log_jpeg(self, stamp_s: float, frame_id: str, data: bytes, fmt: str = "jpeg") -> bool:
        """An already compressed frame, passed through without decoding."""
        if not self.wanted("camera"):
            return False
        return self._log("camera", compressed_image(stamp_s, frame_id, data, fmt))

    def log_line(
        self, stamp_s: float, crop_rows: tuple[int, int], width_px: int,
        points: Iterable[LinePoint] = (),
    ) -> bool:  # fmt: skip
        if not self.wanted("line"):
            return False
        return self._log("line", line_annotations(stamp_s, crop_rows, width_px, points))

    def log_signs(self, stamp_s: float, detections: Iterable[Detection], source: str = "") -> bool:
        if not self.wanted("signs"):
            return False
        return self._log("signs", sign_annotations(stamp_s, detections, source))

    def log_scan(self, scan: LaserScan) -> bool:
        if not self.wanted("scan"):
            return False
        return self._log("scan", laser_scan(scan))

    def log_odom(
        self, odom: Odometry, lidar: tuple[float, float, float] | None = None,
        laser_frame: str = LASER_FRAME,
    ) -> None:  # fmt: skip
        """Odometry, the transforms it implies and the driven path (the path is sent when it
        grew, so at most one pose in :data:`PATH_SPACING_M` m)."""
        self.path.add(odom.pose)
        if self.wanted("odom"):
            self._log("odom", odometry(odom))
        if self.wanted("tf"):
            self._log("tf", transforms(odom.stamp, odom.pose, lidar, laser_frame))
        if self.path.changed and self.wanted("path"):
            self._log("path", self.path.message(odom.stamp))

    def log_commands(self, stamp_s: float, before: Twist | None, after: Twist | None) -> None:
        """The command into the collision monitor and the one out of it (either may be None)."""
        if before is not None and self.wanted("cmd_in"):
            self._log("cmd_in", twist_json(stamp_s, before))
        if after is not None and self.wanted("cmd_out"):
            self._log("cmd_out", twist_json(stamp_s, after))

    def log_monitor(
        self, state: Mapping[str, Any], config: CollisionConfig | None = None,
        active: Iterable[str] = (), advisory: bool = False,
    ) -> None:  # fmt: skip
        """The monitor's state, and its zones (``active``: the names acting) when ``config``."""
        if self.wanted("monitor"):
            self._log("monitor", monitor_json(state, advisory))
        if config is not None:
            stamp = state.get("stamp")
            ok = isinstance(stamp, (int, float)) and math.isfinite(stamp)
            self.log_zones(float(stamp) if ok else 0.0, config, active)

    def log_zones(
        self, stamp_s: float, config: CollisionConfig, active: Iterable[str] = ()
    ) -> bool:
        """The monitor's zones (``active``: the names acting, drawn bold)."""
        if not self.wanted("zones"):
            return False
        return self._log("zones", zones_scene(stamp_s, config, active))

    def log_map(self, scene: Any) -> bool:
        """A map scene (:class:`WorldMap`'s)."""
        if not self.wanted("map"):
            return False
        return self._log("map", scene)

    def log_diagnostics(self, stamp_s: float, statuses: Iterable[Mapping[str, Any]]) -> bool:
        if not self.wanted("diagnostics"):
            return False
        return self._log("diagnostics", diagnostics_json(stamp_s, statuses))

    def close(self) -> None:
        for ch in self.ch.values():
            ch.close()
