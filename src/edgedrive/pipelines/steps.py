"""Step timing for the pipelines: each step's wall-clock seconds under a name, and its line.

``with timer.step("train_s", "[3/6] training ..."):`` prints the line, runs the block and
records its seconds in ``timer.seconds["train_s"]``; :meth:`StepTimer.total` records the
seconds since the timer was made. The demos write ``timer.seconds`` as results.json's
``timings_s``.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class StepTimer:
    """The wall-clock seconds (``time.perf_counter``) of a pipeline's steps, by name, in the
    order they finished."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._start = time.perf_counter()

    @contextmanager
    def step(self, name: str, line: str | None = None) -> Iterator[None]:
        """Time the block under ``name`` (kept only if it finishes); print ``line`` first."""
        if line is not None:
            print(line, flush=True)
        t = time.perf_counter()
        yield
        self.seconds[name] = time.perf_counter() - t

    def total(self, name: str = "total_s") -> float:
        """Record under ``name`` and return the seconds since the timer was made."""
        self.seconds[name] = time.perf_counter() - self._start
        return self.seconds[name]
