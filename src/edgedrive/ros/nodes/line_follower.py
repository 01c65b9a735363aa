"""``line_follower``: the OriginBot line follower's node: camera frames in, ``cmd_vel`` out.

Subscribes ``image_raw`` (sensor_msgs/Image: bgr8, rgb8, mono8 or nv12) and
``image_raw/compressed`` (CompressedImage), runs :class:`~edgedrive.perception.line.OnnxLineDetector`
(``model``: an ONNX file) or :class:`~edgedrive.perception.line.ThresholdLineDetector`
(``model: threshold``), steps the line controller (``controller``: a profile name or YAML file)
with the frame's stamp, and publishes ``cmd_vel`` (Twist). With ``debug_image``, also
``~/debug_image`` with the line point drawn.

**Its estimate** (for the live view, a recorder, a plot), after each command:
``line/estimate`` (geometry_msgs/PointStamped, reliable, depth 10): the header is the frame's
stamp and frame_id; ``point.x``, ``point.y`` the line point in pixels of the frame received
(x right, y down from its top-left corner; the camera profile's size), NaN both when the line
is lost; ``point.z`` the detector's confidence in [0, 1] (0 when lost): no standard message
has a 2-D image point with a score, and PointStamped plots in any ROS tool. A frame that is
dropped or refused has no estimate. ``line/crop`` (sensor_msgs/RegionOfInterest, reliable,
transient local: a subscriber that joins later still gets it), once at start: the rows the
detector sees, ``y_offset`` its top row and ``height`` its rows, the frame's full width.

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
watchdog. Frames are checked before decoding: a frame larger than the camera profile's size
(``too_large``: a JPEG header saying 16000x16000 would take 768 MB to decode), an empty or
broken one, all count by reason and are answered with a zero Twist; the node lives on. Every
timing parameter has a bounded range (``ranges``); a value outside, or NaN, refuses to start.
On shutdown: a zero command.

**The camera** (``camera``: a profile name, the camera node's names, or a YAML file; default
``originbot_x3``, 960x544): every frame must have its size, else it is refused
(``dropped.wrong_size``, the log naming the size expected) and answered with a zero command.
The line crop and the resize to the model's input come from it
(:class:`~edgedrive.ros.camera_line.CameraLineDetector`), and so does the pursuit
controller's back-projection: a ``steering: pursuit`` profile gets this camera in place of
its own ``camera:`` (logged when they differ). The ``originbot_x3`` and bearing laws get the
point in the contract frame's pixels, in which their gains are written.

**In one process with the camera** (``edgedrive node camera+line_follower``): the camera
node hands each frame over directly (:mod:`edgedrive.ros.intra`), and this node then does not
subscribe to ``image_raw`` over DDS; the rules above are the same.

**Command type** (``cmd_type``, :mod:`edgedrive.ros.velocity`): ``twist`` (default),
``twist_stamped`` (stamped with this node's clock in ``base_link``) or ``car`` (CarCommand,
throttle 1 at ``max_linear`` m/s, steering 1 at ``max_angular`` rad/s). A listener on
``cmd_vel`` that wants another type is a WARN in /diagnostics.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgedrive import messages as m
from edgedrive.perception.jpeg import FrameTooLarge
from edgedrive.perception.line import LineEstimate
from edgedrive.perception.preprocess import to_bgr
from edgedrive.ros.camera_line import CameraLineDetector, FrameSizeError
from edgedrive.ros.lost_frames import subscribe_camera
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.qos import command_qos, image_qos, latched_qos, sensor_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.stamps import StampGuard
from edgedrive.ros.velocity import VelocityType, resolve_cmd_type
from edgedrive.ros.velocity_io import VelocityPublisher
from edgedrive.ros.watchdog import stop_when_stale
from edgedrive.types import STOP, Image, Twist


def estimate_to_msg(stamp_s: float, frame_id: str, est: LineEstimate, classes: Any) -> Any:
    """geometry_msgs/PointStamped of an estimate in the frame's pixels (module docstring)."""
    from geometry_msgs.msg import Point, PointStamped

    nan = float("nan")
    x, y = (nan, nan) if est.lost else (float(est.x_px), float(est.y_px))
    conf = 0.0 if est.lost else float(est.confidence)
    return PointStamped(header=m.header(stamp_s, frame_id, classes), point=Point(x=x, y=y, z=conf))


