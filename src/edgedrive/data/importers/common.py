"""What every importer shares: the report, the items an importer yields, and writing them.

Every importer is two layers: an ``iter_*`` generator yielding :class:`Item` (a verified image
and its label) or :class:`~edgedrive.data.dataset.Problem` (a skip with its reason), used by both
the importer and ``inspect.validate``; and an ``import_*`` function writing items through a
:class:`~edgedrive.data.dataset.DatasetWriter` (:func:`_drain`) and returning an
:class:`ImportReport`. Nothing is dropped silently: every skip is counted by reason with its
file, and ``strict=True`` raises on the first one.
"""

from __future__ import annotations

import os
import re
import reprlib
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edgedrive.data.dataset import (
    IMAGE_EXTENSIONS,
    DatasetWriter,
    DuplicateIdError,
    LabelError,
    Problem,
    safe_path,
)
from edgedrive.errors import UserError


class EmptyImportError(UserError):
    """An import found nothing usable; the message says why, what to try, and the report."""

    def __init__(self, report: ImportReport) -> None:
        why = ", ".join(
            f"{n} {_REASON_TEXT.get(r, 'skipped')} ({r})" for r, n in report.skipped.most_common()
        )
        hints = [f"try: {_HINTS[r]}" for r in report.skipped if r in _HINTS]
        super().__init__(
            "nothing usable to import; no dataset written\n"
            f"0 samples: {why or 'no files were found'}\n"
            + "".join(h + "\n" for h in hints)
            + report.summary(max_files=10)
        )
        self.report = report


# What a skip reason means, said of the files it counts, and what to try when it is all there is.
_REASON_TEXT = {
    "missing_label": "images had no label file",
    "missing_image": "labels had no image",
    "no_images": "folders had no images",
    "wrong_size": "images were not the 960x224 crop",
    "bad_name": "file names were not xy_<x>_<y>_<uuid>",
    "bad_label_line": "label files did not parse",
    "unknown_class": "labels named a class id the class list does not have",
}
_HINTS = {
    "missing_label": "YOLO labels are read from labels/ next to images/ (train/labels/a.txt for "
    "train/images/a.jpg) or from a .txt beside each image: give the folder that holds "
    "data.yaml (or images/ and labels/), or --missing-label empty to import unlabelled images "
    "as negatives",
    "no_images": "give the folder that holds the images (or, for YOLO, the data.yaml)",
    "wrong_size": "--rescale resizes other sizes to the 960x224 crop",
    "bad_name": "xy folders name each image xy_<x>_<y>_<uuid>.jpg",
}


class ImportSkipError(UserError):
    """Raised by an importer with ``strict=True`` instead of skipping a sample."""

    def __init__(self, problem: Problem) -> None:
        super().__init__(f"strict import: {problem}")
        self.problem = problem


@dataclass(slots=True)
class ImportReport:
    """What an import did: samples written, skips by reason (with every offending file) and
    intentional exclusions (e.g. Donkey's deleted records), per session."""

    source: str
    fmt: str
    imported: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    excluded: Counter[str] = field(default_factory=Counter)
    problems: list[Problem] = field(default_factory=list)
    sessions: Counter[str] = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)  # decisions the user should know about
    splits: dict[str, int] = field(default_factory=dict)  # samples per split, once written
    polygons: int = 0  # polygon label lines turned into their bounding boxes
    dropped_boxes: Counter[str] = field(default_factory=Counter)  # by source class name

    @property
    def num_skipped(self) -> int:
        return sum(self.skipped.values())

    def add_problem(self, problem: Problem, strict: bool) -> None:
        if strict:
            raise ImportSkipError(problem)
        self.skipped[problem.reason] += 1
        self.problems.append(problem)

    def merge(self, other: ImportReport) -> None:
        """Fold another report (e.g. another folder of the same dataset) into this one."""
        self.imported += other.imported
        self.skipped.update(other.skipped)
        self.excluded.update(other.excluded)
        self.problems.extend(other.problems)
        self.sessions.update(other.sessions)
        self.notes.extend(other.notes)
        self.polygons += other.polygons
        self.dropped_boxes.update(other.dropped_boxes)

    def summary(self, max_files: int = 20) -> str:
        """A human summary: counts, reasons, and the first ``max_files`` offending files."""
        lines = [
            # Bags are built (labelled from their topics), the other formats imported.
            f"{'dataset build' if self.fmt == 'bag' else self.fmt + ' import'} from "
            f"{self.source}: {self.imported} samples in "
            f"{len(self.sessions)} sessions, {self.num_skipped} skipped"
            + (f", {sum(self.excluded.values())} excluded" if self.excluded else "")
        ]
        if self.splits:
            lines.append("  splits: " + ", ".join(f"{k} {v}" for k, v in self.splits.items()))
        for reason, n in sorted(self.skipped.items()):
            lines.append(f"  skipped {reason}: {n}")
        for reason, n in sorted(self.excluded.items()):
            lines.append(f"  excluded {reason}: {n}")
        if self.polygons:
            lines.append(f"  polygons turned into their bounding boxes: {self.polygons}")
        for name, n in sorted(self.dropped_boxes.items()):
            lines.append(f"  boxes left out, class {name!r} is not a dataset class: {n}")
        for p in self.problems[:max_files]:
            lines.append(f"    {p}")
        if len(self.problems) > max_files:
            lines.append(f"    ... and {len(self.problems) - max_files} more")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class Item:
    """One importable sample: an image file already decoded once (``size`` = width, height px),
    its label for the task, session and provenance. ``image`` is set when the pixels had to be
    changed (resized) and must be re-encoded instead of copied."""

    path: Path
    label: dict[str, Any]
    session: str
    provenance: dict[str, Any]
    size: tuple[int, int]
    sample_id: str | None = None
    image: Any = None
    polygons: int = 0  # label lines that were polygons, now their bounding boxes
    dropped_boxes: Sequence[str] = ()  # class names of boxes left out (no dataset class)


