"""ROS 2 messages of edgedrive's topics and their conversion to and from ``edgedrive.types``.

The pure half of the message layer: no rosbags, no rclpy. The ``*_from_msg`` functions only
read attributes, so they take a rosbags message (a bag being read) and an rclpy message (a
ROS 2 node) alike. The ``*_to_msg`` functions build messages from ``classes``: a mapping from
full type names (``"sensor_msgs/msg/Image"``, ``"std_msgs/msg/Header"``, ...) to message
classes, called with keyword arguments. A rosbags typestore's ``types`` is such a mapping (the
bag writer, :mod:`edgedrive.data.bag_messages`); for rclpy, map the names to the classes of
the ``sensor_msgs.msg`` etc. modules.

Topics and types (the defaults of :data:`DEFAULT_TOPICS`):

============  ==========================  ===========================================
kind          topic                       type
============  ==========================  ===========================================
image         /image_raw                  sensor_msgs/msg/Image
image (jpeg)  /image_raw/compressed       sensor_msgs/msg/CompressedImage
scan          /scan                       sensor_msgs/msg/LaserScan
cmd_vel       /cmd_vel                    geometry_msgs/msg/Twist
car           /cmd_car                    edgedrive_msgs/msg/CarCommand
odom          /odom                       nav_msgs/msg/Odometry
truth         /sim/ground_truth           edgedrive_msgs/msg/GroundTruth
============  ==========================  ===========================================

The car command is a custom type rather than a Twist with a re-interpreted meaning, so a
steering value can never be mistaken for a yaw rate by a tool that reads ``/cmd_vel``. The
custom types' ``.msg`` text is :data:`CUSTOM_MSGS`. Units: stamps in s (float) on the
edgedrive side, ``sec``/``nanosec`` in messages; lengths m, angles rad, REP 103 frames.
Robot-side: numpy and OpenCV only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, Final

import cv2
import numpy as np

from edgedrive.errors import UserError
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Pose2D, Twist

#: Message classes by full type name (a rosbags typestore's ``types``, or rclpy's classes).
MessageClasses = Mapping[str, Any]

IMAGE: Final = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE: Final = "sensor_msgs/msg/CompressedImage"
LASER_SCAN: Final = "sensor_msgs/msg/LaserScan"
TWIST: Final = "geometry_msgs/msg/Twist"
TWIST_STAMPED: Final = "geometry_msgs/msg/TwistStamped"
ODOMETRY: Final = "nav_msgs/msg/Odometry"
TIME: Final = "builtin_interfaces/msg/Time"
HEADER: Final = "std_msgs/msg/Header"
VECTOR3: Final = "geometry_msgs/msg/Vector3"
POINT: Final = "geometry_msgs/msg/Point"
QUATERNION: Final = "geometry_msgs/msg/Quaternion"
POSE: Final = "geometry_msgs/msg/Pose"
POSE_WITH_COVARIANCE: Final = "geometry_msgs/msg/PoseWithCovariance"
TWIST_WITH_COVARIANCE: Final = "geometry_msgs/msg/TwistWithCovariance"
CAR_COMMAND: Final = "edgedrive_msgs/msg/CarCommand"
GROUND_TRUTH: Final = "edgedrive_msgs/msg/GroundTruth"

CAR_COMMAND_MSG: Final = """\
# A car-like command (Donkey convention), both values in [-1, 1].
std_msgs/Header header
float64 steering  # > 0 turns left (counter-clockwise)
float64 throttle  # > 0 drives forward
"""

GROUND_TRUTH_MSG: Final = """\
# The simulator's ground truth for one step. Frames follow REP 103 (x forward, y left, z up).
std_msgs/Header header
float64 x  # robot position in the world frame, m
float64 y  # m
float64 yaw  # rad, counter-clockwise from the world x axis
float64 cross_track_error_m  # signed distance from the line, m, > 0 when the robot is left of it
float64 heading_error_rad  # robot yaw minus line direction, rad
float64 progress_m  # distance travelled along the line since the start, m
int32 lap  # completed laps
bool line_visible  # whether any of the line's centreline lies inside the line-follower crop
float64 line_x_px  # the label point in crop pixels (edgedrive.contract); NaN if not visible
float64 line_y_px  # crop pixels; NaN if not visible
string world  # world file name
string condition  # rendering condition (lighting, noise) name
"""

CUSTOM_MSGS: Final[Mapping[str, str]] = {
    CAR_COMMAND: CAR_COMMAND_MSG,
    GROUND_TRUTH: GROUND_TRUTH_MSG,
}

DEFAULT_TOPICS: Final[Mapping[str, str]] = {
    "image": "/image_raw",
    "image_jpeg": "/image_raw/compressed",
    "scan": "/scan",
    "cmd_vel": "/cmd_vel",
    "car": "/cmd_car",
    "odom": "/odom",
    "truth": "/sim/ground_truth",
}

KIND_TYPES: Final[Mapping[str, str]] = {
    "image": IMAGE,
    "image_jpeg": COMPRESSED_IMAGE,
    "scan": LASER_SCAN,
    "cmd_vel": TWIST,
    "car": CAR_COMMAND,
    "odom": ODOMETRY,
    "truth": GROUND_TRUTH,
}

# Ground-truth fields with their defaults; None means required.
TRUTH_FIELDS: Final[Mapping[str, Any]] = {
    "x": None,
    "y": None,
    "yaw": None,
    "cross_track_error_m": math.nan,
    "heading_error_rad": math.nan,
    "progress_m": math.nan,
    "lap": 0,
    "line_visible": False,
    "line_x_px": math.nan,
    "line_y_px": math.nan,
    "world": "",
    "condition": "",
}

_ZERO_COV36 = np.zeros(36, dtype=np.float64)


# --- time ----------------------------------------------------------------------------------


def to_ns(stamp_s: float) -> int:
    """Seconds (float) to integer nanoseconds, rounded to the nearest ns."""
    if not math.isfinite(stamp_s) or stamp_s < 0:
        raise ValueError(f"stamp must be a finite time >= 0 s, got {stamp_s!r}")
    return round(stamp_s * 1e9)


def header(stamp_s: float, frame_id: str, classes: MessageClasses) -> Any:
    """A std_msgs/Header for ``stamp_s`` (s) in ``frame_id``."""
    ns = to_ns(stamp_s)
    time = classes[TIME](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return classes[HEADER](stamp=time, frame_id=frame_id)


def stamp_of(hdr: Any) -> float:
    """A std_msgs/Header's stamp in s."""
    return hdr.stamp.sec + hdr.stamp.nanosec * 1e-9


