"""Excluded time ranges: frames left out of training and statistics, reversibly, with a reason.

``exclusions.jsonl`` in the dataset folder is an append-only log. An ``exclude`` line names a
session and a time range; an ``include`` line reverses an earlier exclusion by its id. Nothing
is deleted: images and index lines stay, so a range excluded by mistake comes back with one
command, and the log says who excluded what, when and why.

Times are seconds from the session's first frame (by the frames' ``provenance.stamp``), the
clock a user sees when scrolling a recording; both ends are inclusive. A range without ends
covers the whole session (which works for samples without stamps too).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, model_validator

from edgedrive.compat import UTC
from edgedrive.config import StrictModel, format_validation_error
from edgedrive.data.dataset.schema import EXCLUSIONS_FILE, DatasetError, Problem, load_json

MAX_REASON_CHARS = 500
# Stamps are differences of large floats: a frame typed as "at 0.9 s" may lie at 0.9000000001.
_TIME_SLACK_S = 1e-6


class ExclusionRecord(StrictModel):
    """One line of exclusions.jsonl. ``id`` is ``x1``, ``x2``, ... in the order written;
    an ``include`` line's ``reverses`` is the id of the exclusion it takes back."""

    id: str = Field(pattern=r"^x[0-9]{1,9}$")
    op: Literal["exclude", "include"]
    at: str  # ISO 8601, UTC
    reason: str = Field(min_length=1, max_length=MAX_REASON_CHARS)
    session: str | None = None
    from_s: float | None = Field(default=None, ge=0.0)
    to_s: float | None = Field(default=None, ge=0.0)
    reverses: str | None = None

    @model_validator(mode="after")
    def _fields_of_op(self) -> ExclusionRecord:
        if self.op == "exclude":
            if self.session is None:
                raise ValueError("an exclude line needs a session")
            if self.reverses is not None:
                raise ValueError("reverses is for include lines")
            if self.from_s is not None and self.to_s is not None and self.to_s < self.from_s:
                raise ValueError(f"to_s ({self.to_s}) is before from_s ({self.from_s})")
        elif self.reverses is None:
            raise ValueError("an include line needs reverses: the id of an exclusion")
        return self

    def describe(self) -> str:
        """``x3: session day1 12.0..20.5 s (wrong turn)``."""
        lo = "start" if self.from_s is None else f"{self.from_s:g}"
        hi = "end" if self.to_s is None else f"{self.to_s:g} s"
        span = "whole session" if self.from_s is None and self.to_s is None else f"{lo}..{hi}"
        return f"{self.id}: session {self.session} {span} ({self.reason})"

    def covers(self, session: str, t: float | None) -> bool:
        """Whether a frame of ``session`` at ``t`` s from the session start is in the range."""
        if session != self.session:
            return False
        if self.from_s is None and self.to_s is None:
            return True
        if t is None:
            return False
        lo, hi = self.from_s, self.to_s
        return (lo is None or t >= lo - _TIME_SLACK_S) and (hi is None or t <= hi + _TIME_SLACK_S)


def read_log(root: Path, problems: list[Problem] | None = None) -> list[ExclusionRecord]:
    """Every line of ``root/exclusions.jsonl`` (none when the file is absent). A bad line
    raises :class:`DatasetError` naming the file, line and field, or is appended to
    ``problems`` when that is given."""
    path = root / EXCLUSIONS_FILE
    if not path.is_file():
        return []
    out: list[ExclusionRecord] = []
    ids: set[str] = set()
    for lineno, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        try:
            data = load_json(text)
            if not isinstance(data, dict):
                raise ValueError(f"expected a JSON object, got {type(data).__name__}")
            rec = ExclusionRecord.model_validate(data)
            if rec.id in ids:
                raise ValueError(f"id {rec.id!r} appears twice")
        except ValidationError as err:
            detail = format_validation_error("", err).replace(": ", "", 1)
        except ValueError as err:  # JSON errors too
            detail = str(err)
        else:
            ids.add(rec.id)
            out.append(rec)
            continue
        if problems is None:
            raise DatasetError(f"{path}:{lineno}: {detail}")
        problems.append(Problem(str(path), "bad_exclusion", detail, lineno))
    return out


def active(records: Iterable[ExclusionRecord]) -> list[ExclusionRecord]:
    """The exclusions in force: every ``exclude`` not reversed by a later ``include``."""
    records = list(records)
    reversed_ids = {r.reverses for r in records if r.op == "include"}
    return [r for r in records if r.op == "exclude" and r.id not in reversed_ids]


