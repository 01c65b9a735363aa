"""The bag side of the message layer: a rosbags typestore with edgedrive's message types.

Serialization is rosbags' CDR serializer over a ROS 2 Jazzy typestore with the custom
``edgedrive_msgs`` types (:data:`~edgedrive.messages.CUSTOM_MSGS`) registered. The typestore is
built on first use (:func:`typestore`, cached), never at import. The custom types' ``.msg`` text
is written into every bag as its MCAP schema, so Foxglove, rosbags and ``mcap_ros2`` decode them
without any package installed (``ros2 bag play`` of those two topics needs an ``edgedrive_msgs``
package built from the same text; the standard topics play anywhere).

The conversions themselves are :mod:`edgedrive.messages` (no rosbags there); the ``*_to_msg``
functions here bind them to the typestore's classes, so the bag writer calls them without a
class argument. Everything else of :mod:`edgedrive.messages` is re-exported, so
``bag_messages.X`` keeps working for the type names, topics and ``*_from_msg`` functions.
"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING, Any

from edgedrive import messages as _m
from edgedrive.errors import UserError
from edgedrive.messages import (  # re-exported for the bag modules
    CAR_COMMAND,
    COMPRESSED_IMAGE,
    CUSTOM_MSGS,
    DEFAULT_TOPICS,
    GROUND_TRUTH,
    IMAGE,
    KIND_TYPES,
    LASER_SCAN,
    ODOMETRY,
    TRUTH_FIELDS,
    TWIST,
    TWIST_STAMPED,
    car_from_msg,
    from_ros,
    has_conversion,
    image_from_jpeg_msg,
    image_from_msg,
    odom_from_msg,
    scan_from_msg,
    stamp_of,
    to_ns,
    truth_fields,
    truth_from_msg,
    twist_from_msg,
    yaw_from_quaternion,
)
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Twist

__all__ = [
    "BagError",
    "CAR_COMMAND",
    "COMPRESSED_IMAGE",
    "CUSTOM_MSGS",
    "DEFAULT_TOPICS",
    "GROUND_TRUTH",
    "IMAGE",
    "KIND_TYPES",
    "LASER_SCAN",
    "ODOMETRY",
    "TRUTH_FIELDS",
    "TWIST",
    "TWIST_STAMPED",
    "build_typestore",
    "car_from_msg",
    "car_to_msg",
    "from_ros",
    "has_conversion",
    "header",
    "image_from_jpeg_msg",
    "image_from_msg",
    "image_to_jpeg_msg",
    "image_to_msg",
    "odom_from_msg",
    "odom_to_msg",
    "scan_from_msg",
    "scan_to_msg",
    "stamp_of",
    "to_ns",
    "truth_fields",
    "truth_from_msg",
    "truth_to_msg",
    "twist_from_msg",
    "twist_to_msg",
    "typestore",
    "yaw_from_quaternion",
]

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


class BagError(UserError, RuntimeError):
    """A bag cannot be written, read or recovered; the message names the path and the reason."""


def build_typestore() -> Typestore:
    """A new ROS 2 Jazzy typestore with the ``edgedrive_msgs`` types registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name, text in _m.CUSTOM_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@cache
def typestore() -> Typestore:
    """The typestore of edgedrive bags, built on the first call."""
    return build_typestore()


def image_to_msg(img: Image) -> Any:
    """:func:`edgedrive.messages.image_to_msg` with the typestore's classes."""
    return _m.image_to_msg(img, typestore().types)


def image_to_jpeg_msg(img: Image, quality: int) -> Any:
    """:func:`edgedrive.messages.image_to_jpeg_msg` with the typestore's classes."""
    return _m.image_to_jpeg_msg(img, quality, typestore().types)


def scan_to_msg(scan: LaserScan) -> Any:
    """:func:`edgedrive.messages.scan_to_msg` with the typestore's classes."""
    return _m.scan_to_msg(scan, typestore().types)


def twist_to_msg(cmd: Twist) -> Any:
    """:func:`edgedrive.messages.twist_to_msg` with the typestore's classes."""
    return _m.twist_to_msg(cmd, typestore().types)


def car_to_msg(stamp_s: float, cmd: CarCommand) -> Any:
    """:func:`edgedrive.messages.car_to_msg` with the typestore's classes."""
    return _m.car_to_msg(stamp_s, cmd, typestore().types)


def odom_to_msg(odom: Odometry, frame_id: str = "odom", child_frame_id: str = "base_link") -> Any:
    """:func:`edgedrive.messages.odom_to_msg` with the typestore's classes."""
    return _m.odom_to_msg(odom, typestore().types, frame_id, child_frame_id)


def truth_to_msg(stamp_s: float, truth: Any) -> Any:
    """:func:`edgedrive.messages.truth_to_msg` with the typestore's classes."""
    return _m.truth_to_msg(stamp_s, truth, typestore().types)


def header(stamp_s: float, frame_id: str) -> Any:
    """:func:`edgedrive.messages.header` with the typestore's classes."""
    return _m.header(stamp_s, frame_id, typestore().types)