def estimate_from_msg(msg: Any) -> tuple[float, float, float, float]:
    """(stamp s, x px, y px, confidence) of a ``line/estimate`` message; x, y NaN when lost."""
    p = msg.point
    return m.stamp_of(msg.header), float(p.x), float(p.y), float(p.z)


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
        "camera": "originbot_x3",  # camera profile: frame size, crop, pursuit's back-projection
        "cmd_type": "twist",  # cmd_vel: twist | twist_stamped | car
        "max_linear": 0.6,  # m/s at throttle 1 (cmd_type car)
        "max_angular": 10.9,  # rad/s at steering 1 (cmd_type car)
    }
    ranges = {
        "threshold": Range(0.0, 255.0, "grey level"),
        "threads": Range(1, 64),
        "image_timeout": Range(0.01, 10.0, "s"),
        "watchdog_period": Range(0.005, 1.0, "s"),
        "future_tolerance": Range(0.0, 5.0, "s"),
        "max_linear": Range(0.01, 20.0, "m/s"),
        "max_angular": Range(0.01, 50.0, "rad/s"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from sensor_msgs.msg import Image as ImageMsg

        from edgedrive.camera import load_camera

        p = self.params
        self._lock = threading.Lock()
        spec = load_camera(str(p["camera"]))
        self.max_frame = (spec.width, spec.height)
        detector = self._detector(str(p["model"]), float(p["threshold"]), int(p["threads"]))
        self.frames = CameraLineDetector(detector, spec)
        self.detector = detector
        self.controller, self.pursuit = self._controller(str(p["controller"]), str(p["camera"]))
        self.classes = rclpy_classes()
        kind = resolve_cmd_type(self.node.get_name(), p, VelocityType.TWIST)
        self.cmd_pub = VelocityPublisher(
            self, "cmd_vel", kind, float(p["max_linear"]), float(p["max_angular"])
        )
        top, bottom = self.frames.top, self.frames.bottom
        self.node.get_logger().info(
            f"camera {spec.name}: {spec.width}x{spec.height} px, line crop rows {top}..{bottom}; "
            f"commands: {kind} on cmd_vel"
        )
        self.debug_pub = (
            self.node.create_publisher(ImageMsg, "~/debug_image", sensor_qos())
            if p["debug_image"]
            else None
        )
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import RegionOfInterest

        self.estimate_pub = self.node.create_publisher(PointStamped, "line/estimate", command_qos())
        self.crop_pub = self.node.create_publisher(RegionOfInterest, "line/crop", latched_qos())
        self.crop_pub.publish(
            RegionOfInterest(
                x_offset=0, y_offset=int(top), height=int(bottom - top), width=int(spec.width)
            )
        )
        self.timeout_s = float(p["image_timeout"])
        self.stamps = StampGuard(
            rearm_after_s=self.timeout_s, future_tolerance_s=float(p["future_tolerance"])
        )
        self._sim_time = bool(self.node.get_parameter("use_sim_time").value)
        self.watchdog = stop_when_stale(
            self, self.timeout_s, float(p["watchdog_period"]), self._stale_stop
        )
        # Last: a camera composed into this process hands frames over from now on, on its
        # own thread, to a node that must be whole by then.
        frames = image_qos(str(p["image_qos"]))
        subscribe_camera(
            self.node, self._on_image, self._on_jpeg, frames, self.telemetry, self._on_local
        )

    @staticmethod
    def _detector(model: str, threshold: float, threads: int) -> Any:
        from edgedrive.perception.line import OnnxLineDetector, ThresholdLineDetector

        if model == "threshold":
            return ThresholdLineDetector(threshold=threshold)
        return OnnxLineDetector(model, threads=threads)

    def _controller(self, name: str, camera: str) -> tuple[Any, bool]:
        """The line controller, a pursuit one back-projecting through ``camera``; and whether
        it is pursuit (it takes the estimate in the camera's pixels)."""
        from edgedrive.config import load_yaml
        from edgedrive.control import line as lc

        key = lc.PROFILE_ALIASES.get(name, name)
        path = lc.CONFIG_DIR / lc.PROFILES[key] if key in lc.PROFILES else Path(name)
        if not path.is_file():
            lc.load_line_controller(name)  # its error names the profiles and the file
        config = lc.parse_line_config(load_yaml(path), str(path))
        pursuit = isinstance(config, lc.PdLineConfig) and config.steering == "pursuit"
        if pursuit and config.camera != camera:
            self.node.get_logger().info(
                f"controller {name}: back-projection through camera {camera} "
                f"(the profile says {config.camera})"
            )
            config = config.model_copy(update={"camera": camera})
        return lc.make_line_controller(config), pursuit

    def publish(self, cmd: Twist) -> None:
        self.cmd_pub.publish(cmd)

    def _stale_stop(self) -> None:
        with self._lock:
            self.publish(STOP)

    def _on_image(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_msg, msg, max_size=self.max_frame)
        self._handle(m.stamp_of(msg.header), msg.header.frame_id, decode, "bad_image")

    def _on_jpeg(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_jpeg_msg, msg, max_size=self.max_frame)
        self._handle(m.stamp_of(msg.header), msg.header.frame_id, decode, "bad_jpeg")

    def _on_local(self, img: Image) -> None:
        """A frame from a camera node in this process, on its thread (:mod:`edgedrive.ros.intra`):
        the lock keeps the watchdog's stop from interleaving with it."""
        with self._lock:
            self._handle(img.stamp, img.frame_id, lambda: img, "bad_image")

    def _handle(
        self, stamp: float, frame_id: str, decode: Callable[[], Image], reason: str
    ) -> None:
        """One frame taken at ``stamp`` (s) in ``frame_id``; ``decode()`` gives its pixels."""
        t0 = time.perf_counter()
        self.telemetry.on_input()
        now = self.now()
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
            img = decode()
            est_camera, est_contract = self.frames.detect(img)
        except (ValueError, cv2.error) as err:  # bad encoding, size or data: counted, a stop
            if isinstance(err, FrameTooLarge):
                reason = "too_large"
            elif isinstance(err, FrameSizeError):
                reason = "wrong_size"
            self.telemetry.on_drop(reason)
            self.node.get_logger().warn(f"frame dropped ({reason}): {err}", throttle_duration_sec=2)
            self.publish(STOP)
            return
        self.publish(self.controller.step(est_camera if self.pursuit else est_contract, img.stamp))
        # After the command, so that it costs the robot's reaction nothing.
        self.estimate_pub.publish(estimate_to_msg(img.stamp, frame_id, est_camera, self.classes))
        if self.debug_pub is not None:
            dbg = Image(stamp=img.stamp, data=draw_estimate(img, est_camera), encoding="bgr8")
            self.debug_pub.publish(m.image_to_msg(dbg, self.classes))
        self.telemetry.on_processed(time.perf_counter() - t0)

    def health(self) -> tuple[bool, str]:
        ok, message = self.watchdog.health(self.now())
        dropped = self.telemetry.dropped
        wrong = dropped.get("wrong_size", 0) + dropped.get("too_large", 0)
        if ok and wrong and wrong >= self.telemetry.received:  # every frame so far refused
            w, h = self.max_frame
            return False, (
                f"every frame refused: camera profile {self.frames.spec.name} expects {w}x{h} "
                f"px (set the camera parameter to this camera's profile)"
            )
        return ok, message

    def on_stop(self) -> None:
        self.publish(STOP)
