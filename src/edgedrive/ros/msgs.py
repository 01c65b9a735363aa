"""rclpy's message classes by full type name, for :mod:`edgedrive.messages`' conversions.

The same ``*_to_msg`` functions build the bag writer's rosbags messages and these. Array
fields are handed to rclpy as bytes: assigning a numpy array to ``Image.data`` goes element by
element (122 ms for a 960x544 frame, against 0.4 ms for ``tobytes()``).

Raw frames go out already serialized (:func:`image_cdr`): ``Publisher.publish(bytes)`` skips
rclpy's Python -> C message conversion and rmw's own serialization, two copies of the frame.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
from collections.abc import Callable
from typing import Any

import numpy as np

from edgedrive import messages as m

_STANDARD = (
    m.IMAGE,
    m.COMPRESSED_IMAGE,
    m.LASER_SCAN,
    m.TWIST,
    m.TWIST_STAMPED,
    m.ODOMETRY,
    m.TIME,
    m.HEADER,
    m.VECTOR3,
    m.POINT,
    m.QUATERNION,
    m.POSE,
    m.POSE_WITH_COVARIANCE,
    m.TWIST_WITH_COVARIANCE,
)
_BYTE_FIELDS = {m.IMAGE: "data", m.COMPRESSED_IMAGE: "data"}


def message_class(type_name: str) -> Any:
    """The rclpy class of ``pkg/msg/Name``."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _bytes_for(cls: Any, field: str) -> Callable[..., Any]:
    def build(**kwargs: Any) -> Any:
        value = kwargs.get(field)
        if value is not None and not isinstance(value, bytes | bytearray):
            kwargs[field] = (
                memoryview(value).tobytes() if hasattr(value, "tobytes") else bytes(value)
            )
        return cls(**kwargs)

    return build


def image_cdr(img: Any) -> bytes:
    """An edgedrive Image as a serialized sensor_msgs/Image (CDR, little endian), for
    ``Publisher.publish``: subscribers get the message ``publish(image_to_msg(...))`` sends.

    rosbags serializes every field but the pixels (an empty ``data``); ``data`` is the
    message's last field, a uint32 length and the bytes, so the pixels are appended once, one
    copy of the frame, where building rclpy's message and publishing it makes three."""
    from edgedrive.data import bag_messages as bm

    msg = bm.image_to_msg(img)
    pixels = msg.data
    msg.data = _EMPTY
    head = bm.typestore().serialize_cdr(msg, m.IMAGE)
    return b"".join((head[:-4], len(pixels).to_bytes(4, "little"), pixels))


_EMPTY = np.zeros(0, np.uint8)


@functools.cache
def rclpy_classes() -> dict[str, Any]:
    """Full type name -> rclpy message class (edgedrive_msgs' types when they are built)."""
    classes: dict[str, Any] = {}
    for name in _STANDARD:
        cls = message_class(name)
        classes[name] = _bytes_for(cls, _BYTE_FIELDS[name]) if name in _BYTE_FIELDS else cls
    for name in m.CUSTOM_MSGS:
        # edgedrive_msgs not built: the nodes that need its types say so.
        with contextlib.suppress(ImportError):
            classes[name] = message_class(name)
    return classes
