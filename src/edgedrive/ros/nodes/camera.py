"""``camera``: a camera source as ROS 2 topics (``image_raw`` or ``image_raw/compressed``, and
``camera_info``), around :class:`~edgedrive.hardware.cameras.CameraPump`.

``source`` picks the camera (:mod:`edgedrive.hardware.cameras.source`: ``/dev/video0``,
``gst:...``, ``picamera2``, an ``http://`` MJPEG or ``rtsp://`` URL, a video file or an image
folder). ``camera`` is the camera profile (a name or YAML file): it gives the size asked of the
device and required of every frame, the rate asked for, and ``camera_info`` (its intrinsics,
no distortion). ``output``: ``raw`` publishes sensor_msgs/Image bgr8 on ``image_raw``;
``compressed`` publishes sensor_msgs/CompressedImage on ``image_raw/compressed``, where MJPEG
frames (a V4L2 camera in MJPEG, an HTTP stream, a folder of JPEG files) go out as the bytes
the camera sent, with no decode and re-encode, and other frames are JPEG-encoded at
``jpeg_quality``. Each message's header stamp is the frame's capture time (the device's own
timestamp where it has one), ``frame_id`` its frame; ``camera_info`` has the same header. A
topic nobody subscribes to is not published: no frame is serialized for no reader.

Composed with a line follower, a pilot or a sign detector in one process (``edgedrive node
camera+line_follower``), the camera hands it each frame directly, on the camera's thread,
before publishing
(:mod:`edgedrive.ros.intra`; docs/ros.md, "Camera and follower in one process").

Faults: a camera that cannot be opened, is unplugged, or stalls (no data for
``stall_timeout`` s) is reported in ``/diagnostics`` (WARN with the reason) and reopened with
backoff (``backoff_initial`` s doubling to ``backoff_max`` s); the node never exits for it. A
frame whose size is not the profile's is counted (``dropped.wrong_size``) and not published;
a frame that cannot be decoded is counted by reason. A subscriber that drives from the frames
(the line follower) stops the robot on its own watchdog when they stop.
"""

from __future__ import annotations

import time
from typing import Any

from edgedrive import messages as m
from edgedrive.camera import CameraSpec, load_camera
from edgedrive.errors import UserError
from edgedrive.hardware.cameras import Backoff, CameraPump, Frame, SourceOptions, open_source
from edgedrive.ros.msgs import image_cdr, rclpy_classes
from edgedrive.ros.qos import image_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.types import Image

OUTPUTS = ("raw", "compressed")
#: compressed_image_transport's format string for a JPEG of bgr8 pixels.
JPEG_FORMAT = "bgr8; jpeg compressed bgr8"


def image_message(
    frame: Frame,
    output: str,
    frame_id: str,
    quality: int,
    classes: m.MessageClasses,
    img: Image | None = None,
) -> Any:
    """The message for one frame, stamped with its capture time: a bgr8 Image (``raw``, already
    serialized: :func:`~edgedrive.ros.msgs.image_cdr`) or a CompressedImage (``compressed``)
    holding the camera's own JPEG bytes when it sent JPEG. ``img``: the frame already decoded
    (:func:`frame_image`)."""
    if output == "compressed" and frame.jpeg is not None:
        return classes[m.COMPRESSED_IMAGE](
            header=m.header(frame.stamp, frame_id, classes), format=JPEG_FORMAT, data=frame.jpeg
        )
    img = img if img is not None else frame_image(frame, frame_id)
    if output == "compressed":
        return m.image_to_jpeg_msg(img, quality, classes)
    return image_cdr(img)


def frame_image(frame: Frame, frame_id: str) -> Image:
    """The frame as a bgr8 Image stamped with its capture time (JPEG decoded)."""
    return Image(stamp=frame.stamp, data=frame.bgr(), encoding="bgr8", frame_id=frame_id)


def camera_info_message(spec: CameraSpec, header: Any) -> Any:
    """sensor_msgs/CameraInfo of a camera profile with ``header``: its intrinsics and, when
    it has been calibrated, its distortion model and coefficients (``plumb_bob`` with zeros
    when it has none)."""
    from sensor_msgs.msg import CameraInfo

    from edgedrive.camera import camera_info_fields

    f = camera_info_fields(spec)
    return CameraInfo(
        header=header,
        width=f["width"],
        height=f["height"],
        distortion_model=f["distortion_model"],
        d=f["d"],
        k=f["k"],
        r=f["r"],
        p=f["p"],
    )


class CameraNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "camera"
    defaults = {
        "source": "",  # /dev/videoN, gst:PIPELINE, picamera2[:N], http(s)://, rtsp://, file, folder
        "camera": "originbot_x3",  # camera profile: size, rate, camera_info
        "output": "raw",  # raw (Image bgr8) or compressed (CompressedImage, MJPEG passed through)
        "width": 0,  # px asked of the device; 0: the profile's
        "height": 0,
        "fps": 0.0,  # Hz asked of the device; 0: the profile's rate_hz
        "pixel_format": "auto",  # V4L2: auto (MJPEG, else YUYV), mjpeg or yuyv
        "rate": 0.0,  # replay rate of a file or folder, Hz; 0: its own
        "loop": False,  # replay a file or folder again from the start
        "jpeg_quality": 90,  # compressed output of frames the camera did not send as JPEG
        "frame_id": "camera_optical",
        "image_qos": "sensor",  # sensor (best effort) or reliable
        "stall_timeout": 2.0,  # s without data: the stream is stalled
        "backoff_initial": 0.5,  # s before the first reconnect, doubling
        "backoff_max": 10.0,  # s, the longest wait between reconnects
        "check_size": True,  # drop (and count) frames whose size is not the profile's
    }
    ranges = {
        "width": Range(0, 8192, "px"),
        "height": Range(0, 8192, "px"),
        "fps": Range(0.0, 240.0, "Hz"),
        "rate": Range(0.0, 1000.0, "Hz"),
        "jpeg_quality": Range(1, 100),
        "stall_timeout": Range(0.05, 60.0, "s"),
        "backoff_initial": Range(0.01, 60.0, "s"),
        "backoff_max": Range(0.01, 600.0, "s"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from sensor_msgs.msg import CameraInfo, CompressedImage
        from sensor_msgs.msg import Image as ImageMsg

        p = self.params
        if not str(p["source"]).strip():
            raise UserError("camera: the source parameter is empty (see `edgedrive camera list`)")
        self.output = str(p["output"])
        if self.output not in OUTPUTS:
            raise UserError(f"output: expected one of {', '.join(OUTPUTS)}, got {self.output!r}")
        self.spec = load_camera(str(p["camera"]))
        self.frame_id = str(p["frame_id"])
        self.quality = int(p["jpeg_quality"])
        self.classes = rclpy_classes()
        qos = image_qos(str(p["image_qos"]))
        if self.output == "compressed":
            self.image_pub = self.node.create_publisher(
                CompressedImage, "image_raw/compressed", qos
            )
        else:
            self.image_pub = self.node.create_publisher(ImageMsg, "image_raw", qos)
        self.info_pub = self.node.create_publisher(CameraInfo, "camera_info", qos)
        # Nodes composed into this process take the frames from here (ros/intra.py).
        from edgedrive.ros.intra import handoff

        self.local_topic = self.node.resolve_topic_name("image_raw")
        self.local = handoff(self.node.context)
        self.local.offer(self.local_topic, self.node.get_fully_qualified_name())
        options = SourceOptions(
            width=int(p["width"]) or self.spec.width,
            height=int(p["height"]) or self.spec.height,
            fps=float(p["fps"]) or self.spec.rate_hz,
            pixel_format=str(p["pixel_format"]),
            rate=float(p["rate"]),
            loop=bool(p["loop"]),
            passthrough=self.output == "compressed",
            timeout_s=float(p["stall_timeout"]),
        )
        source = open_source(str(p["source"]), options)
        expected = (self.spec.width, self.spec.height) if p["check_size"] else None
        self.pump = CameraPump(
            source,
            self._publish,
            expected_size=expected,
            backoff=Backoff(float(p["backoff_initial"]), float(p["backoff_max"])),
            stall_s=float(p["stall_timeout"]),
            log=self._log,
        )
        # Opened here first, so that a source that cannot work at all (a missing file, no
        # GStreamer) is an error at start; a device that is not there yet is retried.
        self.pump.open_now()
        self.pump.start()

    def _log(self, level: str, message: str) -> None:
        # One call site per severity: rclpy refuses a call site whose severity changes.
        logger = self.node.get_logger()
        if level == "info":
            logger.info(message)
        elif level == "warn":
            logger.warning(message)
        else:
            logger.error(message)

    def _publish(self, frame: Frame) -> None:
        """On the pump's thread: one frame to the nodes in this process, then out over DDS
        with its camera_info (same header), when anyone subscribes: nobody pays for
        serializing a frame no one reads."""
        self.telemetry.on_input()
        img = None
        if self.local.consumers(self.local_topic):
            img = frame_image(frame, self.frame_id)
            self.local.publish(self.local_topic, img)
        if self.image_pub.get_subscription_count():
            msg = image_message(frame, self.output, self.frame_id, self.quality, self.classes, img)
            self.image_pub.publish(msg)
        if self.info_pub.get_subscription_count():
            header = m.header(frame.stamp, self.frame_id, self.classes)
            self.info_pub.publish(camera_info_message(self.spec, header))
        # Latency: capture to publish, s (the device's timestamp to now).
        self.telemetry.on_processed(max(0.0, time.time() - frame.stamp))

    def health(self) -> tuple[bool, str]:
        return self.pump.health()

    def publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, KeyValue

        from edgedrive.ros.telemetry import diagnostic_status

        ok, message = self.health()
        counters = self.pump.counters()
        snap = self.telemetry.snapshot()
        snap["dropped"] = counters.pop("dropped")
        status = diagnostic_status(self.node.get_fully_qualified_name(), snap, ok, message)
        status.values += [KeyValue(key=k, value=str(v)) for k, v in counters.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._diag.publish(msg)

    def on_stop(self) -> None:
        self.pump.stop()

    def close(self) -> None:
        self.pump.stop()
        super().close()
