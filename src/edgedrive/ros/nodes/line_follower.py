"""``line_follower``: camera frames in, ``cmd_vel`` out (seed 000's node), around the core classes.

Subscribes ``image_raw`` (sensor_msgs/Image: bgr8, rgb8, mono8 or nv12) and
``image_raw/compressed`` (CompressedImage), runs :class:`~edgedrive.perception.line.OnnxLineDetector`
(``model``: an ONNX file) or :class:`~edgedrive.perception.line.ThresholdLineDetector`
(``model: threshold``), steps the line controller (``controller``: a profile name or YAML file)
with the frame's stamp, and publishes ``cmd_vel`` (Twist). With ``debug_image``, also
``~/debug_image`` with the line point drawn.

Safety: when no frame has arrived for ``image_timeout`` s since the last one (the publisher
died, the camera stalled), a zero Twist every ``watchdog_period`` s. Both are on the node's
clock: wall time on a robot; simulated time under ``use_sim_time``, so that a lock-step
simulator slowed down by a loaded machine is not mistaken for a dead camera (there a frame's
arrival is the newer of the clock and its stamp, as the clock may lag); a frame that cannot be
decoded is counted by reason and answered with a zero Twist; a lost line or a non-finite
estimate is the controller's to stop on. A frame whose header stamp is older than the last
frame used (:class:`~edgedrive.ros.stamps.StampGuard`) is counted (``out_of_order``) and not
used, and it does not feed the watchdog: frames that keep coming from the past stop the robot
after ``image_timeout``, and the next one is then followed again; one stamped more than
``future_tolerance`` s ahead of the node's clock (``future_stamp``) is dropped the same way, so
that under sim time (where a frame's arrival may be its stamp) it cannot hold off the
watchdog. Frames are checked before decoding: a frame larger than the camera's 960x544 px
(``too_large``: a JPEG header saying 16000x16000 would take 768 MB to decode), an empty or
broken one, all count by reason and are answered with a zero Twist; the node lives on. Every
timing parameter has a bounded range (``ranges``); a value outside, or NaN, refuses to start.
On shutdown: a zero Twist.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import cv2
import numpy as np

from edgedrive import messages as m
from edgedrive.contract import FRAME_HEIGHT, FRAME_WIDTH
from edgedrive.perception.jpeg import FrameTooLarge
from edgedrive.perception.line import LineEstimate
from edgedrive.perception.preprocess import to_bgr
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.qos import command_qos, image_qos, sensor_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.stamps import StampGuard
from edgedrive.ros.watchdog import stop_when_stale
from edgedrive.types import STOP, Image, Twist


def draw_estimate(img: Image, est: LineEstimate) -> np.ndarray:
    """A bgr8 copy of the frame with the line point (red cross) or LOST written on it."""
    import cv2

    out = to_bgr(img.data, img.encoding).copy()
    if est.lost:
        cv2.putText(out, "LOST", (10, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (0, 0, 255), 3)
    else:
        point = (int(round(est.x_px)), int(round(est.y_px)))
        cv2.drawMarker(out, point, (0, 0, 255), cv2.MARKER_CROSS, 22, 3)
    return out


class LineFollowerNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "line_follower"
    defaults = {
        "model": "threshold",  # an ONNX line model, or "threshold" for the classical baseline
        "threshold": 100.0,  # grey level of the threshold baseline
        "controller": "pursuit",  # a line controller profile or YAML file
        "threads": 1,  # ONNX Runtime intra-op threads
        "image_timeout": 0.25,  # s of wall time without a frame -> zero Twist
        "watchdog_period": 0.05,  # s
        "debug_image": False,
        "image_qos": "sensor",  # sensor (a camera's best effort) or reliable (a lock-step sim)
        "future_tolerance": 0.2,  # s a frame's stamp may be ahead of the node's clock
    }
    ranges = {
        "threshold": Range(0.0, 255.0, "grey level"),
        "threads": Range(1, 64),
        "image_timeout": Range(0.01, 10.0, "s"),
        "watchdog_period": Range(0.005, 1.0, "s"),
        "future_tolerance": Range(0.0, 5.0, "s"),
    }
    #: The largest frame taken (w, h px): the seed's camera, until a camera profile parameter.
    max_frame = (FRAME_WIDTH, FRAME_HEIGHT)

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from geometry_msgs.msg import Twist as TwistMsg
        from sensor_msgs.msg import CompressedImage
        from sensor_msgs.msg import Image as ImageMsg

        from edgedrive.control.line import load_line_controller

        p = self.params
        self.detector = self._detector(str(p["model"]), float(p["threshold"]), int(p["threads"]))
        self.controller = load_line_controller(str(p["controller"]))
        self.classes = rclpy_classes()
        self.cmd_pub = self.node.create_publisher(TwistMsg, "cmd_vel", command_qos())
        self.debug_pub = (
            self.node.create_publisher(ImageMsg, "~/debug_image", sensor_qos())
            if p["debug_image"]
            else None
        )
        frames = image_qos(str(p["image_qos"]))
        self.node.create_subscription(ImageMsg, "image_raw", self._on_image, frames)
        self.node.create_subscription(
            CompressedImage, "image_raw/compressed", self._on_jpeg, frames
        )
        self.timeout_s = float(p["image_timeout"])
        self.stamps = StampGuard(
            rearm_after_s=self.timeout_s, future_tolerance_s=float(p["future_tolerance"])
        )
        self._sim_time = bool(self.node.get_parameter("use_sim_time").value)
        self.watchdog = stop_when_stale(
            self, self.timeout_s, float(p["watchdog_period"]), lambda: self.publish(STOP)
        )

    @staticmethod
    def _detector(model: str, threshold: float, threads: int) -> Any:
        from edgedrive.perception.line import OnnxLineDetector, ThresholdLineDetector

        if model == "threshold":
            return ThresholdLineDetector(threshold=threshold)
        return OnnxLineDetector(model, threads=threads)

    def publish(self, cmd: Twist) -> None:
        self.cmd_pub.publish(m.twist_to_msg(cmd, self.classes))

    def _on_image(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_msg, max_size=self.max_frame)
        self._handle(msg, decode, "bad_image")

    def _on_jpeg(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_jpeg_msg, max_size=self.max_frame)
        self._handle(msg, decode, "bad_jpeg")

    def _handle(self, msg: Any, decode: Any, reason: str) -> None:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        now = self.now()
        stamp = m.stamp_of(msg.header)
        why = self.stamps.check(stamp, now)
        if why is not None:
            # Older than a frame already acted on, or from the future: never drive on it (and
            # no answer, so a stream of them reaches the watchdog's stop).
            self.telemetry.on_drop(why)
            detail = (
                f"{self.stamps.behind_s(stamp):.3f} s behind the last frame used"
                if why == "out_of_order"
                else f"{stamp:.3f} s, this node's clock {now:.3f} s"
            )
            self.node.get_logger().warn(
                f"frame dropped ({why}): stamp {detail}", throttle_duration_sec=2
            )
            return
        # Under sim time a frame's stamp is the simulated time it was taken; this node's /clock
        # can lag its frames by several steps (another subscription, handled later), and the
        # watchdog, comparing a caught-up clock with a lagging arrival time, stopped the robot
        # between frames of a lock-step run.
        self.watchdog.arrived(now, stamp if self._sim_time else None)
        try:
            img = decode(msg)
            est = self.detector.detect(img)
        except (ValueError, cv2.error) as err:  # bad encoding, size or data: counted, a stop
            reason = "too_large" if isinstance(err, FrameTooLarge) else reason
            self.telemetry.on_drop(reason)
            self.node.get_logger().warn(f"frame dropped ({reason}): {err}", throttle_duration_sec=2)
            self.publish(STOP)
            return
        self.publish(self.controller.step(est, img.stamp))
        if self.debug_pub is not None:
            dbg = Image(stamp=img.stamp, data=draw_estimate(img, est), encoding="bgr8")
            self.debug_pub.publish(m.image_to_msg(dbg, self.classes))
        self.telemetry.on_processed(time.perf_counter() - t0)

    def health(self) -> tuple[bool, str]:
        return self.watchdog.health(self.now())

    def on_stop(self) -> None:
        self.publish(STOP)
