"""Sources read through ``cv2.VideoCapture``: a V4L2 device, a GStreamer pipeline, an RTSP URL.

:class:`V4L2Source` opens ``/dev/videoN`` with OpenCV's V4L2 backend and negotiates the pixel
format (MJPEG or YUYV), the size and the rate; what the driver actually set is read back into
``negotiated`` and every difference from what was asked is in ``warnings``. MJPEG frames can be
taken as the camera's JPEG bytes (``passthrough``: OpenCV's ``CAP_PROP_CONVERT_RGB`` off), to
be published without a decode and re-encode; otherwise OpenCV converts to bgr8. A frame's
stamp is the V4L2 buffer's timestamp (the kernel's CLOCK_MONOTONIC at capture, which OpenCV
gives as ``CAP_PROP_POS_MSEC``) put on the system clock, or the read time when the driver
gives none.

The capture object is made by ``capture_factory`` (``cv2.VideoCapture`` by default), so tests
hand in a fake that behaves as a device does (formats it refuses, sizes it rounds, a disconnect).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from edgedrive.config import ConfigError
from edgedrive.hardware.cameras.base import (
    BadFrame,
    Frame,
    FrameSource,
    SourceLost,
    jpeg_size,
    wall_from_monotonic,
)

PIXEL_FORMATS = ("auto", "mjpeg", "yuyv")
_FOURCCS = {"auto": ("MJPG", "YUYV"), "mjpeg": ("MJPG",), "yuyv": ("YUYV",)}


def fourcc_code(text: str) -> int:
    """A four-character code ('MJPG') as the integer V4L2 and OpenCV use (little-endian)."""
    return sum(ord(c) << (8 * i) for i, c in enumerate(text))


def fourcc_text(code: float | int) -> str:
    """The four characters of a fourcc integer ('' for 0 or a negative 'unknown')."""
    n = int(code)
    if n <= 0:
        return ""
    return "".join(chr((n >> (8 * i)) & 0xFF) for i in range(4)).rstrip("\x00 ")


@functools.cache
def opencv_build() -> str:
    """Which OpenCV this is: its distribution and version (``opencv-python-headless 4.11``),
    or the module's version and path when no distribution owns it (a system build)."""
    import importlib.metadata as md

    import cv2

    dists = md.packages_distributions().get("cv2", [])
    if dists:
        name = dists[0]
        return f"{name} {md.version(name)} (cv2 {cv2.__version__})"
    return f"cv2 {cv2.__version__} from {cv2.__file__}"


def gstreamer_support() -> tuple[bool, str]:
    """(whether this OpenCV can open GStreamer pipelines, one line saying so and why)."""
    import cv2

    line = next(
        (
            " ".join(ln.split())
            for ln in cv2.getBuildInformation().splitlines()
            if "GStreamer:" in ln
        ),
        "GStreamer: (not listed)",
    )
    ok = line.split(":", 1)[1].strip().upper().startswith("YES")
    build = opencv_build()
    if ok:
        return True, f"{build} has GStreamer ({line})"
    return False, (
        f"{build} has no GStreamer (cv2.getBuildInformation(): '{line}'): PyPI's OpenCV wheels "
        "are built without it; use the system OpenCV (apt python3-opencv, JetPack's), in a "
        "venv made with --system-site-packages, or a /dev/video device"
    )


class _OpenCVSource(FrameSource):
    """A ``cv2.VideoCapture`` on ``target`` with backend ``api``, frames as bgr8."""

    kind = "opencv"

    def __init__(
        self,
        target: str | int,
        api: int,
        capture_factory: Callable[..., Any] | None = None,
        **kw: Any,
    ) -> None:
        super().__init__(**kw)
        self.target = target
        self.api = api
        self.factory = capture_factory
        self.cap: Any = None
        self.seq = 0
        self.warnings: list[str] = []

    def _make(self) -> Any:
        import cv2

        factory = self.factory or cv2.VideoCapture
        cap = factory(self.target, self.api)
        if not cap.isOpened():
            cap.release()
            raise SourceLost(f"{self.target}: cannot open it ({self._why_not_open()})")
        return cap

    def _why_not_open(self) -> str:
        return "not there, busy, or not a stream OpenCV can read"

    def open(self) -> None:
        import cv2

        self.cap = self._make()
        self.seq = 0
        self.negotiated = {
            "size": f"{int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))}x"
            f"{int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))}",
            "fps": round(float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0), 3),
        }

    def _grab(self) -> tuple[Any, float]:
        if self.cap is None:
            raise SourceLost(f"{self.target}: not open")
        ok, img = self.cap.read()
        t_read = self.clock()
        if not ok or img is None:
            raise SourceLost(f"{self.target}: no frame (unplugged, stalled or ended)")
        return img, t_read

    def read(self) -> Frame | None:
        img, stamp = self._grab()
        return self._frame(img, stamp)

    def _frame(self, img: Any, stamp: float) -> Frame:
        if img.ndim != 3 or img.shape[2] != 3:
            raise BadFrame("bad_shape", f"{self.target}: frame of shape {img.shape}, not (h, w, 3)")
        h, w = img.shape[:2]
        frame = Frame(stamp=stamp, width=w, height=h, encoding="bgr8", pixels=img, seq=self.seq)
        self.seq += 1
        return frame

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None


