"""Runs a camera source on its own thread: frames out, faults counted, reconnects with backoff.

:class:`CameraPump` reads frames as fast as the source gives them (a device paces itself; a
recording is paced by its source) and hands each to ``on_frame`` on the reading thread, so a
frame's stamp stays its capture time whatever the consumer does. A frame whose size is not
``expected_size`` is counted (``wrong_size``) and not handed on; a bad frame is counted by its
reason. A fault (:class:`SourceLost`: unplugged, stalled, ended; or any other exception from
the source or ``on_frame``) closes the source, waits (``Backoff``: doubling from ``initial_s``
to ``max_s``, back to ``initial_s`` after the next good frame) and opens it again, until
:meth:`stop`; nothing a source does ends the pump's thread but the end of a recording
that does not loop. :meth:`health` says what is wrong for a node's /diagnostics; times are
``clock`` s (monotonic).
"""

from __future__ import annotations

import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from edgedrive.config import ConfigError
from edgedrive.hardware.cameras.base import BadFrame, Frame, FrameSource, SourceLost

Log = Callable[[str, str], None]  # (level: info|warn|error, message)


@dataclass(frozen=True)
class Backoff:
    """Waits between reconnects, s: ``initial_s``, times ``factor`` after each failure, at
    most ``max_s``."""

    initial_s: float = 0.5
    max_s: float = 10.0
    factor: float = 2.0

    def __post_init__(self) -> None:
        if not (0 < self.initial_s <= self.max_s) or self.factor < 1:
            raise ConfigError(
                f"backoff: expected 0 < initial ({self.initial_s}) <= max ({self.max_s}) and "
                f"factor ({self.factor}) >= 1"
            )

    def delay(self, failures: int) -> float:
        """The wait after ``failures`` (>= 1) failures in a row."""
        return min(self.max_s, self.initial_s * self.factor ** max(0, failures - 1))


def _print_log(level: str, message: str) -> None:
    print(f"[camera {level}] {message}", flush=True)


