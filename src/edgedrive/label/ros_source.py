"""A live ROS 2 camera topic as a labelling source: Enter (or g) grabs the current frame.

As the OriginBot annotator does: the PC subscribes to the robot's ``image_raw`` and each grab
takes the newest frame. A frame older than :data:`STALE_S` is not grabbed (the camera may have
stopped: the page says so instead of labelling an old picture twice). The subscription runs in
a thread in its own context from :func:`edgedrive.ros.context.ros_context` (discovery kept on
this host unless the user chose a range). Image and CompressedImage are both accepted: the
message type is read from the ROS graph when the topic appears.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgedrive.data.dataset import ImageFileError
from edgedrive.label.sources import Item, Source
from edgedrive.perception.preprocess import to_bgr

STALE_S = 2.0  # s: a newer frame than this must have arrived for a grab
_JPEG_QUALITY = 95
_TYPES = {"sensor_msgs/msg/Image": "raw", "sensor_msgs/msg/CompressedImage": "jpeg"}


class RosTopicSource(Source):
    """Frames grabbed from ``topic``; each grab becomes a new item of session ``live-<date>``."""

    kind = "ros topic"

    def __init__(self, topic: str, domain_id: int | None = None, session: str | None = None):
        super().__init__(Path(topic))
        self.topic = topic
        self.session = session or time.strftime("live-%Y%m%d-%H%M%S")
        self._latest: tuple[float, np.ndarray] | None = None
        self._jpeg: dict[str, bytes] = {}
        self.received = 0
        self.bad_frames = 0
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._spin, args=(domain_id,), daemon=True)
        self._thread.start()
        self._ready.wait(timeout=30)
        if self._error is not None:
            raise self._error

    def describe(self) -> str:
        return f"ros topic {self.topic} (received {self.received})"

    def _spin(self, domain_id: int | None) -> None:
        try:
            from edgedrive.ros.context import ros_context

            with ros_context(domain_id=domain_id) as ctx:
                import rclpy
                from rclpy.executors import SingleThreadedExecutor

                from edgedrive.messages import image_from_jpeg_msg, image_from_msg
                from edgedrive.ros.qos import sensor_qos

                node = rclpy.create_node("edgedrive_label", context=ctx)
                ex = SingleThreadedExecutor(context=ctx)
                ex.add_node(node)
                self._ready.set()
                name = node.resolve_topic_name(self.topic)
                subscribed = False
                while not self._stop.is_set():
                    if not subscribed:
                        kind = next(
                            (
                                _TYPES[t[0]]
                                for n, t in node.get_topic_names_and_types()
                                if n == name and t and t[0] in _TYPES
                            ),
                            None,
                        )
                        if kind is not None:
                            self._subscribe(
                                node, kind, image_from_msg, image_from_jpeg_msg, sensor_qos()
                            )
                            subscribed = True
                    ex.spin_once(timeout_sec=0.05)
                ex.shutdown()
                node.destroy_node()
        except BaseException as err:  # reported to the constructor or to the next grab
            self._error = err
            self._ready.set()

    def _subscribe(self, node: Any, kind: str, from_raw: Any, from_jpeg: Any, qos: Any) -> None:
        if kind == "raw":
            from sensor_msgs.msg import Image as Msg
        else:
            from sensor_msgs.msg import CompressedImage as Msg

        def on_msg(msg: Any) -> None:
            try:
                img = from_raw(msg) if kind == "raw" else from_jpeg(msg)
                bgr = to_bgr(img.data, img.encoding)
            except (ValueError, TypeError):  # counted; the page shows the count
                self.bad_frames += 1
                return
            self.received += 1
            self._latest = (time.monotonic(), np.ascontiguousarray(bgr))

        node.create_subscription(Msg, self.topic, on_msg, qos)

    def grab(self) -> Item | None:
        """The newest frame as a new item, or None when none arrived in the last STALE_S s."""
        if self._error is not None:
            raise self._error
        latest = self._latest
        if latest is None or time.monotonic() - latest[0] > STALE_S:
            return None
        bgr = latest[1]
        ok, buf = cv2.imencode(".jpg", bgr, [int(cv2.IMWRITE_JPEG_QUALITY), _JPEG_QUALITY])
        if not ok:
            return None
        k = len(self.items)
        key = f"{self.session}#{k:06d}"
        self._jpeg[key] = buf.tobytes()
        item = Item(
            key=key,
            name=f"{self.topic} grab {k + 1}",
            session=self.session,
            provenance={"topic": self.topic, "grabbed_at": time.time()},
            size=(bgr.shape[1], bgr.shape[0]),
        )
        self.items.append(item)
        return item

    def encoded(self, item: Item) -> tuple[bytes, str] | None:
        return self._jpeg[item.key], "image/jpeg"

    def _read(self, item: Item) -> np.ndarray:
        img = cv2.imdecode(np.frombuffer(self._jpeg[item.key], np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise ImageFileError(item.name, "corrupt_image", "could not decode the grab")
        return img

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