def session_times(samples: Iterable) -> dict[str, float]:
    """Session -> the stamp (s) of its first frame, for sessions whose frames have stamps."""
    first: dict[str, float] = {}
    for s in samples:
        stamp = s.provenance.get("stamp")
        if isinstance(stamp, int | float):
            first[s.session] = min(first.get(s.session, float(stamp)), float(stamp))
    return first


def frame_time(sample, starts: dict[str, float]) -> float | None:
    """Seconds from the session's first frame, or None when the sample has no stamp."""
    stamp = sample.provenance.get("stamp")
    if not isinstance(stamp, int | float) or sample.session not in starts:
        return None
    return float(stamp) - starts[sample.session]


@dataclass(frozen=True, slots=True)
class Partition:
    """Samples split by the exclusions in force: ``kept``, and ``excluded`` with the id of
    the exclusion that covers each (the first one, in log order)."""

    kept: list
    excluded: list[tuple[object, str]]


def partition(samples: Sequence, exclusions: Sequence[ExclusionRecord]) -> Partition:
    """Apply ``exclusions`` (from :func:`active`) to ``samples``."""
    if not exclusions:
        return Partition(list(samples), [])
    starts = session_times(samples)
    kept, excluded = [], []
    for s in samples:
        t = frame_time(s, starts)
        hit = next((x.id for x in exclusions if x.covers(s.session, t)), None)
        if hit is None:
            kept.append(s)
        else:
            excluded.append((s, hit))
    return Partition(kept, excluded)


def _append(root: Path, rec: ExclusionRecord) -> None:
    """One line, written and synced in one call: a crash leaves the log whole or one line
    short, never half a line."""
    line = json.dumps(rec.model_dump(exclude_none=True), sort_keys=True) + "\n"
    fd = os.open(root / EXCLUSIONS_FILE, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        os.write(fd, line.encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)


def _next_id(records: Sequence[ExclusionRecord]) -> str:
    return f"x{max((int(r.id[1:]) for r in records), default=0) + 1}"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def exclude(
    root: Path,
    samples: Sequence,
    session: str,
    from_s: float | None,
    to_s: float | None,
    reason: str,
    dry_run: bool = False,
) -> tuple[ExclusionRecord, list]:
    """Exclude ``session``'s frames in [from_s, to_s] s; returns the record and the samples it
    newly covers. Raises :class:`DatasetError` for an unknown session, a range without
    frames, or ends given for a session whose frames have no stamps."""
    records = read_log(root)
    sessions = sorted({s.session for s in samples})
    if session not in sessions:
        raise DatasetError(
            f"{root}: no session {session!r}; its sessions: {', '.join(sessions) or 'none'}"
        )
    rec = ExclusionRecord(
        id=_next_id(records),
        op="exclude",
        at=_now(),
        reason=reason,
        session=session,
        from_s=from_s,
        to_s=to_s,
    )
    starts = session_times(samples)
    mine = [s for s in samples if s.session == session]
    if (from_s is not None or to_s is not None) and session not in starts:
        raise DatasetError(
            f"{root}: session {session!r} has no frame stamps (provenance.stamp), so a time "
            "range cannot be placed; exclude the whole session (no --from/--to)"
        )
    covered = [s for s in mine if rec.covers(session, frame_time(s, starts))]
    if not covered:
        times = [t for s in mine if (t := frame_time(s, starts)) is not None]
        span = f"0..{max(times):.1f} s" if times else "no stamps"
        raise DatasetError(
            f"{root}: no frame of session {session!r} lies in the range ({span} recorded)"
        )
    already = {s.id for s, _ in partition(samples, active(records)).excluded}
    fresh = [s for s in covered if s.id not in already]
    if not dry_run:
        _append(root, rec)
    return rec, fresh


def include(root: Path, exclusion_id: str, reason: str = "reversed") -> ExclusionRecord:
    """Reverse the exclusion ``exclusion_id``; raises :class:`DatasetError` when it is not an
    exclusion in force (unknown, or already reversed), listing those that are."""
    records = read_log(root)
    live = {r.id: r for r in active(records)}
    if exclusion_id not in live:
        known = ", ".join(live) or "none"
        raise DatasetError(
            f"{root}: {exclusion_id!r} is not an exclusion in force (in force: {known})"
        )
    rec = ExclusionRecord(
        id=_next_id(records), op="include", at=_now(), reason=reason, reverses=exclusion_id
    )
    _append(root, rec)
    return rec
