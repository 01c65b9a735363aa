"""The detector's training schedule: warm-up and cosine learning rate, and a stage's stop rule."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field


def now() -> float:
    """The training clock (s, monotonic); one place, so a test can run it fast or slow."""
    return time.perf_counter()


def lr_at(progress: float, base_lr: float, warmup: float = 0.03) -> float:
    """Linear warm-up, then cosine decay to 2% of ``base_lr``; progress in [0, 1]."""
    if progress < warmup:
        return base_lr * (0.1 + 0.9 * progress / warmup)
    p = (progress - warmup) / (1 - warmup)
    return base_lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, p))))


@dataclass
class Limit:
    """A stage's stopping rule: ``steps``, ``epochs`` or ``budget_s`` of wall time, whichever
    comes first, and the learning-rate schedule follows the nearest of them.

    ``steps`` and ``epochs`` give the same model for the same seed however busy the machine
    is; ``budget_s`` does not. ``deadline`` (a time on :func:`now`'s clock, s) is a safety cap
    only: the schedule never follows it, and a stage stopped by it says so (:attr:`capped`),
    since its model is then not the one its steps would have given.
    """

    epochs: int | None
    budget_s: float | None
    t0: float = field(default_factory=lambda: now())  # looked up at each call, as progress does
    steps: int | None = None
    deadline: float | None = None
    #: Set once the stage stopped at ``deadline`` (before its steps, epochs or budget).
    capped: bool = False

    def progress(self, step: int, steps_per_epoch: int) -> float:
        """Fraction of the stage done: the largest of the time budget's, the epochs' and the
        steps' fractions (those that are set)."""
        done = []
        if self.budget_s is not None:
            done.append((now() - self.t0) / self.budget_s)
        if self.epochs is not None:
            done.append(step / (self.epochs * steps_per_epoch))
        if self.steps is not None:
            done.append(step / self.steps)
        assert done, "a Limit needs steps, epochs or budget_s"
        return max(done)

    def past_deadline(self) -> bool:
        """Whether the safety cap has passed (never, without one)."""
        return self.deadline is not None and now() >= self.deadline