@dataclass(frozen=True, slots=True)
class Excluded:
    """A record deliberately left out by its source (not an error), e.g. a Donkey soft delete."""

    file: str
    reason: str


SessionSpec = str | Callable[[Path], str] | None


def _session_of(spec: SessionSpec, path: Path, default: str) -> str:
    if spec is None:
        return default
    if isinstance(spec, str):
        return spec
    name = spec(path)
    if not isinstance(name, str) or not name:
        raise ValueError(f"session function returned {name!r} for {path}; expected a name")
    return name


def _drain(
    items: Iterable[Item | Problem | Excluded],
    writer: DatasetWriter,
    report: ImportReport,
    strict: bool,
) -> ImportReport:
    """Write items, count problems; writer-side refusals become problems too."""
    for it in items:
        if isinstance(it, Excluded):
            report.excluded[it.reason] += 1
            continue
        if isinstance(it, Problem):
            report.add_problem(it, strict)
            continue
        try:
            if it.image is not None:
                writer.add(it.image, it.label, it.session, it.provenance, sample_id=it.sample_id)
            else:
                writer.add_file(
                    it.path,
                    it.label,
                    it.session,
                    it.provenance,
                    sample_id=it.sample_id,
                    size=it.size,
                )
        except DuplicateIdError as err:
            report.add_problem(Problem(str(it.path), "duplicate_id", str(err)), strict)
            continue
        except LabelError as err:
            reason = "unknown_class" if "unknown class" in str(err) else "bad_label"
            report.add_problem(Problem(str(it.path), reason, str(err)), strict)
            continue
        except ValueError as err:
            report.add_problem(Problem(str(it.path), "rejected", str(err)), strict)
            continue
        report.imported += 1
        report.sessions[it.session] += 1
        report.polygons += it.polygons
        report.dropped_boxes.update(it.dropped_boxes)
    return report


def _image_files(start: Path, base: Path | None = None) -> tuple[list[Path], list[Problem]]:
    """The image files under ``start`` (sorted) and a ``symlink`` problem for every symbolic
    link to an image or a folder: links are not followed (they may lead out of the source),
    and counting them keeps them from vanishing silently. ``start`` must lie inside ``base``
    (default: ``start`` itself, the folder the user named) without a link on the way."""
    if base is not None:
        safe_path(base, start.relative_to(base))
    files: list[Path] = []
    problems: list[Problem] = []
    stack = [start]
    while stack:
        folder = stack.pop()
        try:
            with os.scandir(folder) as it:
                entries = sorted(it, key=lambda e: e.name)
        except OSError as err:
            problems.append(Problem(str(folder), "unreadable", str(err)))
            continue
        for e in entries:
            path = Path(e.path)
            is_image = path.suffix.lower() in IMAGE_EXTENSIONS
            if e.is_symlink():
                if is_image or path.is_dir():
                    problems.append(
                        Problem(
                            str(path),
                            "symlink",
                            f"a symbolic link to {os.readlink(path)}; links are not followed",
                        )
                    )
            elif e.is_dir(follow_symlinks=False):
                stack.append(path)
            elif is_image and e.is_file(follow_symlinks=False):
                files.append(path)
    return sorted(files), problems


def _short(value: Any) -> str:
    """A repr bounded in length and depth (a hostile value may nest 100,000 lists)."""
    return _REPR.repr(value)


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother = 3, 60, 60


_ASCII_INT = re.compile(r"-?[0-9]+")
