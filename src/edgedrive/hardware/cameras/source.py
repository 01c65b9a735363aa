"""One ``source`` string picks the camera source; :func:`open_source` builds it.

======================================  ===========================================
source                                  what it is
======================================  ===========================================
``/dev/video0``, ``v4l2:0``             a V4L2 device (OpenCV's V4L2 backend)
``gst:PIPELINE`` or text with `` ! ``   a GStreamer pipeline ending in appsink
``picamera2``, ``picamera2:1``          a Raspberry Pi CSI camera (its index)
``http://...``, ``https://...``         an HTTP MJPEG stream
``rtsp://...``                          an RTSP stream (OpenCV's FFmpeg backend)
a folder                                its images, in name order
a file                                  a video file OpenCV reads
======================================  ===========================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgedrive.config import ConfigError
from edgedrive.hardware.cameras.base import FrameSource

FORMS = (
    "/dev/videoN or v4l2:N, gst:PIPELINE, picamera2[:N], http(s):// (MJPEG), rtsp://, "
    "an image folder or a video file"
)


@dataclass(frozen=True)
class SourceOptions:
    """What a source is asked for. ``width``/``height`` px and ``fps`` Hz for a device (0:
    its own; ``fps`` is also the rate of a folder whose names are not stamps); ``pixel_format``
    (V4L2): ``auto``, ``mjpeg`` or ``yuyv``; ``rate`` Hz: a recording's replay rate (0: its
    own); ``loop``: replay again from the start; ``passthrough``: keep MJPEG frames as JPEG
    bytes; ``timeout_s``: s without data before a stream counts as stalled."""

    width: int = 0
    height: int = 0
    fps: float = 0.0
    pixel_format: str = "auto"
    rate: float = 0.0
    loop: bool = False
    passthrough: bool = False
    timeout_s: float = 2.0


def source_kind(source: str) -> str:
    """``v4l2``, ``gstreamer``, ``picamera2``, ``http``, ``rtsp``, ``folder`` or ``file``;
    ConfigError naming the forms for anything else."""
    s = source.strip()
    low = s.lower()
    if low.startswith(("/dev/video", "v4l2:")):
        return "v4l2"
    if low.startswith("gst:") or " ! " in s:
        return "gstreamer"
    if low == "picamera2" or low.startswith("picamera2:"):
        return "picamera2"
    if low.startswith(("http://", "https://")):
        return "http"
    if low.startswith(("rtsp://", "rtsps://")):
        return "rtsp"
    if s and Path(s).is_dir():
        return "folder"
    if s and Path(s).is_file():
        return "file"
    raise ConfigError(f"source {source!r}: not a device, stream, folder or file (expected {FORMS})")


def _v4l2_target(source: str) -> str | int:
    rest = source.strip()
    if rest.lower().startswith("v4l2:"):
        rest = rest[5:]
    if rest.isdigit():
        return f"/dev/video{int(rest)}"
    return rest


def open_source(
    source: str,
    options: SourceOptions | None = None,
    capture_factory: Any = None,
    picamera_module: Any = None,
    **kw: Any,
) -> FrameSource:
    """The FrameSource for ``source`` (not opened yet). ``capture_factory`` replaces
    ``cv2.VideoCapture`` for V4L2 (tests), ``picamera_module`` the picamera2 module;
    ``kw`` (``clock``, ``sleep``) go to the source."""
    from edgedrive.hardware.cameras import capture, mjpeg, picamera, replay

    o = options or SourceOptions()
    kind = source_kind(source)
    s = source.strip()
    if kind == "v4l2":
        return capture.V4L2Source(
            _v4l2_target(s),
            width=o.width,
            height=o.height,
            fps=o.fps,
            pixel_format=o.pixel_format,
            passthrough=o.passthrough,
            capture_factory=capture_factory,
            **kw,
        )
    if kind == "gstreamer":
        return capture.GStreamerSource(s.removeprefix("gst:").strip(), **kw)
    if kind == "picamera2":
        index = s.partition(":")[2] or "0"
        if not index.isdigit():
            raise ConfigError(f"source {source!r}: picamera2:N takes a camera index, not {index!r}")
        return picamera.Picamera2Source(
            int(index), o.width, o.height, o.fps, module=picamera_module, **kw
        )
    if kind == "http":
        return mjpeg.HttpMjpegSource(s, timeout_s=o.timeout_s, **kw)
    if kind == "rtsp":
        return capture.RtspSource(s, **kw)
    if kind == "folder":
        return replay.ImageFolderSource(
            s, rate=o.rate, loop=o.loop, default_rate=o.fps or 30.0, **kw
        )
    return replay.VideoFileSource(s, rate=o.rate, loop=o.loop, **kw)