class V4L2Source(_OpenCVSource):
    """A V4L2 device (``/dev/videoN``) through OpenCV's V4L2 backend.

    ``width``/``height`` (px) and ``fps`` (Hz): what to ask for (0: the driver's current);
    ``pixel_format``: ``mjpeg``, ``yuyv`` or ``auto`` (MJPEG if the camera takes it, else
    YUYV); ``passthrough``: keep MJPEG frames as JPEG bytes (``encoding`` ``jpeg``).
    """

    kind = "v4l2"

    def __init__(
        self,
        device: str | int,
        width: int = 0,
        height: int = 0,
        fps: float = 0.0,
        pixel_format: str = "auto",
        passthrough: bool = False,
        capture_factory: Callable[..., Any] | None = None,
        **kw: Any,
    ) -> None:
        import cv2

        if pixel_format not in PIXEL_FORMATS:
            raise ConfigError(
                f"pixel_format: expected one of {', '.join(PIXEL_FORMATS)}, got {pixel_format!r}"
            )
        super().__init__(device, cv2.CAP_V4L2, capture_factory, **kw)
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.pixel_format = pixel_format
        self.passthrough = bool(passthrough)
        self.raw_jpeg = False

    def _why_not_open(self) -> str:
        return (
            "unplugged, busy in another program, or not a capture device: see `edgedrive "
            "camera list`"
        )

    def open(self) -> None:
        import cv2

        cap = self.cap = self._make()
        self.seq = 0
        self.warnings = []
        # The order OpenCV's backend wants: the format first (it restarts the stream), then the
        # size (applied once both are set), then the rate.
        chosen = next(
            (
                f
                for f in _FOURCCS[self.pixel_format]
                if cap.set(cv2.CAP_PROP_FOURCC, fourcc_code(f))
            ),
            None,
        )
        if self.width > 0 and self.height > 0:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        if self.fps > 0:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        got = fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))
        self.raw_jpeg = self.passthrough and got == "MJPG"
        cap.set(cv2.CAP_PROP_CONVERT_RGB, 0 if self.raw_jpeg else 1)
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.negotiated = {
            "device": self.target,
            "pixel_format": got or "unknown",
            "size": f"{w}x{h}",
            "fps": round(fps, 3),
            "output": "jpeg bytes" if self.raw_jpeg else "bgr8",
        }
        asked = "/".join(_FOURCCS[self.pixel_format])
        if chosen is None:
            self.warnings.append(f"the device refused {asked}; it gives {got or 'unknown'}")
        if self.width > 0 and self.height > 0 and (w, h) != (self.width, self.height):
            self.warnings.append(f"asked {self.width}x{self.height}, the device gave {w}x{h}")
        if self.fps > 0 and abs(fps - self.fps) > 0.01 * self.fps:
            self.warnings.append(f"asked {self.fps:g} fps, the device gave {fps:g}")

    def read(self) -> Frame | None:
        import cv2

        img, t_read = self._grab()
        pos_ms = float(self.cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
        stamp = wall_from_monotonic(pos_ms / 1000.0) if pos_ms > 0 else None
        if stamp is None:
            stamp = t_read
        if not self.raw_jpeg:
            return self._frame(img, stamp)
        data = img.reshape(-1).tobytes()
        w, h = jpeg_size(data)
        frame = Frame(stamp=stamp, width=w, height=h, encoding="jpeg", jpeg=data, seq=self.seq)
        self.seq += 1
        return frame


class GStreamerSource(_OpenCVSource):
    """A GStreamer pipeline ending in ``appsink`` (bgr8), where OpenCV has GStreamer."""

    kind = "gstreamer"

    def __init__(self, pipeline: str, **kw: Any) -> None:
        import cv2

        ok, why = gstreamer_support()
        if not ok:
            raise ConfigError(f"source {pipeline!r} is a GStreamer pipeline, but {why}")
        if "appsink" not in pipeline:
            raise ConfigError(
                f"source {pipeline!r}: a GStreamer pipeline must end in appsink "
                "(e.g. '... ! videoconvert ! video/x-raw,format=BGR ! appsink drop=true')"
            )
        super().__init__(pipeline, cv2.CAP_GSTREAMER, **kw)

    def _why_not_open(self) -> str:
        return "GStreamer could not start it: run it with gst-launch-1.0 to see why"


class RtspSource(_OpenCVSource):
    """An RTSP URL (an IP camera, a phone app) through OpenCV's FFmpeg backend, bgr8."""

    kind = "rtsp"

    def __init__(self, url: str, **kw: Any) -> None:
        import cv2

        super().__init__(url, cv2.CAP_FFMPEG, **kw)
