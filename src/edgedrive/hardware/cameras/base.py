"""The camera source interface: ``open()``, ``read() -> Frame``, ``close()``.

A :class:`Frame` carries its capture time (``stamp``, s on the system clock, the clock ROS
header stamps use), its size (px) and either decoded pixels or, for an MJPEG camera or a
folder of JPEG files, the JPEG bytes as the device gave them, so that a node can publish
them as a CompressedImage without a decode and re-encode. Anything that can give frames
this way (a device, a stream, a recording, later the simulator's camera) is a
:class:`FrameSource`.

Errors: :class:`SourceLost` is a fault of a running source (unplugged, a stream that
stalled or ended, a device that cannot be opened now): the caller retries. :class:`BadFrame`
is one frame that cannot be used (undecodable JPEG bytes): counted, and the next one read.
A source that cannot work at all (a GStreamer pipeline without GStreamer, an empty folder)
raises :class:`~edgedrive.config.ConfigError` from its constructor or ``open()``.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


class SourceLost(RuntimeError):
    """The source stopped giving frames (unplugged, stalled, ended): close it and retry."""


class BadFrame(ValueError):
    """One frame that cannot be used; ``reason`` names it for the counters."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Frame:
    """One captured frame.

    ``stamp``: capture time, s on the system clock (``time.time()``'s), taken from the device's
    own timestamp where it gives one, else when the frame's last byte was read.
    ``encoding``: ``bgr8``, ``rgb8`` or ``mono8`` with ``pixels`` (h, w[, c]) uint8; or
    ``jpeg`` with ``jpeg`` bytes and no pixels (decode with :meth:`bgr`). ``seq``: frames
    read since the source was opened (0 first).
    """

    stamp: float
    width: int
    height: int
    encoding: str
    pixels: np.ndarray | None = None
    jpeg: bytes | None = None
    seq: int = 0

    def bgr(self) -> np.ndarray:
        """The frame as bgr8 pixels (h, w, 3), decoding JPEG bytes; BadFrame if they do not."""
        import cv2

        if self.pixels is None:
            buf = np.frombuffer(self.jpeg or b"", np.uint8)
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
            if img is None:
                raise BadFrame("bad_jpeg", f"frame {self.seq}: OpenCV cannot decode its JPEG")
            return img
        if self.encoding == "bgr8":
            return self.pixels
        code = {"rgb8": cv2.COLOR_RGB2BGR, "mono8": cv2.COLOR_GRAY2BGR}[self.encoding]
        return cv2.cvtColor(self.pixels, code)


class FrameSource:
    """Base of the camera sources. Subclasses set ``kind`` and implement the three calls.

    ``negotiated``: what the device actually gave after ``open()`` (size, rate, pixel
    format), for the log and ``camera test``; ``description``: one line of it. ``clock``
    (s, the system clock) and ``sleep`` are what a paced source waits with: a caller that
    must stop promptly sets ``sleep`` to its stop event's ``wait``.
    """

    kind = "source"

    def __init__(
        self,
        clock: Callable[[], float] = time.time,
        sleep: Callable[[float], Any] = time.sleep,
    ) -> None:
        self.negotiated: dict[str, Any] = {}
        self.clock = clock
        self.sleep = sleep

    def open(self) -> None:
        """Connect to the device or file; SourceLost when it is not there now."""
        raise NotImplementedError

    def read(self) -> Frame | None:
        """The next frame (blocking until it is captured); None at the end of a replay that
        does not loop; SourceLost when the source stopped, BadFrame for one bad frame."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the device; safe to call twice or after a failed ``open()``."""

    @property
    def description(self) -> str:
        parts = [f"{k} {v}" for k, v in self.negotiated.items()]
        return f"{self.kind}: " + (", ".join(parts) if parts else "not open")

    def __enter__(self) -> FrameSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wall_from_monotonic(t_mono: float, max_age_s: float = 2.0) -> float | None:
    """A CLOCK_MONOTONIC time (s; V4L2 buffer timestamps, libcamera's SensorTimestamp) on the
    system clock, or None when it is not a recent monotonic time (a driver that stamps on
    another clock, or none): the caller then stamps with the read time."""
    now_mono = time.monotonic()
    age = now_mono - t_mono
    if not 0.0 <= age <= max_age_s:
        return None
    return time.time() - age


# JPEG start-of-frame markers (baseline, extended, progressive, lossless...): they carry the
# size. 0xC4 (DHT), 0xC8 (JPG) and 0xCC (DAC) share the range but are not frames.
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) px of a JPEG from its start-of-frame header, without decoding it;
    BadFrame when the bytes are not a JPEG or end before the header."""
    n = len(data)
    if n < 4 or data[0] != 0xFF or data[1] != 0xD8:
        raise BadFrame("bad_jpeg", f"not a JPEG ({n} bytes, no start-of-image marker)")
    i = 2
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise BadFrame("bad_jpeg", f"JPEG header broken at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length field
            i += 2
            continue
        (length,) = struct.unpack_from(">H", data, i + 2)
        if marker in _SOF:
            if i + 9 > n:
                break
            height, width = struct.unpack_from(">HH", data, i + 5)
            return width, height
        if marker == 0xDA:  # start of scan before any frame header
            break
        i += 2 + length
    raise BadFrame("bad_jpeg", f"JPEG of {n} bytes has no frame header (size unknown)")