# --- images --------------------------------------------------------------------------------

# encoding -> (numpy dtype, channels); nv12 is handled apart (a (h*3/2, w) plane).
_ENCODINGS: Final[Mapping[str, tuple[Any, int]]] = {
    "bgr8": (np.uint8, 3),
    "rgb8": (np.uint8, 3),
    "bgra8": (np.uint8, 4),
    "rgba8": (np.uint8, 4),
    "mono8": (np.uint8, 1),
    "8UC1": (np.uint8, 1),
    "8UC3": (np.uint8, 3),
    "mono16": (np.uint16, 1),
    "16UC1": (np.uint16, 1),
    "32FC1": (np.float32, 1),
}

# What JPEG stores per source encoding (compressed_image_transport's "<src>; jpeg compressed
# <dst>" convention), and how to get there with OpenCV.
_JPEG_FROM: Final[Mapping[str, tuple[str, int | None]]] = {
    "bgr8": ("bgr8", None),
    "rgb8": ("bgr8", cv2.COLOR_RGB2BGR),
    "bgra8": ("bgr8", cv2.COLOR_BGRA2BGR),
    "rgba8": ("bgr8", cv2.COLOR_RGBA2BGR),
    "mono8": ("mono8", None),
    "nv12": ("bgr8", cv2.COLOR_YUV2BGR_NV12),
}


