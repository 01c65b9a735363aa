"""The detector's training schedule: warm-up and cosine learning rate, and a stage's stop rule."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field


def lr_at(progress: float, base_lr: float, warmup: float = 0.03) -> float:
    """Linear warm-up, then cosine decay to 2% of ``base_lr``; progress in [0, 1]."""
    if progress < warmup:
        return base_lr * (0.1 + 0.9 * progress / warmup)
    p = (progress - warmup) / (1 - warmup)
    return base_lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, p))))


@dataclass
class Limit:
    """A stage's stopping rule: ``epochs`` or ``budget_s`` of wall time, whichever comes first."""

    epochs: int | None
    budget_s: float | None
    t0: float = field(default_factory=time.perf_counter)

    def progress(self, step: int, steps_per_epoch: int) -> float:
        """Fraction of the stage done, from the time budget when set, else from the steps."""
        if self.budget_s is not None:
            return (time.perf_counter() - self.t0) / self.budget_s
        assert self.epochs is not None
        return step / (self.epochs * steps_per_epoch)
