"""Safety-driver interventions and NVIDIA's autonomy score, for closed-loop pilot evaluation.

A pilot drives; a safety driver (here the simulator's expert) takes over when the car strays
beyond ``take_over_m`` from the line, or when it makes no progress for ``stall_s`` (a stopped
pilot, e.g. one whose output was NaN, is taken over as a person would). The expert hands back
once the car has stayed within ``hand_back_m`` of the line for ``hand_back_s``. Each take-over
is one intervention.

NVIDIA's autonomy score (Bojarski et al., "End to End Learning for Self-Driving Cars", 2016)
charges every intervention ``penalty_s`` = 6 s of human driving:
``autonomy = (1 - interventions * 6 s / elapsed s) * 100``. It is not clipped: a pilot that
needs a take-over more often than every 6 s scores below zero.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from edgedrive.compat import StrEnum


def autonomy_score(interventions: int, elapsed_s: float, penalty_s: float = 6.0) -> float:
    """NVIDIA's autonomy in percent: ``(1 - interventions * penalty_s / elapsed_s) * 100``."""
    if elapsed_s <= 0:
        raise ValueError(f"elapsed_s must be > 0 (got {elapsed_s})")
    return (1.0 - interventions * penalty_s / elapsed_s) * 100.0


@dataclass(frozen=True)
class InterventionRule:
    """When the expert takes over and hands back. Lengths in m, times in s.

    ``hand_back_m`` must be below ``take_over_m`` so that a car hovering at the threshold is
    not handed back and forth every frame.
    """

    take_over_m: float = 0.15
    hand_back_m: float = 0.05
    hand_back_s: float = 1.0
    stall_s: float = 3.0
    min_progress_m: float = 0.01  # progress below this within stall_s is a stall
    penalty_s: float = 6.0

    def __post_init__(self) -> None:
        for name in ("take_over_m", "hand_back_m", "hand_back_s", "stall_s", "penalty_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"InterventionRule.{name} must be a number > 0 (got {v})")
        if self.hand_back_m >= self.take_over_m:
            raise ValueError(
                f"InterventionRule.hand_back_m ({self.hand_back_m} m) must be below "
                f"take_over_m ({self.take_over_m} m)"
            )

    def to_dict(self) -> dict:
        return asdict(self)


class Driver(StrEnum):
    """Who drives this frame."""

    PILOT = "pilot"
    EXPERT = "expert"


@dataclass
class Takeover:
    """One intervention: when (s), where (m, world frame), why ("off_track" or "stall")."""

    stamp: float
    x: float
    y: float
    reason: str
    cross_track_m: float


class InterventionMonitor:
    """The take-over state machine, one :meth:`update` per frame, before the command is sent.

    It reads only the ground truth (cross-track error, progress along the line, time), so it
    is the same for any pilot.
    """

    def __init__(self, rule: InterventionRule | None = None) -> None:
        self.rule = rule or InterventionRule()
        self.driver = Driver.PILOT
        self.takeovers: list[Takeover] = []
        self._within_since: float | None = None
        self._best_progress = -math.inf
        self._best_t = 0.0

    def reset(self, stamp: float, progress_m: float) -> None:
        """Start an episode with the pilot driving."""
        self.driver = Driver.PILOT
        self._within_since = None
        self._best_progress, self._best_t = progress_m, stamp

    def update(self, stamp: float, cross_track_m: float, progress_m: float, x: float, y: float):
        """Who drives the coming frame, given the state at ``stamp`` (s)."""
        rule = self.rule
        if progress_m > self._best_progress + rule.min_progress_m:
            self._best_progress, self._best_t = progress_m, stamp
        off = abs(cross_track_m)
        if self.driver is Driver.PILOT:
            reason = None
            if off > rule.take_over_m:
                reason = "off_track"
            elif stamp - self._best_t > rule.stall_s:
                reason = "stall"
            if reason is not None:
                self.driver = Driver.EXPERT
                self._within_since = None
                self.takeovers.append(Takeover(stamp, x, y, reason, cross_track_m))
        else:
            if off <= rule.hand_back_m:
                if self._within_since is None:
                    self._within_since = stamp
                if stamp - self._within_since >= rule.hand_back_s - 1e-9:  # float clock
                    self.driver = Driver.PILOT
                    # The pilot gets a fresh stall window from the hand-back on.
                    self._best_progress, self._best_t = progress_m, stamp
            else:
                self._within_since = None
        return self.driver