def _check_image(img: Image) -> None:
    data = img.data
    if not isinstance(data, np.ndarray):
        raise ValueError(f"image data must be a numpy array, got {type(data).__name__}")
    if img.encoding == "nv12":
        if data.dtype != np.uint8 or data.ndim != 2 or data.shape[0] % 3 or data.shape[1] % 2:
            raise ValueError(
                "nv12 image data must be a uint8 (h*3/2, w) array with even w, "
                f"got {data.dtype} {data.shape}"
            )
        return
    if img.encoding not in _ENCODINGS:
        allowed = ", ".join([*_ENCODINGS, "nv12"])
        raise ValueError(f"image encoding {img.encoding!r} is not one of: {allowed}")
    dtype, ch = _ENCODINGS[img.encoding]
    shape_ok = (data.ndim == 2 and ch == 1) or (data.ndim == 3 and data.shape[2] == ch)
    if data.dtype != dtype or not shape_ok:
        want = f"(h, w, {ch})" if ch > 1 else "(h, w)"
        raise ValueError(
            f"{img.encoding} image data must be a {np.dtype(dtype)} {want} array, "
            f"got {data.dtype} {data.shape}"
        )


def _u8(data: Any) -> np.ndarray:
    """A message's ``uint8[]`` field as a flat uint8 array (bytes, an array('B') or a numpy
    array: rclpy, a test's hand-made message or rosbags)."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return np.frombuffer(data, dtype=np.uint8)
    return np.asarray(data, dtype=np.uint8).reshape(-1)


def image_to_msg(img: Image, classes: MessageClasses) -> Any:
    """An edgedrive Image to sensor_msgs/Image (no copy beyond making the data contiguous)."""
    _check_image(img)
    data = np.ascontiguousarray(img.data)
    step = data.shape[1] * data.itemsize * (1 if data.ndim == 2 else data.shape[2])
    is_big = int(data.dtype.byteorder == ">")
    return classes[IMAGE](
        header=header(img.stamp, img.frame_id, classes),
        height=img.height,
        width=img.width,
        encoding=img.encoding,
        is_bigendian=is_big,
        step=step,
        data=data.reshape(-1).view(np.uint8),
    )


def image_to_jpeg_msg(img: Image, quality: int, classes: MessageClasses) -> Any:
    """An edgedrive Image to sensor_msgs/CompressedImage holding a JPEG (OpenCV, ``quality``)."""
    _check_image(img)
    if img.encoding not in _JPEG_FROM:
        raise ValueError(
            f"cannot JPEG-compress a {img.encoding!r} image; use one of {', '.join(_JPEG_FROM)}"
        )
    dst, code = _JPEG_FROM[img.encoding]
    pixels = img.data if code is None else cv2.cvtColor(img.data, code)
    ok, buf = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"OpenCV failed to JPEG-encode a {img.encoding} {img.data.shape} image")
    return classes[COMPRESSED_IMAGE](
        header=header(img.stamp, img.frame_id, classes),
        format=f"{img.encoding}; jpeg compressed {dst}",
        data=buf.reshape(-1),
    )


def image_from_msg(msg: Any, max_size: tuple[int, int] | None = None) -> Image:
    """sensor_msgs/Image to an edgedrive Image. The array is a read-only view of the message.

    A frame whose fields disagree (no pixels, fewer bytes than the size says) raises a
    UserError naming them; so does one wider or taller than ``max_size`` (w, h px)."""
    from edgedrive.perception.jpeg import check_frame_size

    enc = msg.encoding
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise UserError(f"{enc} image of {w}x{h} px: no pixels")
    if max_size is not None:
        check_frame_size((w, h), max_size, f"{enc} image")
    raw = _u8(msg.data)
    if enc == "nv12":
        if h % 2 or w % 2 or step < w or raw.size != h * 3 // 2 * step:
            raise UserError(
                f"nv12 image of {w}x{h} px (even sides needed) has step {step} and {raw.size} "
                f"bytes of data, expected step >= {w} and {h * 3 // 2} rows of it"
            )
        data = raw.reshape(h * 3 // 2, step)[:, :w]
    elif enc in _ENCODINGS:
        dtype, ch = _ENCODINGS[enc]
        itemsize = np.dtype(dtype).itemsize
        if raw.size != h * step or step < w * ch * itemsize:
            raise UserError(
                f"{enc} image of {w}x{h} px has step {step} and {raw.size} bytes of data"
            )
        rows = raw.reshape(h, step)[:, : w * ch * itemsize]
        byteorder = ">" if msg.is_bigendian else "<"
        typed = rows.view(np.dtype(dtype).newbyteorder(byteorder) if itemsize > 1 else dtype)
        data = typed.reshape(h, w) if ch == 1 else typed.reshape(h, w, ch)
    else:
        raise UserError(f"unsupported image encoding {enc!r}")
    return Image(stamp=stamp_of(msg.header), data=data, encoding=enc, frame_id=msg.header.frame_id)


def image_from_jpeg_msg(
    msg: Any, reduce: int = 1, max_size: tuple[int, int] | None = None
) -> Image:
    """sensor_msgs/CompressedImage (JPEG or PNG) to a decoded edgedrive Image (bgr8 or mono8).

    A frame recorded from rgb8 comes back as rgb8, following the format string's source part.
    ``reduce`` (2, 4 or 8) decodes a JPEG at that fraction of its size
    (:mod:`edgedrive.perception.jpeg`). With ``max_size`` (w, h px), a frame whose header says
    it is wider or taller, or whose header gives no size, is refused before decoding. Empty
    or undecodable data raises a UserError.
    """
    from edgedrive.perception.jpeg import check_frame_size, decode_reduced, encoded_size

    fmt = str(msg.format)
    src = fmt.split(";", 1)[0].strip() if ";" in fmt else ""
    grey = src in ("mono8", "8UC1")
    buf = _u8(msg.data)
    if buf.size == 0:
        raise UserError(f"compressed image (format {fmt!r}) with no data")
    if max_size is not None:
        size = encoded_size(buf)
        if size is None:
            raise UserError(
                f"compressed image (format {fmt!r}): no JPEG or PNG header with its size"
            )
        check_frame_size(size, max_size, "compressed image")
    try:
        pixels = decode_reduced(buf, reduce, grey)
    except cv2.error as err:
        raise UserError(
            f"OpenCV could not decode the compressed image (format {fmt!r}): {err}"
        ) from None
    if pixels is None or pixels.size == 0:
        raise UserError(f"OpenCV could not decode the compressed image (format {fmt!r})")
    if max_size is not None:  # the header said one size, the pixels may say another
        check_frame_size((pixels.shape[1], pixels.shape[0]), max_size, "decoded image")
    encoding = "mono8" if pixels.ndim == 2 else "bgr8"
    if src == "rgb8" and pixels.ndim == 3:
        pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)
        encoding = "rgb8"
    return Image(
        stamp=stamp_of(msg.header), data=pixels, encoding=encoding, frame_id=msg.header.frame_id
    )


# --- scans, commands, odometry -------------------------------------------------------------


def scan_to_msg(scan: LaserScan, classes: MessageClasses) -> Any:
    """An edgedrive LaserScan to sensor_msgs/LaserScan (ranges as float32, m)."""
    ranges = np.asarray(scan.ranges, dtype=np.float32).reshape(-1)
    return classes[LASER_SCAN](
        header=header(scan.stamp, scan.frame_id, classes),
        angle_min=float(scan.angle_min),
        angle_max=float(scan.angle_max),
        angle_increment=float(scan.angle_increment),
        time_increment=float(scan.time_increment),
        scan_time=float(scan.scan_time),
        range_min=float(scan.range_min),
        range_max=float(scan.range_max),
        ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32),
    )


def scan_from_msg(msg: Any) -> LaserScan:
    """sensor_msgs/LaserScan to an edgedrive LaserScan (float32 values widened to float)."""
    return LaserScan(
        stamp=stamp_of(msg.header),
        angle_min=float(msg.angle_min),
        angle_max=float(msg.angle_max),
        angle_increment=float(msg.angle_increment),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
        ranges=np.asarray(msg.ranges, dtype=np.float32),
        time_increment=float(msg.time_increment),
        scan_time=float(msg.scan_time),
        frame_id=msg.header.frame_id,
    )


def twist_to_msg(cmd: Twist, classes: MessageClasses) -> Any:
    """An edgedrive Twist to geometry_msgs/Twist (linear.x m/s, angular.z rad/s)."""
    vec = classes[VECTOR3]
    return classes[TWIST](
        linear=vec(x=float(cmd.linear_x), y=0.0, z=0.0),
        angular=vec(x=0.0, y=0.0, z=float(cmd.angular_z)),
    )


def twist_from_msg(msg: Any) -> Twist:
    """geometry_msgs/Twist (or the twist of a TwistStamped) to an edgedrive Twist."""
    return Twist(linear_x=float(msg.linear.x), angular_z=float(msg.angular.z))


def car_to_msg(stamp_s: float, cmd: CarCommand, classes: MessageClasses) -> Any:
    """An edgedrive CarCommand to edgedrive_msgs/CarCommand stamped at ``stamp_s`` (s)."""
    return classes[CAR_COMMAND](
        header=header(stamp_s, "base_link", classes),
        steering=float(cmd.steering),
        throttle=float(cmd.throttle),
    )


def car_from_msg(msg: Any) -> CarCommand:
    """edgedrive_msgs/CarCommand to an edgedrive CarCommand."""
    return CarCommand(steering=float(msg.steering), throttle=float(msg.throttle))


def odom_to_msg(
    odom: Odometry,
    classes: MessageClasses,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
) -> Any:
    """An edgedrive Odometry to nav_msgs/Odometry (planar: z = 0, yaw as a z-axis quaternion)."""
    half = 0.5 * odom.pose.yaw
    pose = classes[POSE](
        position=classes[POINT](x=float(odom.pose.x), y=float(odom.pose.y), z=0.0),
        orientation=classes[QUATERNION](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
    )
    twist = twist_to_msg(Twist(odom.linear_x, odom.angular_z), classes)
    return classes[ODOMETRY](
        header=header(odom.stamp, frame_id, classes),
        child_frame_id=child_frame_id,
        pose=classes[POSE_WITH_COVARIANCE](pose=pose, covariance=_ZERO_COV36.copy()),
        twist=classes[TWIST_WITH_COVARIANCE](twist=twist, covariance=_ZERO_COV36.copy()),
    )


def yaw_from_quaternion(q: Any) -> float:
    """Yaw (rad, about z) of a geometry_msgs/Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def odom_from_msg(msg: Any) -> Odometry:
    """nav_msgs/Odometry to an edgedrive Odometry (the planar part: x, y, yaw and v, w)."""
    p = msg.pose.pose
    return Odometry(
        stamp=stamp_of(msg.header),
        pose=Pose2D(float(p.position.x), float(p.position.y), yaw_from_quaternion(p.orientation)),
        linear_x=float(msg.twist.twist.linear.x),
        angular_z=float(msg.twist.twist.angular.z),
    )


