"""The splits of an import: by session name, or one session cut by time when all are in one.

An import of one recording (one Donkey tub, one JetRacer folder) is one session, and a
session's split comes from its name's hash, so every frame lands in train or every frame in
val. As ``dataset build`` does for bags, when no session falls in val (or every one does,
leaving train empty) the longest session
(most frames) is cut by time with :func:`edgedrive.data.dataset.time_cut`: its last
``val_fraction`` becomes session ``<name>-tail`` in val, after a gap left out and counted
(``excluded val_gap``). Frames are ordered by their stamp when every frame of the session has
one (the gap is :data:`~edgedrive.data.dataset.TIME_SPLIT_GAP_S` seconds), else by their index
in the source (Donkey's ``_index``, a tub v1 record number, the pickle's entry), the gap then
being :data:`GAP_FRAMES` frames; a session with neither (YOLO images) is not cut.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace

from edgedrive.data.dataset import (
    TAIL_SUFFIX,
    TIME_SPLIT_GAP_S,
    split_for_session,
    time_cut,
)
from edgedrive.data.importers.common import ImportReport, Item

DRIVE_LOOP_HZ = 20.0  # DonkeyCar's default drive loop: a frame index is 1/20 s
GAP_FRAMES = int(TIME_SPLIT_GAP_S * DRIVE_LOOP_HZ)  # the gap when frames have only an order


@dataclass(frozen=True, slots=True)
class ImportSplit:
    """The items to write (gap frames removed, the tail renamed) and the split overrides."""

    items: list[Item]
    overrides: dict[str, str]


def _order_keys(items: list[Item]) -> tuple[list[float] | None, str]:
    """Each item's place in time and its unit ('s' or 'frames'), or (None, why not)."""
    stamps = [it.provenance.get("stamp") for it in items]
    if all(isinstance(t, int | float) for t in stamps):
        return [float(t) for t in stamps], "s"
    indexes = [it.provenance.get("index") for it in items]
    if all(isinstance(i, int) and not isinstance(i, bool) for i in indexes):
        return [float(i) for i in indexes], "frames"
    return None, "its frames have neither a time stamp nor an index"


def split_import(
    items: list[Item],
    report: ImportReport,
    *,
    val_fraction: float,
    test_fraction: float,
    salt: str,
    overrides: dict[str, str],
    gap_s: float = TIME_SPLIT_GAP_S,
) -> ImportSplit:
    """Decide the splits of a whole import; a time split is noted in ``report`` and its gap
    counted as ``excluded val_gap``."""
    out = dict(overrides)
    counts = Counter(it.session for it in items)
    if not counts or val_fraction <= 0 or "val" in out.values():
        return ImportSplit(items, out)
    splits = {
        s: out.get(s) or split_for_session(s, val_fraction, test_fraction, salt) for s in counts
    }
    if "val" in splits.values() and "train" in splits.values():
        return ImportSplit(items, out)
    # Every session in one split: one recording lands wholly in train or wholly in val.
    fell = "no session fell in val" if "val" not in splits.values() else "every session fell in val"
    longest = max(counts, key=lambda s: (counts[s], s))
    tail = longest + TAIL_SUFFIX
    if longest in out:
        return ImportSplit(items, out)  # placed by the user
    if tail in counts:
        report.notes.append(
            f"{fell}, and {longest} is not split by time: a session is named {tail} already"
        )
        return ImportSplit(items, out)
    mine = [it for it in items if it.session == longest]
    keys, unit = _order_keys(mine)
    n = len(counts)
    if keys is None:
        report.notes.append(
            f"{fell} ({n} session{'s' if n > 1 else ''}); {longest} is not split by time: {unit}"
        )
        return ImportSplit(items, out)
    gap = gap_s if unit == "s" else gap_s * DRIVE_LOOP_HZ
    cut = time_cut(min(keys), max(keys), val_fraction, gap)
    part_of: dict[int, str] = {id(it): cut.part(k) for it, k in zip(mine, keys, strict=True)}
    parts = Counter(part_of.values())
    if not parts["train"] or not parts["val"]:
        report.notes.append(
            f"{fell}, and {longest} ({len(mine)} frames) is too short to split by time: it "
            "stays in one split"
        )
        return ImportSplit(items, out)
    kept: list[Item] = []
    for it in items:
        part = part_of.get(id(it))
        if part == "gap":
            report.excluded["val_gap"] += 1
            continue
        kept.append(replace(it, session=tail) if part == "val" else it)
    out[longest], out[tail] = "train", "val"
    order = "time stamps" if unit == "s" else "index (no time stamps; 20 Hz assumed for the gap)"
    span = cut.end - cut.start
    report.notes.append(
        f"{fell} ({n} session{'s' if n > 1 else ''}, val sessions are picked by name at "
        f"--val-fraction {val_fraction:g}), so {longest} is split by time "
        f"(ordered by {order}): its last {val_fraction:.0%} ({parts['val']} frames, from "
        f"{cut.val_start - cut.start:.1f} of {span:.1f} {unit}) is val session {tail}, after a "
        f"gap of {cut.gap:.1f} {unit} ({parts['gap']} frames) left out; {parts['train']} frames "
        "train. Both parts are one recording, so this val flatters the model: import a second "
        "session for val"
    )
    return ImportSplit(kept, out)
