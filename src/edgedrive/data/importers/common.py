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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgedrive.data.dataset import (
    IMAGE_EXTENSIONS,
    DatasetWriter,
    DuplicateIdError,
    ImageFileError,
    LabelError,
    Problem,
    load_json,
    read_image_bgr,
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
    "image_without_record": "images had no record (no label)",
    "no_tub": "folders held no DonkeyCar tub",
}
_HINTS = {
    "missing_label": "YOLO labels are read from labels/ next to images/ (train/labels/a.txt for "
    "train/images/a.jpg) or from a .txt beside each image: give the folder that holds "
    "data.yaml (or images/ and labels/), or --missing-label empty to import unlabelled images "
    "as negatives",
    "no_images": "give the folder that holds the images (or, for YOLO, the data.yaml)",
    "wrong_size": "--rescale resizes other sizes to the 960x224 crop",
    "bad_name": "xy folders name each image xy_<x>_<y>_<uuid>.jpg; JetRacer folders "
    "<x>_<y>_<uuid>.jpg (`dataset import jetracer`)",
    "no_tub": "give a tub folder (manifest.json for tub v2, meta.json + record_*.json for v1) "
    "or a folder that holds tubs",
}

# What a quirk (a fault of the source that the import worked around, losing no frame) means.
QUIRK_TEXT = {
    "label_clamped": "labels up to 1 px outside the image, clamped onto its edge",
    "int_for_float": "values written as integers where meta.json says float (read as floats)",
    "no_timestamp": "records with a null or missing timestamp (their session ordered by index)",
    "catalog_not_in_manifest": "catalogs on disk that manifest.json does not list (read)",
    "deleted_index_without_record": "deleted_indexes that match no record (ignored)",
    "macos_metadata": "macOS .DS_Store and ._* files (ignored)",
    "tub_found": "tubs found inside the folder given",
    "resized": "images not the 960x224 line crop, resized onto it with their labels",
    "action_ignored": "action entries that are no drive command (an arm's joints), left out",
    "catalog_gap": "catalog numbers absent from the tub (their records were lost before this)",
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
    # Faults of the source worked around without losing a frame (QUIRK_TEXT), and the first
    # file of each.
    quirks: Counter[str] = field(default_factory=Counter)
    quirk_files: dict[str, str] = field(default_factory=dict)
    sizes: Counter[tuple[int, int]] = field(default_factory=Counter)  # (w, h) px written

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
        self.quirks.update(other.quirks)
        for k, f in other.quirk_files.items():
            self.quirk_files.setdefault(k, f)
        self.sizes.update(other.sizes)

    def add_quirk(self, kind: str, file: str, count: int = 1) -> None:
        """Count ``count`` cases of a quirk; the first file of each kind is kept to name it."""
        self.quirks[kind] += count
        self.quirk_files.setdefault(kind, file)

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
        for kind, n in sorted(self.quirks.items()):
            what = QUIRK_TEXT.get(kind, kind)
            lines.append(f"  quirk {kind}: {n} ({what}; first: {self.quirk_files.get(kind)})")
        if len(self.sizes) > 1:
            lines.append(
                "  image sizes: "
                + ", ".join(f"{w}x{h} {n}" for (w, h), n in self.sizes.most_common())
            )
        if self.polygons:
            lines.append(f"  polygons turned into their bounding boxes: {self.polygons}")
        for name, n in sorted(self.dropped_boxes.items()):
            lines.append(f"  boxes left out, class {name!r} is not a dataset class: {n}")
        # The first files of every reason, so that a common one does not hide a rare one.
        per = max(1, max_files // max(1, len(self.skipped)))
        shown: Counter[str] = Counter()
        for p in self.problems:
            if shown[p.reason] < per and sum(shown.values()) < max(max_files, len(self.skipped)):
                shown[p.reason] += 1
                lines.append(f"    {p}")
        if len(self.problems) > sum(shown.values()):
            lines.append(f"    ... and {len(self.problems) - sum(shown.values())} more")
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
    quirks: Sequence[str] = ()  # QUIRK_TEXT kinds worked around for this frame
    resize: tuple[int, int] | None = None  # (w, h) px to resize to when written (lazily)
    video_frame: int | None = None  # ``path`` is a video: its frame (0-based) is the image


@dataclass(frozen=True, slots=True)
class Excluded:
    """A record deliberately left out by its source (not an error), e.g. a Donkey soft delete."""

    file: str
    reason: str


@dataclass(frozen=True, slots=True)
class Quirk:
    """A fault of a source worked around without losing a frame (:data:`QUIRK_TEXT`), e.g.
    a catalog manifest.json forgot, counted ``count`` times."""

    file: str
    kind: str
    count: int = 1


class ItemBuffer:
    """Stands in for a :class:`DatasetWriter` while sources are read: items are kept, not
    written, so the splits can be decided on the whole import (a time split needs every
    frame's time) before :func:`write_items` writes them. Pixels of a resized item are not
    kept (they are read again when written), so a buffer holds paths and labels only."""

    def __init__(self, task: Any, classes: Sequence[str] = ()) -> None:
        self.task = task
        self.classes = list(classes)
        self.items: list[Item] = []

    def keep(self, it: Item) -> None:
        if it.image is not None:  # keep the path and the target size, not 600 kB of pixels
            h, w = it.image.shape[:2]
            it = replace(it, image=None, resize=(int(w), int(h)))
        self.items.append(it)


SessionSpec = str | Callable[[Path], str] | None


def read_json_object(path: Path, max_bytes: int, kind: str, name: str) -> dict[str, Any]:
    """The JSON object in ``path``, a metadata file of a folder format; a missing, oversized,
    unparsable or non-object file is a UserError naming it (``kind``: "a LeRobot dataset",
    what the folder is not then; ``name``: what the file should have been)."""
    if not path.is_file():
        raise UserError(f"{path}: file not found (not {kind})")
    if path.stat().st_size > max_bytes:
        raise UserError(f"{path}: larger than {max_bytes} bytes; not {name}")
    try:
        doc = load_json(path.read_bytes())
    except ValueError as err:
        raise UserError(f"{path}: not valid JSON: {err}") from None
    if not isinstance(doc, dict):
        raise UserError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


def is_macos_metadata(name: str) -> bool:
    """macOS Finder's ``.DS_Store`` and the ``._name`` AppleDouble files it leaves on
    non-Mac disks (``._12_cam_image_array_.jpg`` is no JPEG)."""
    return name == ".DS_Store" or name.startswith("._")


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
    items: Iterable[Item | Problem | Excluded | Quirk],
    writer: DatasetWriter | ItemBuffer,
    report: ImportReport,
    strict: bool,
) -> ImportReport:
    """Write items (or keep them in an :class:`ItemBuffer`), count problems, exclusions and
    quirks; writer-side refusals become problems too."""
    for it in items:
        if isinstance(it, Excluded):
            report.excluded[it.reason] += 1
            continue
        if isinstance(it, Problem):
            report.add_problem(it, strict)
            continue
        if isinstance(it, Quirk):
            report.add_quirk(it.kind, it.file, it.count)
            continue
        if isinstance(writer, ItemBuffer):
            writer.keep(it)
            continue
        write_items([it], writer, report, strict)
    return report


class VideoFrames:
    """Frames of video files read forward with OpenCV: asking for frames in order (as an
    import writes them) decodes each file once."""

    def __init__(self) -> None:
        self._path: str | None = None
        self._cap: Any = None
        self._next = 0

    def read(self, path: Path, n: int) -> np.ndarray | None:
        """BGR frame ``n`` (0-based) of ``path``, or None when the file has no such frame."""
        if str(path) != self._path or n < self._next:
            self.close()
            self._cap, self._path, self._next = cv2.VideoCapture(str(path)), str(path), 0
        while self._next < n:
            if not self._cap.grab():
                return None
            self._next += 1
        ok, frame = self._cap.read()
        if not ok:
            return None
        self._next += 1
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
        self._cap, self._path = None, None


def write_items(
    items: Iterable[Item], writer: DatasetWriter, report: ImportReport, strict: bool
) -> ImportReport:
    """Write items into ``writer``, counting each written one (its session, size and quirks)
    and each refusal as a problem."""
    frames = VideoFrames()
    try:
        _write_items(items, writer, report, strict, frames)
    finally:
        frames.close()
    return report


def _write_items(
    items: Iterable[Item],
    writer: DatasetWriter,
    report: ImportReport,
    strict: bool,
    frames: VideoFrames,
) -> None:
    for it in items:
        image = it.image
        if it.video_frame is not None:
            image = frames.read(it.path, it.video_frame)
            if image is None:
                what = f"the video has no frame {it.video_frame}"
                report.add_problem(Problem(str(it.path), "missing_image", what), strict)
                continue
        if image is None and it.resize is not None:
            try:
                image = cv2.resize(read_image_bgr(it.path), it.resize, interpolation=cv2.INTER_AREA)
            except ImageFileError as err:  # the file changed since it was read
                report.add_problem(Problem(err.path, err.reason, err.detail), strict)
                continue
        try:
            if image is not None:
                writer.add(image, it.label, it.session, it.provenance, sample_id=it.sample_id)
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
        for q in it.quirks:
            report.add_quirk(q, str(it.path))
        shape = image.shape if image is not None else None
        report.sizes[(int(shape[1]), int(shape[0])) if shape is not None else it.size] += 1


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