class CameraPump:
    """See the module docstring. ``stall_s``: s without a frame while streaming before
    :meth:`health` reports a stall (the source's own timeout then ends the read)."""

    def __init__(
        self,
        source: FrameSource,
        on_frame: Callable[[Frame], None],
        expected_size: tuple[int, int] | None = None,
        backoff: Backoff | None = None,
        stall_s: float = 2.0,
        log: Log = _print_log,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.source = source
        self.on_frame = on_frame
        self.expected_size = expected_size
        self.backoff = backoff or Backoff()
        self.stall_s = float(stall_s)
        self._log = log
        self.clock = clock
        self._stop = threading.Event()
        source.sleep = self._stop.wait  # a paced replay wakes at once on stop()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.state = "starting"  # starting | streaming | lost | ended | stopped
        self.is_open = False
        self.frames = 0  # handed to on_frame
        self.dropped: Counter[str] = Counter()  # wrong_size, bad_jpeg, ...
        self.faults = 0  # SourceLost and errors
        self.reconnects = 0  # successful opens after the first
        self.opens = 0
        self.failures_in_row = 0
        self.delays: list[float] = []  # every backoff wait, s
        self.last_error = ""
        self.last_frame_t: float | None = None  # clock s
        self.last_stamp: float | None = None  # the last frame's stamp (system clock s)
        self.wrong_size_seen: tuple[int, int] | None = None
        self._next_size_log = 0.0

    def log(self, level: str, message: str) -> None:
        """Through the caller's logger; a logger that fails never ends the camera."""
        try:
            self._log(level, message)
        except Exception as err:
            _print_log(level, f"{message} (the logger failed: {err!r})")

    # --- control ---------------------------------------------------------------------------

    def open_now(self) -> bool:
        """Open the source on the caller's thread: True when open, False after a fault (which
        :meth:`start`'s thread retries). A ConfigError (the source cannot work) goes up."""
        try:
            self.source.open()
        except SourceLost as err:
            self._fault(str(err))
            return False
        self._opened()
        return True

    def start(self) -> None:
        """Read on a daemon thread until :meth:`stop`."""
        self._thread = threading.Thread(target=self.run, name="camera-pump", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop reading, close the source; waits up to ``timeout_s`` for the thread."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._close()
        self.state = "stopped"

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    # --- the loop ----------------------------------------------------------------------------

    def run(self) -> None:
        """The reading loop (the thread's target; tests may call it directly)."""
        while not self._stop.is_set():
            if not self.is_open:
                if self.failures_in_row and not self._wait_backoff():
                    break
                if not self._try_open():
                    continue
            try:
                frame = self.source.read()
            except BadFrame as err:
                self.dropped[err.reason] += 1
                self.log("warn", f"frame dropped ({err.reason}): {err}")
                continue
            except SourceLost as err:
                self._lost(str(err))
                continue
            except Exception as err:  # a bug in a source: reported, then the same as a fault
                self._lost(f"{type(err).__name__}: {err}", tb=traceback.format_exc())
                continue
            if frame is None:
                self.state = "ended"
                self.log(
                    "info",
                    f"{self.source.kind}: the recording ended after {self.frames} "
                    "frames (loop is off)",
                )
                break
            self._deliver(frame)
        self._close()

    def _wait_backoff(self) -> bool:
        delay = self.backoff.delay(self.failures_in_row)
        self.delays.append(delay)
        return not self._stop.wait(delay)

    def _try_open(self) -> bool:
        try:
            self.source.open()
        except SourceLost as err:
            self._fault(str(err))
            return False
        except ConfigError as err:  # it worked before: a file removed under us, say
            self._fault(f"cannot open: {err}")
            return False
        except Exception as err:
            self._fault(f"{type(err).__name__}: {err}", tb=traceback.format_exc())
            return False
        self._opened()
        return True

    def _opened(self) -> None:
        self.is_open = True
        self.opens += 1
        if self.opens > 1:
            self.reconnects += 1
        self.state = "streaming"
        self.last_frame_t = self.clock()  # a fresh stream gets stall_s for its first frame
        self.log("info", f"opened {self.source.description}")
        for warning in getattr(self.source, "warnings", []):
            self.log("warn", f"{self.source.kind}: {warning}")

    def _deliver(self, frame: Frame) -> None:
        now = self.clock()
        size = (frame.width, frame.height)
        if self.expected_size is not None and size != self.expected_size:
            with self._lock:
                self.dropped["wrong_size"] += 1
                self.wrong_size_seen = size
            if now >= self._next_size_log:  # the first, then one line every 10 s
                self._next_size_log = now + 10.0
                ew, eh = self.expected_size
                self.log(
                    "warn",
                    f"frame of {size[0]}x{size[1]} px dropped (wrong_size): the "
                    f"camera profile expects {ew}x{eh} "
                    f"({self.dropped['wrong_size']} so far)",
                )
            self.last_frame_t = now
            return
        try:
            self.on_frame(frame)
        except Exception as err:  # a publishing bug must not end the camera
            self.dropped["publish_error"] += 1
            self.log("error", f"publishing a frame failed: {err!r}\n{traceback.format_exc()}")
            return
        with self._lock:
            self.frames += 1
            self.last_frame_t = now
            self.last_stamp = frame.stamp
        if self.failures_in_row:
            self.failures_in_row = 0
        if self.state != "streaming":
            self.state = "streaming"

    def _lost(self, message: str, tb: str = "") -> None:
        self._close()
        self._fault(message, tb)

    def _fault(self, message: str, tb: str = "") -> None:
        self.faults += 1
        self.failures_in_row += 1
        self.state = "lost"
        self.last_error = message
        delay = self.backoff.delay(self.failures_in_row)
        self.log("warn", f"{message}; retrying in {delay:g} s" + (f"\n{tb}" if tb else ""))

    def _close(self) -> None:
        if self.is_open:
            self.is_open = False
        try:
            self.source.close()
        except Exception as err:  # closing a device that is gone
            self.log("warn", f"closing {self.source.kind}: {err!r}")

    # --- reporting ---------------------------------------------------------------------------

    def health(self) -> tuple[bool, str]:
        """(ok, message) for /diagnostics: not ok while lost, stalled, ended or dropping every
        frame for its size."""
        now = self.clock()
        size = ""
        if self.dropped["wrong_size"] and self.expected_size is not None:
            seen = self.wrong_size_seen or (0, 0)
            size = (
                f"; {self.dropped['wrong_size']} frames of {seen[0]}x{seen[1]} px dropped "
                f"(expected {self.expected_size[0]}x{self.expected_size[1]})"
            )
        if self.state == "lost":
            return False, (
                f"camera lost: {self.last_error} (fault {self.faults}, retrying with backoff)"
            ) + size
        if self.state == "ended":
            return False, f"the recording ended after {self.frames} frames" + size
        if self.state == "starting":
            return False, "camera starting" + size
        if self.state == "stopped":
            return False, "camera stopped"
        age = None if self.last_frame_t is None else now - self.last_frame_t
        if age is not None and age > self.stall_s:
            return False, f"camera stalled: no frame for {age:.1f} s" + size
        if size:
            return False, size.removeprefix("; ")
        return True, f"{self.reconnects} reconnects" if self.reconnects else ""

    def counters(self) -> dict[str, Any]:
        """Counters for the diagnostics' key-values and ``camera test``."""
        with self._lock:
            return {
                "state": self.state,
                "frames": self.frames,
                "faults": self.faults,
                "reconnects": self.reconnects,
                "dropped": dict(self.dropped),
                "source": self.source.description,
            }