# --- ground truth --------------------------------------------------------------------------


def truth_fields(truth: Mapping[str, Any] | Any) -> dict[str, Any]:
    """Normalize a ground-truth payload to the flat field dict of :data:`TRUTH_FIELDS`.

    Accepts a mapping or a dataclass; the pose may be given flat (``x``, ``y``, ``yaw``) or as
    ``pose`` (a Pose2D or a mapping with those keys). Unknown keys are an error, never ignored.
    """
    if dataclasses.is_dataclass(truth) and not isinstance(truth, type):
        data = {f.name: getattr(truth, f.name) for f in dataclasses.fields(truth)}
    elif isinstance(truth, Mapping):
        data = dict(truth)
    else:
        raise ValueError(
            f"ground truth must be a mapping or a dataclass, got {type(truth).__name__}"
        )
    data.pop("stamp", None)
    pose = data.pop("pose", None)
    if pose is not None:
        for key in ("x", "y", "yaw"):
            value = pose.get(key) if isinstance(pose, Mapping) else getattr(pose, key, None)
            if value is None:
                raise ValueError(f"ground truth: pose.{key} is missing")
            if key in data:
                raise ValueError(f"ground truth: {key} given both flat and in pose")
            data[key] = value
    unknown = sorted(set(data) - set(TRUTH_FIELDS))
    if unknown:
        raise ValueError(
            f"ground truth: unknown field(s) {', '.join(unknown)}; "
            f"expected: {', '.join(TRUTH_FIELDS)} (or pose)"
        )
    out: dict[str, Any] = {}
    for key, default in TRUTH_FIELDS.items():
        value = data.get(key, default)
        if value is None:
            raise ValueError(f"ground truth: required field {key} is missing")
        try:
            if isinstance(default, bool):
                out[key] = bool(value)
            elif isinstance(default, int):
                out[key] = int(value)
            elif isinstance(default, str):
                if not isinstance(value, str):
                    raise TypeError
                out[key] = value
            else:
                out[key] = float(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"ground truth: field {key} must be {type(default or 0.0).__name__}, got {value!r}"
            ) from None
    return out


