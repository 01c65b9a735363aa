"""A node's counters (frames in, processed, dropped by reason, latency), published as /diagnostics.

:class:`Telemetry` is ROS-free; :func:`diagnostic_status` turns a snapshot into a
``diagnostic_msgs/DiagnosticStatus`` that Foxglove and ``rqt_runtime_monitor`` show.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Telemetry:
    """Counts since start, and rate and latency over the last ``window`` processed inputs."""

    window: int = 300
    received: int = 0
    processed: int = 0
    dropped: Counter = field(default_factory=Counter)
    #: inputs the middleware reported lost before they reached the node (never ``received``)
    lost: int = 0
    _stamps: deque = field(default_factory=deque, repr=False)
    _latency_ms: deque = field(default_factory=deque, repr=False)

    def on_input(self) -> None:
        self.received += 1

    def on_processed(self, latency_s: float, now: float | None = None) -> None:
        """One input handled; ``latency_s``: from its arrival (or stamp) to the output, s."""
        self.processed += 1
        self._stamps.append(time.monotonic() if now is None else now)
        self._latency_ms.append(1000.0 * latency_s)
        while len(self._stamps) > self.window:
            self._stamps.popleft()
            self._latency_ms.popleft()

    def on_drop(self, reason: str) -> None:
        """An input not used, by reason (``bad_encoding``, ``nan_in_scan``, ...): never silent."""
        self.dropped[reason] += 1

    def on_lost(self, n: int) -> None:
        """``n`` inputs lost on the way (:mod:`edgedrive.ros.lost_frames`)."""
        self.lost += n

    def snapshot(self) -> dict[str, Any]:
        """Counters, rate (Hz) and latency (ms, mean and p95) over the window."""
        rate = 0.0
        if len(self._stamps) >= 2 and self._stamps[-1] > self._stamps[0]:
            rate = (len(self._stamps) - 1) / (self._stamps[-1] - self._stamps[0])
        lat = np.asarray(self._latency_ms, dtype=float)
        return {
            "received": self.received,
            "processed": self.processed,
            "dropped": dict(self.dropped),
            "lost_in_transport": self.lost,
            "rate_hz": rate,
            "latency_ms_mean": float(lat.mean()) if lat.size else None,
            "latency_ms_p95": float(np.percentile(lat, 95)) if lat.size else None,
        }


def diagnostic_status(
    name: str, snap: dict[str, Any], level_ok: bool = True, message: str = ""
) -> Any:
    """A ``DiagnosticStatus`` of a telemetry snapshot (OK, or WARN when ``level_ok`` is false)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    values = [
        KeyValue(key=k, value=f"{v:.3f}" if isinstance(v, float) else str(v))
        for k, v in snap.items()
        if k != "dropped"
    ]
    values += [
        KeyValue(key=f"dropped.{k}", value=str(v)) for k, v in sorted(snap["dropped"].items())
    ]
    level = DiagnosticStatus.OK if level_ok else DiagnosticStatus.WARN
    return DiagnosticStatus(
        level=level, name=name, message=message, hardware_id="edgedrive", values=values
    )
