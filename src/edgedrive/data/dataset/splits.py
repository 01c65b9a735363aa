"""Session-level splits: a salted SHA-256 of the session name picks train, val or test.

Splits are assigned per *session* (a recording session or episode), never per frame, so
near-duplicate or augmented frames of one session never straddle train and validation, adding
a session never moves another, and the result does not depend on Python's ``hash()`` seed.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass

from edgedrive.data.dataset.schema import DEFAULT_SALT


def session_unit(session: str, salt: str = DEFAULT_SALT) -> float:
    """A uniform number in [0, 1) from SHA-256 of ``salt`` and ``session`` (stable everywhere)."""
    digest = hashlib.sha256(f"{salt}\x00{session}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def split_for_session(
    session: str,
    val_fraction: float = 0.1,
    test_fraction: float = 0.0,
    salt: str = DEFAULT_SALT,
) -> str:
    """The split ('train', 'val' or 'test') of a whole session; depends only on its name and salt.

    About ``val_fraction`` / ``test_fraction`` of sessions (not of frames) go to val / test.
    """
    _check_fractions(val_fraction, test_fraction)
    u = session_unit(session, salt)
    if u < test_fraction:
        return "test"
    if u < test_fraction + val_fraction:
        return "val"
    return "train"


def _check_fractions(val_fraction: float, test_fraction: float) -> None:
    if not (0.0 <= val_fraction <= 1.0 and 0.0 <= test_fraction <= 1.0):
        raise ValueError(
            f"val_fraction and test_fraction must be in [0, 1] (got {val_fraction}, {test_fraction})"
        )
    if val_fraction + test_fraction > 1.0:
        raise ValueError(
            f"val_fraction + test_fraction must be <= 1 (got {val_fraction + test_fraction})"
        )


# -- one session split by time ---------------------------------------------------------------

TIME_SPLIT_GAP_S = 2.0  # s left out between the train and val parts of a session split by time
TAIL_SUFFIX = "-tail"  # the val part of a session split by time is session "<name>-tail"


@dataclass(frozen=True, slots=True)
class TimeCut:
    """Where one session is cut by time: ``[start, gap_start)`` is train, ``[gap_start,
    val_start)`` the gap left out (frames on both sides of a cut are near-duplicates), and
    ``[val_start, end]`` val. Units are the caller's: s of a clock, or frame indexes."""

    start: float
    gap_start: float
    val_start: float
    end: float

    @property
    def gap(self) -> float:
        return self.val_start - self.gap_start

    def part(self, t: float) -> str:
        """'train', 'gap' or 'val' for a frame at ``t``."""
        if t >= self.val_start:
            return "val"
        return "gap" if t >= self.gap_start else "train"


def time_cut(start: float, end: float, val_fraction: float, gap: float) -> TimeCut:
    """The rule every time split follows (``dataset build``, ``dataset import``, benchmarks):
    the last ``val_fraction`` of ``[start, end]`` is val, after a gap of ``gap`` (at most a
    quarter of the train part, so a short recording keeps some train). E.g. val_fraction 0.2
    and gap 0.05 * (end - start): the first 75 % train, 5 % left out, the last 20 % val."""
    _check_fractions(val_fraction, 0.0)
    duration = max(0.0, end - start)
    val_start = start + (1.0 - val_fraction) * duration
    g = max(0.0, min(gap, 0.25 * (1.0 - val_fraction) * duration))
    return TimeCut(start, val_start - g, val_start, end)


def time_split_parts(times: Sequence[float], val_fraction: float, gap: float) -> list[str]:
    """'train', 'gap' or 'val' for each frame of one session at ``times`` (any order), cut by
    :func:`time_cut` over their span."""
    if not times:
        return []
    cut = time_cut(min(times), max(times), val_fraction, gap)
    return [cut.part(t) for t in times]
