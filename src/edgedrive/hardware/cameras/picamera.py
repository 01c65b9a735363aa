"""A Raspberry Pi CSI camera through ``picamera2`` (libcamera), where it imports.

``picamera2`` comes with Raspberry Pi OS (apt ``python3-picamera2``), not from PyPI for this
use: on the Pi, make the venv with ``--system-site-packages``. The camera is configured for
video at ``width`` x ``height`` in ``RGB888`` (which picamera2 lays out as B, G, R bytes:
OpenCV's bgr8) with the ``FrameRate`` control; what libcamera chose is read back. A frame's
stamp is the request's ``SensorTimestamp`` (ns, the kernel's monotonic clock at the start of
exposure) on the system clock, or the read time when it is missing or on another clock.

``module``: the ``picamera2`` module or a stand-in with its ``Picamera2`` class (tests).
"""

from __future__ import annotations

import contextlib
from typing import Any

from edgedrive.config import ConfigError
from edgedrive.hardware.cameras.base import Frame, FrameSource, SourceLost, wall_from_monotonic


def import_picamera2() -> Any:
    """The ``picamera2`` module; ConfigError saying how to get it when it does not import."""
    try:
        import picamera2
    except Exception as err:  # ImportError, or libcamera's own failure to load
        raise ConfigError(
            f"source picamera2: the picamera2 module does not import here ({err}); it ships "
            "with Raspberry Pi OS (sudo apt install python3-picamera2): use a venv made with "
            "--system-site-packages on the Pi"
        ) from None
    return picamera2


class Picamera2Source(FrameSource):
    """Camera ``index`` of ``picamera2`` (0: the first CSI camera), bgr8 frames."""

    kind = "picamera2"

    def __init__(
        self,
        index: int = 0,
        width: int = 0,
        height: int = 0,
        fps: float = 0.0,
        module: Any = None,
        **kw: Any,
    ) -> None:
        super().__init__(**kw)
        self.index = int(index)
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.module = module if module is not None else import_picamera2()
        self.cam: Any = None
        self.seq = 0
        self.warnings: list[str] = []

    def open(self) -> None:
        try:
            cam = self.module.Picamera2(camera_num=self.index)
        except Exception as err:  # no camera on that port, or held by another process
            raise SourceLost(f"picamera2 camera {self.index}: cannot open it ({err})") from None
        try:
            main: dict[str, Any] = {"format": "RGB888"}
            if self.width > 0 and self.height > 0:
                main["size"] = (self.width, self.height)
            controls = {"FrameRate": self.fps} if self.fps > 0 else {}
            config = cam.create_video_configuration(main=main, controls=controls)
            cam.configure(config)
            cam.start()
        except Exception as err:
            cam.close()
            raise SourceLost(f"picamera2 camera {self.index}: cannot start it ({err})") from None
        self.cam = cam
        self.seq = 0
        got = cam.camera_configuration()
        size = tuple(got["main"]["size"])
        fps = float(got.get("controls", {}).get("FrameRate", self.fps) or 0.0)
        self.negotiated = {
            "camera": self.index,
            "pixel_format": got["main"]["format"],
            "size": f"{size[0]}x{size[1]}",
            "fps": round(fps, 3),
        }
        self.warnings = []
        if "size" in main and size != main["size"]:
            self.warnings.append(
                f"asked {self.width}x{self.height}, libcamera gave {size[0]}x{size[1]}"
            )

    def read(self) -> Frame | None:
        if self.cam is None:
            raise SourceLost(f"picamera2 camera {self.index}: not open")
        try:
            request = self.cam.capture_request()
        except Exception as err:  # the camera went away, or libcamera timed out
            raise SourceLost(f"picamera2 camera {self.index}: no frame ({err})") from None
        try:
            pixels = request.make_array("main")
            meta = request.get_metadata()
        finally:
            request.release()  # the buffer goes back to libcamera either way
        t_read = self.clock()
        ts_ns = meta.get("SensorTimestamp")
        stamp = wall_from_monotonic(ts_ns * 1e-9) if ts_ns else None
        h, w = pixels.shape[:2]
        frame = Frame(
            stamp=t_read if stamp is None else stamp,
            width=w,
            height=h,
            encoding="bgr8",
            pixels=pixels[:, :, :3],
            seq=self.seq,
        )
        self.seq += 1
        return frame

    def close(self) -> None:
        if self.cam is not None:
            for call in (self.cam.stop, self.cam.close):
                with contextlib.suppress(Exception):  # already gone: nothing left to release
                    call()
            self.cam = None
