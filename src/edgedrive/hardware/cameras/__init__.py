"""Camera sources without ROS: V4L2, GStreamer, picamera2, HTTP MJPEG, RTSP, files, folders.

Every source has one interface (:class:`~edgedrive.hardware.cameras.base.FrameSource`:
``open()``, ``read() -> Frame``, ``close()``), and one ``source`` string chooses it
(:func:`~edgedrive.hardware.cameras.source.open_source`). :class:`CameraPump` runs a source on
a thread with reconnects and counters; the ``camera`` node and ``edgedrive camera test`` use it.
"""

from edgedrive.hardware.cameras.base import BadFrame, Frame, FrameSource, SourceLost, jpeg_size
from edgedrive.hardware.cameras.pump import Backoff, CameraPump
from edgedrive.hardware.cameras.source import SourceOptions, open_source, source_kind

__all__ = [
    "Backoff",
    "BadFrame",
    "CameraPump",
    "Frame",
    "FrameSource",
    "SourceLost",
    "SourceOptions",
    "jpeg_size",
    "open_source",
    "source_kind",
]
