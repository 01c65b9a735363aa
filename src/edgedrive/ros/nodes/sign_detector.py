"""``sign_detector``: camera frames in, sign detections out, around the core sign detector.

Subscribes ``image_raw`` (Image) and ``image_raw/compressed`` (CompressedImage); runs the ONNX
model ``model`` through :func:`~edgedrive.perception.yolo_onnx.open_sign_detector` (edgedrive's
own export, or a YOLOv5/v8 ONNX file exported by Ultralytics) at confidence ``conf``; publishes
``detections`` (edgedrive_msgs/SignDetections: the frame's header, and per sign its class name
and index in ``edgedrive.signs.SIGN_CLASSES``, score and box in px of that frame), one message
per frame, an empty list for a frame without signs. With ``debug_image``, ``~/debug_image``
shows the boxes. A frame that cannot be decoded, or whose header stamp is older than the last
frame used (``out_of_order``, :class:`~edgedrive.ros.stamps.StampGuard`; after ``rearm_after``
s without a frame used, the next one is used whatever its stamp), is counted by reason and
answered with no message: the sign controller's detections timeout then stops the robot.
So is a frame stamped more than ``future_tolerance`` s ahead of this node's clock
(``future_stamp``), and one wider or taller than ``max_width`` x ``max_height`` px
(``too_large``, refused from its header before decoding), an empty or broken one included:
the node lives on. Number parameters have bounded ranges (``ranges``); a value outside, or
NaN, refuses to start the node.

Under load (8-35 ms a frame on a small CPU, against a 33 ms camera period) the newest frame
wins: the subscription callback only checks the stamp and puts the frame in a one-frame
mailbox (:class:`~edgedrive.ros.latest.LatestSlot`); a frame that replaces one not yet taken is
counted as ``dropped.superseded`` in /diagnostics. Decoding and detection run in a worker
thread on the newest frame, so detections never lag behind a queue of old frames. An
unexpected error in the worker ends the node as a crash in a callback does (exit 1).

In one process with the camera (``edgedrive node camera+sign_detector``) the camera node hands
each frame over directly (:mod:`edgedrive.ros.intra`): the same check and mailbox, on the
camera's thread, and no DDS subscription.
"""

from __future__ import annotations

import functools
import threading
import time
from typing import Any

import cv2
import numpy as np

from edgedrive import messages as m
from edgedrive.errors import UserError
from edgedrive.perception.jpeg import FrameTooLarge
from edgedrive.perception.preprocess import to_bgr
from edgedrive.ros.interfaces import import_msgs
from edgedrive.ros.latest import LatestSlot
from edgedrive.ros.lost_frames import subscribe_camera
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.qos import command_qos, image_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.stamps import StampGuard
from edgedrive.signs import CONTROLLER_CONFIDENCE, SIGN_CLASSES
from edgedrive.types import Detection, Image


def draw_detections(bgr: np.ndarray, dets: list[Detection]) -> np.ndarray:
    """A copy of ``bgr`` with each box and its class and score."""
    import cv2

    out = np.ascontiguousarray(bgr).copy()
    for d in dets:
        p1, p2 = (int(d.x1), int(d.y1)), (int(d.x2), int(d.y2))
        cv2.rectangle(out, p1, p2, (0, 255, 255), 1)
        text = f"{SIGN_CLASSES[d.class_id]} {d.confidence:.2f}"
        cv2.putText(
            out, text, (p1[0], max(p1[1] - 3, 8)), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 255, 255), 1
        )
    return out


class SignDetectorNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "sign_detector"
    defaults = {
        "model": "",  # an ONNX sign detector (edgedrive's or an Ultralytics export)
        "conf": CONTROLLER_CONFIDENCE,
        "threads": 1,
        "image_qos": "sensor",
        "debug_image": False,
        "rearm_after": 0.5,  # s without a frame used: then an older stamp is accepted again
        "future_tolerance": 0.2,  # s a frame's stamp may be ahead of this node's clock
        "max_width": 1920,  # px: a wider frame is refused before decoding
        "max_height": 1080,  # px: a taller one too
    }
    ranges = {
        "conf": Range(0.0, 1.0),
        "threads": Range(1, 64),
        "rearm_after": Range(0.01, 10.0, "s"),
        "future_tolerance": Range(0.0, 5.0, "s"),
        "max_width": Range(16, 8192, "px"),
        "max_height": Range(16, 8192, "px"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from sensor_msgs.msg import Image as ImageMsg

        from edgedrive.perception.yolo_onnx import open_sign_detector

        p = self.params
        if not p["model"]:
            raise UserError("model: give an ONNX sign detector (-p model:=FILE)")
        self.detector = open_sign_detector(
            str(p["model"]), conf=float(p["conf"]), threads=int(p["threads"])
        )
        self.msgs = import_msgs().msg
        self.classes = rclpy_classes()
        self.pub = self.node.create_publisher(self.msgs.SignDetections, "detections", command_qos())
        self.debug_pub = (
            self.node.create_publisher(ImageMsg, "~/debug_image", image_qos("sensor"))
            if p["debug_image"]
            else None
        )
        self.stamps = StampGuard(
            rearm_after_s=float(p["rearm_after"]),
            future_tolerance_s=float(p["future_tolerance"]),
        )
        self.max_frame = (int(p["max_width"]), int(p["max_height"]))
        self.slot: LatestSlot[tuple[Any, Any, str, float]] = LatestSlot()
        self._lock = threading.Lock()  # the telemetry and stamps, written by several threads
        self._crash: BaseException | None = None
        self._worker = threading.Thread(target=self._work, name="sign_detector", daemon=True)
        self._worker.start()
        # The worker's unexpected error is raised in the executor, where the runner stops.
        self.node.create_timer(0.05, self._raise_crash)
        # Last: a camera composed into this process hands frames over from now on.
        frames = image_qos(str(p["image_qos"]))
        subscribe_camera(
            self.node, self._on_image, self._on_jpeg, frames, self.telemetry, self._on_local
        )

    def _on_image(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_msg, msg, max_size=self.max_frame)
        self._handle(msg.header, decode, "bad_image")

    def _on_jpeg(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_jpeg_msg, msg, max_size=self.max_frame)
        self._handle(msg.header, decode, "bad_jpeg")

    def _on_local(self, img: Image) -> None:
        """A frame from a camera node in this process, on its thread (:mod:`edgedrive.ros.intra`):
        checked and put in the slot, as a subscription's; the worker detects."""
        header = m.header(img.stamp, img.frame_id, self.classes)
        self._handle(header, lambda: img, "bad_image")

    def _handle(self, header: Any, decode: Any, reason: str) -> None:
        """A frame whose std_msgs/Header is ``header``; ``decode()`` gives its pixels."""
        t0 = time.perf_counter()
        stamp = m.stamp_of(header)
        now = self.now()
        with self._lock:
            self.telemetry.on_input()
            why = self.stamps.check(stamp, now)
            if why is not None:
                self.telemetry.on_drop(why)
        if why is not None:
            detail = (
                f"{self.stamps.behind_s(stamp):.3f} s behind the last frame used"
                if why == "out_of_order"
                else f"{stamp:.3f} s, this node's clock {now:.3f} s"
            )
            self.node.get_logger().warn(
                f"frame dropped ({why}): stamp {detail}", throttle_duration_sec=2
            )
            return
        if self.slot.put((header, decode, reason, t0)):
            with self._lock:  # the one waiting was never looked at: the newest frame wins
                self.telemetry.on_drop("superseded")

    def _work(self) -> None:
        while not self.slot.closed:
            item = self.slot.take(timeout_s=0.1)
            if item is None:
                continue
            try:
                self._detect(*item)
            except BaseException as err:  # noqa: BLE001 - handed to the executor: a crash
                self._crash = err
                return

    def _raise_crash(self) -> None:
        if self._crash is not None:
            raise RuntimeError(f"sign detector worker failed: {self._crash!r}") from self._crash

    def _detect(self, header: Any, decode: Any, reason: str, t0: float) -> None:
        try:
            img = decode()
            bgr = to_bgr(img.data, img.encoding)
            dets = self.detector.detect(bgr)
        except (ValueError, cv2.error) as err:  # counted; no message, so the controller stops
            reason = "too_large" if isinstance(err, FrameTooLarge) else reason
            with self._lock:
                self.telemetry.on_drop(reason)
            self.node.get_logger().warn(f"frame dropped ({reason}): {err}", throttle_duration_sec=2)
            return
        self.pub.publish(detections_to_msg(dets, header, self.msgs))
        if self.debug_pub is not None:
            dbg = Image(stamp=img.stamp, data=draw_detections(bgr, dets), encoding="bgr8")
            self.debug_pub.publish(m.image_to_msg(dbg, self.classes))
        with self._lock:
            self.telemetry.on_processed(time.perf_counter() - t0)

    def publish_diagnostics(self) -> None:
        with self._lock:
            super().publish_diagnostics()

    def close(self) -> None:
        self.slot.close()
        self._worker.join(timeout=2.0)
        super().close()


def detections_to_msg(dets: list[Detection], header: Any, msgs: Any) -> Any:
    """The core's Detection list as edgedrive_msgs/SignDetections (``msgs``: its ``msg``
    module) with ``header``: the frame's, whose pixels the boxes are in."""
    out = msgs.SignDetections(header=header)
    out.detections = [
        msgs.SignDetection(
            class_name=SIGN_CLASSES[d.class_id],
            class_id=int(d.class_id),
            score=float(d.confidence),
            x_min=float(d.x1),
            y_min=float(d.y1),
            x_max=float(d.x2),
            y_max=float(d.y2),
        )
        for d in dets
    ]
    return out


def detections_from_msg(msg: Any) -> list[Detection]:
    """edgedrive_msgs/SignDetections to the core's Detection list (px of the named frame)."""
    return [
        Detection(
            class_id=int(d.class_id),
            confidence=float(d.score),
            x1=float(d.x_min),
            y1=float(d.y_min),
            x2=float(d.x_max),
            y2=float(d.y_max),
            label=str(d.class_name),
        )
        for d in msg.detections
    ]
