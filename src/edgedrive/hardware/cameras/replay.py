"""Recorded footage as a camera: a video file or a folder of images, paced, looped or not.

For dry runs on recorded footage and for tests. The rate is the footage's own (a video file's
frame rate; a folder whose file names are nanosecond stamps, ``{rostime}.png`` as ROS tools
write them, replays their intervals) or the one given (``rate`` Hz). A frame's stamp is the
time it was taken from the file, after the pacing wait: capture time, as a camera's.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.config import ConfigError
from edgedrive.hardware.cameras.base import BadFrame, Frame, FrameSource, SourceLost, jpeg_size

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
#: A file name that is a stamp in ns (1e17 ns is 1973: smaller numbers are frame counters).
_NS_NAME = re.compile(r"^\d{17,20}$")


class Pacer:
    """Waits so that frames come at the intervals asked for, on ``clock`` (s).

    Each :meth:`wait` schedules the next frame ``interval_s`` after the previous one's
    scheduled time, so a slow reader does not drift; a reader more than one interval behind
    starts a new schedule from now (``late`` counts those frames) instead of bursting to
    catch up, as a camera that drops frames would.
    """

    def __init__(self, clock: Callable[[], float], sleep: Callable[[float], Any]) -> None:
        self.clock, self.sleep = clock, sleep
        self.next_t: float | None = None
        self.late = 0

    def wait(self, interval_s: float) -> float:
        """Wait for the next frame's time; the time after the wait (s)."""
        now = self.clock()
        if self.next_t is None:
            self.next_t = now
        elif now - self.next_t > interval_s:
            self.late += 1
            self.next_t = now
        elif now < self.next_t:
            self.sleep(self.next_t - now)
            now = self.clock()
        self.next_t += interval_s
        return now

    def restart(self) -> None:
        self.next_t = None


def _check_rate(rate: float, where: str) -> float:
    rate = float(rate)
    if not (rate >= 0 and np.isfinite(rate)):
        raise ConfigError(
            f"{where}: rate must be a finite number of Hz >= 0 (0: its own), got {rate!r}"
        )
    return rate


class VideoFileSource(FrameSource):
    """A video file OpenCV can read, as bgr8 frames at its own frame rate or ``rate`` Hz."""

    kind = "video file"

    def __init__(self, path: str | Path, rate: float = 0.0, loop: bool = False, **kw: Any):
        super().__init__(**kw)
        self.path = Path(path)
        self.rate = _check_rate(rate, str(path))
        self.loop = bool(loop)
        self.cap: Any = None
        self.pacer = Pacer(self.clock, self.sleep)
        self.seq = 0
        self.interval_s = 0.0

    def open(self) -> None:
        import cv2

        if not self.path.is_file():
            raise ConfigError(f"{self.path}: no such video file")
        self.cap = cv2.VideoCapture(str(self.path))
        if not self.cap.isOpened():
            raise ConfigError(f"{self.path}: OpenCV cannot read this video file")
        own = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        rate = self.rate or own
        if not (rate > 0 and np.isfinite(rate)):
            raise ConfigError(f"{self.path}: the file gives no frame rate; give one (rate, Hz)")
        self.interval_s = 1.0 / rate
        self.pacer.sleep = self.sleep
        self.pacer.restart()
        self.seq = 0
        self.negotiated = {
            "size": f"{int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))}x"
            f"{int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))}",
            "fps": round(rate, 3),
            "rate_from": "given" if self.rate else "the file",
            "frames": int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT)),
            "loop": self.loop,
        }

    def read(self) -> Frame | None:
        import cv2

        if self.cap is None:
            raise SourceLost(f"{self.path}: not open")
        ok, img = self.cap.read()
        if not ok and self.loop and self.seq:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, img = self.cap.read()
        if not ok:
            if self.loop:
                raise SourceLost(f"{self.path}: no frame after rewinding")
            return None
        stamp = self.pacer.wait(self.interval_s)
        h, w = img.shape[:2]
        frame = Frame(stamp=stamp, width=w, height=h, encoding="bgr8", pixels=img, seq=self.seq)
        self.seq += 1
        return frame

    def close(self) -> None:
        if self.cap is not None:
            self.cap.release()
            self.cap = None


def _natural_key(path: Path) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


class ImageFolderSource(FrameSource):
    """The images of a folder in name order (numbers sorted as numbers).

    JPEG files are read as bytes (``encoding`` ``jpeg``: a node passes them on without a
    decode), other images decoded to bgr8. Rate: ``rate`` Hz; else, when every name is a
    stamp in ns, their intervals; else ``default_rate`` Hz.
    """

    kind = "image folder"

    def __init__(
        self,
        path: str | Path,
        rate: float = 0.0,
        loop: bool = False,
        default_rate: float = 30.0,
        **kw: Any,
    ):
        super().__init__(**kw)
        self.path = Path(path)
        self.rate = _check_rate(rate, str(path))
        self.default_rate = _check_rate(default_rate, f"{path} (default rate)") or 30.0
        self.loop = bool(loop)
        self.files: list[Path] = []
        self.intervals: list[float] = []
        self.pacer = Pacer(self.clock, self.sleep)
        self.index = 0
        self.seq = 0

    def open(self) -> None:
        if not self.path.is_dir():
            raise ConfigError(f"{self.path}: no such image folder")
        files = sorted(
            (p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
            key=_natural_key,
        )
        if not files:
            raise ConfigError(
                f"{self.path}: no images in this folder (expected {', '.join(IMAGE_SUFFIXES)})"
            )
        self.files = files
        stamps = [int(p.stem) for p in files if _NS_NAME.match(p.stem)]
        if self.rate:
            self.intervals, rate_from = [1.0 / self.rate] * len(files), "given"
        elif len(stamps) == len(files) > 1 and all(b > a for a, b in itertools.pairwise(stamps)):
            gaps = [(b - a) * 1e-9 for a, b in itertools.pairwise(stamps)]
            # The last frame waits the median gap before the loop starts again.
            self.intervals, rate_from = [*gaps, float(np.median(gaps))], "the file names (ns)"
        else:
            self.intervals = [1.0 / self.default_rate] * len(files)
            rate_from = "the default (names are not ns stamps)"
        self.pacer.sleep = self.sleep
        self.pacer.restart()
        self.index = self.seq = 0
        self.negotiated = {
            "frames": len(files),
            "fps": round(1.0 / float(np.median(self.intervals)), 3),
            "rate_from": rate_from,
            "loop": self.loop,
        }

    def read(self) -> Frame | None:
        import cv2

        if not self.files:
            raise SourceLost(f"{self.path}: not open")
        if self.index >= len(self.files):
            if not self.loop:
                return None
            self.index = 0
        path = self.files[self.index]
        interval = self.intervals[self.index]  # from this frame to the next
        self.index += 1
        try:
            data = path.read_bytes()
        except OSError as err:  # removed under us: the folder is the device
            raise SourceLost(f"{path}: cannot read ({err})") from None
        stamp = self.pacer.wait(interval)
        seq = self.seq
        self.seq += 1
        if path.suffix.lower() in (".jpg", ".jpeg"):
            try:
                w, h = jpeg_size(data)
            except BadFrame as err:
                raise BadFrame(err.reason, f"{path}: {err}") from None
            return Frame(stamp=stamp, width=w, height=h, encoding="jpeg", jpeg=data, seq=seq)
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise BadFrame("bad_image", f"{path}: OpenCV cannot decode this image")
        h, w = img.shape[:2]
        return Frame(stamp=stamp, width=w, height=h, encoding="bgr8", pixels=img, seq=seq)

    def close(self) -> None:
        self.files = []