def truth_to_msg(stamp_s: float, truth: Mapping[str, Any] | Any, classes: MessageClasses) -> Any:
    """A ground-truth payload (see :func:`truth_fields`) to edgedrive_msgs/GroundTruth."""
    return classes[GROUND_TRUTH](header=header(stamp_s, "map", classes), **truth_fields(truth))


def truth_from_msg(msg: Any) -> dict[str, Any]:
    """edgedrive_msgs/GroundTruth to a flat dict: ``stamp`` (s) plus :data:`TRUTH_FIELDS`."""
    out: dict[str, Any] = {"stamp": stamp_of(msg.header)}
    for key, default in TRUTH_FIELDS.items():
        value = getattr(msg, key)
        if isinstance(default, bool):
            out[key] = bool(value)
        elif isinstance(default, int):
            out[key] = int(value)
        elif isinstance(default, str):
            out[key] = str(value)
        else:
            out[key] = float(value)
    return out


# --- decoding by type name -----------------------------------------------------------------

_FROM_ROS: Final[Mapping[str, Any]] = {
    IMAGE: image_from_msg,
    COMPRESSED_IMAGE: image_from_jpeg_msg,
    LASER_SCAN: scan_from_msg,
    TWIST: twist_from_msg,
    TWIST_STAMPED: lambda m: twist_from_msg(m.twist),
    ODOMETRY: odom_from_msg,
    CAR_COMMAND: car_from_msg,
    GROUND_TRUTH: truth_from_msg,
}


def has_conversion(msgtype: str) -> bool:
    """Whether :func:`from_ros` converts ``msgtype`` to an edgedrive type."""
    return msgtype in _FROM_ROS


def from_ros(msgtype: str, msg: Any) -> Any:
    """A deserialized ROS message to its edgedrive type, or ``msg`` itself if there is none."""
    conv = _FROM_ROS.get(msgtype)
    return msg if conv is None else conv(msg)
