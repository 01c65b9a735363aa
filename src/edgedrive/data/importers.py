"""Importers from the seeds' and neighbours' on-disk formats into an edgedrive dataset.

* ``xy_`` folders (seed 000, JetBot): ``xy_XXX_YYY_<uuid>.jpg``, the label in crop px of the
  960x224 crop in the file name (the network target is ``contract.crop_to_norm`` of it).
* YOLO folders as makesense.ai exports them (seed 002): ``images/`` + ``labels/*.txt`` of
  ``class cx cy w h`` normalized to [0, 1], with an optional ``data.yaml`` or ``classes.txt``.
* DonkeyCar tub v2: ``manifest.json`` + ``catalog_*.catalog`` JSON lines + ``images/``;
  ``deleted_indexes`` are honoured and counted.
* Seed 001's pickle index ``{"images": [...], "control_commands": [[throttle, steer], ...]}``,
  read with an unpickler that refuses every Python object (only lists, dicts, strings, numbers).

Every importer is two layers: an ``iter_*`` generator yielding :class:`Item` (a verified image and
its label) or :class:`~edgedrive.data.dataset.Problem` (a skip with its reason), used by both the
importer and ``inspect.validate``; and an ``import_*`` function writing items through a
:class:`~edgedrive.data.dataset.DatasetWriter` and returning an :class:`ImportReport`. Nothing is
dropped silently: every skip is counted by reason with its file, and ``strict=True`` raises on the
first one. Images are copied byte for byte (never re-encoded) unless they must be resized.

Nothing outside a source is read: every path a source names goes through
:func:`~edgedrive.data.dataset.safe_path` (``outside_root``), symbolic links are counted as
``symlink`` and not followed, and an image whose header declares more than
:data:`~edgedrive.data.dataset.MAX_IMAGE_PIXELS` is ``image_too_large``. :func:`import_dataset`
raises :class:`EmptyImportError` (writing nothing) when no sample is usable.
"""

from __future__ import annotations

import io
import json
import math
import os
import pickle
import re
import reprlib
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2

from edgedrive.config import load_yaml
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import (
    IMAGE_EXTENSIONS,
    DatasetWriter,
    DuplicateIdError,
    ImageFileError,
    JSONNestingError,
    LabelError,
    Problem,
    Task,
    UnsafePathError,
    check_label,
    default_sign_classes,
    load_json,
    probe_image,
    read_image_bgr,
    safe_name,
    safe_path,
)

# ---------------------------------------------------------------------------------------------
# Reports
# ---------------------------------------------------------------------------------------------


class EmptyImportError(ValueError):
    """An import found nothing usable; the message is the report, with every skip's reason."""

    def __init__(self, report: ImportReport) -> None:
        super().__init__(
            "nothing usable to import; no dataset written\n" + report.summary(max_files=10)
        )
        self.report = report


class ImportSkipError(ValueError):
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


# ---------------------------------------------------------------------------------------------
# xy_ folders (seed 000, JetBot)
# ---------------------------------------------------------------------------------------------

# The seed writes 'xy_%03d_%03d_%s' % (x, y, uuid1()); a mouse click left of or above the window
# gives a negative number, which we parse and then reject as outside the image.
# ASCII digits only: \d would take Arabic-Indic and other digits, which int() then reads.
XY_NAME = re.compile(r"^xy_(-?[0-9]+)_(-?[0-9]+)_([^_/\\]+)\.(jpe?g|png)$", re.IGNORECASE)
_UUID_EPOCH_100NS = 0x01B21DD213814000  # 1582-10-15 to 1970-01-01 in 100 ns ticks


def parse_xy_name(name: str) -> tuple[int, int, str]:
    """Parse ``xy_XXX_YYY_<uuid>.jpg`` into (x, y, uuid) with x, y in integer crop px.

    Raises ``ValueError`` naming the expected pattern.
    """
    m = XY_NAME.match(name)
    if not m:
        raise ValueError(f"file name {name!r} does not match xy_<x>_<y>_<uuid>.jpg")
    return int(m.group(1)), int(m.group(2)), m.group(3)


def uuid1_stamp(text: str) -> float | None:
    """Unix time in s encoded in a version-1 UUID (the seed names files with uuid1()), else None."""
    try:
        u = uuid.UUID(text)
    except ValueError:
        return None
    if u.version != 1:
        return None
    return (u.time - _UUID_EPOCH_100NS) / 1e7


def xy_name(x: float, y: float, uid: str, ext: str = ".jpg") -> str:
    """The seed's file name for a label, rounding px half up: ``xy_%03d_%03d_<uid>.jpg``."""
    return f"xy_{round_half_up(x):03d}_{round_half_up(y):03d}_{uid}{ext}"


def round_half_up(v: float) -> int:
    """Round to the nearest integer px, halves upward (412.5 -> 413, -0.5 -> 0)."""
    return int(math.floor(v + 0.5))


def iter_xy_folder(
    src: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    rescale: bool = False,
) -> Iterator[Item | Problem]:
    """Yield the samples of an ``xy_`` folder (files in sub-folders get the sub-folder's path as
    session; files directly in ``src`` get ``src``'s name), or problems for files that fail.

    Images must be the 960x224 crop; ``rescale=True`` instead resizes other sizes (e.g. JetBot's
    224x224) to it, scaling the label by the same factors.
    """
    root = Path(src)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a directory")
    files, unsafe = _image_files(root)
    yield from unsafe
    if not files:
        if not unsafe:
            yield Problem(str(root), "no_images", "no .jpg/.png files found")
        return
    for p in files:
        try:
            x, y, uid = parse_xy_name(p.name)
        except ValueError as err:
            yield Problem(str(p), "bad_name", str(err))
            continue
        try:
            w, h = probe_image(p)
        except ImageFileError as err:
            yield Problem(str(p), err.reason, err.detail)
            continue
        rel_dir = p.parent.relative_to(root).as_posix()
        default = root.resolve().name if rel_dir == "." else rel_dir
        sess = _session_of(session, p, default)
        label = {"x": float(x), "y": float(y)}
        image = None
        if (w, h) != (CROP_WIDTH, CROP_HEIGHT):
            if not rescale:
                yield Problem(
                    str(p),
                    "wrong_size",
                    f"image is {w}x{h}, expected the {CROP_WIDTH}x{CROP_HEIGHT} crop "
                    "(`dataset import --rescale` resizes it)",
                )
                continue
            if not (0 <= x <= w and 0 <= y <= h):
                yield Problem(
                    str(p), "label_outside_image", f"({x}, {y}) outside the {w}x{h} image"
                )
                continue
            image = cv2.resize(
                read_image_bgr(p), (CROP_WIDTH, CROP_HEIGHT), interpolation=cv2.INTER_AREA
            )
            label = {"x": x * CROP_WIDTH / w, "y": y * CROP_HEIGHT / h}
        try:
            label = check_label(Task.LINE, label, (CROP_WIDTH, CROP_HEIGHT), source="label")
        except LabelError as err:
            yield Problem(str(p), "label_outside_image", str(err))
            continue
        prov = {
            "bag": None,
            "stamp": uuid1_stamp(uid),
            "world": None,
            "condition": condition,
            "source": p.relative_to(root).as_posix(),
            "uuid": uid,
        }
        yield Item(p, label, sess, prov, (w, h), f"{safe_name(sess)}-{safe_name(uid)}", image)


def import_xy_folder(
    src: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    rescale: bool = False,
    strict: bool = False,
) -> ImportReport:
    """Import an ``xy_`` folder into a line-task ``writer``; see :func:`iter_xy_folder`."""
    if writer.task is not Task.LINE:
        raise ValueError(f"xy_ folders hold line labels; the writer's task is {writer.task.value}")
    report = ImportReport(str(src), "xy")
    items = iter_xy_folder(src, session=session, condition=condition, rescale=rescale)
    return _drain(items, writer, report, strict)


# ---------------------------------------------------------------------------------------------
# YOLO folders (seed 002, makesense.ai export)
# ---------------------------------------------------------------------------------------------

YOLO_CLASS_FILES = ("data.yaml", "dataset.yaml", "classes.txt", "obj.names", "labels.txt")
# Normalized coordinates a hair outside [0, 1] come from float rounding in labelling tools.
_YOLO_TOLERANCE = 1e-3


def read_yolo_classes(src: str | Path) -> list[str] | None:
    """Class names from ``data.yaml`` (``names`` as list or {index: name}) or a names file
    (one per line) in ``src``; None when there is none."""
    root = Path(src)
    for name in YOLO_CLASS_FILES:
        p = safe_path(root, name)  # a linked data.yaml could be any file
        if not p.is_file():
            continue
        if p.stat().st_size > _MAX_LABEL_BYTES:
            raise ValueError(f"{p}: larger than {_MAX_LABEL_BYTES} bytes; not a class list")
        if p.suffix in (".yaml", ".yml"):
            # The project's bounded loader: an alias bomb is refused, not expanded.
            data = load_yaml(p) or {}
            names = data.get("names") if isinstance(data, dict) else None
            if isinstance(names, dict):
                try:
                    keys = sorted(int(k) for k in names)
                except (TypeError, ValueError):
                    raise ValueError(f"{p}: names: keys must be class indices") from None
                if keys != list(range(len(keys))):
                    raise ValueError(f"{p}: names: indices must be 0..{len(keys) - 1}, got {keys}")
                return [str(names[k] if k in names else names[str(k)]) for k in keys]
            if isinstance(names, list):
                return [str(n) for n in names]
            raise ValueError(f"{p}: names: expected a list or a mapping of index to name")
        return [ln.strip() for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()]
    return None


def _yolo_pairs(root: Path) -> tuple[list[tuple[Path, Path]], list[Path], list[Problem]]:
    """(image, label path) pairs, label files with no image, and unsafe files (links)."""
    images_dir = root / "images"
    labels_dir = root / "labels"
    pairs: list[tuple[Path, Path]] = []
    if images_dir.is_dir():
        try:
            images, unsafe = _image_files(images_dir, base=root)
        except UnsafePathError as err:
            return [], [], [Problem(err.path, err.reason, err.detail)]
        for img in images:
            rel = img.relative_to(images_dir).with_suffix(".txt")
            pairs.append((img, labels_dir / rel))
    else:
        images, unsafe = _image_files(root)
        for img in images:
            if labels_dir in img.parents:
                continue
            beside = img.with_suffix(".txt")
            under = labels_dir / img.relative_to(root).with_suffix(".txt")
            pairs.append((img, beside if beside.is_file() or not under.is_file() else under))
    used = {lbl.resolve() for _, lbl in pairs}
    candidates = labels_dir.glob("**/*.txt") if labels_dir.is_dir() else root.glob("*.txt")
    orphans = sorted(
        p for p in candidates if p.resolve() not in used and p.name not in YOLO_CLASS_FILES
    )
    return pairs, orphans, unsafe


def parse_yolo_lines(
    text: str, size: tuple[int, int], num_classes: int, source: str = "labels"
) -> list[dict[str, float]]:
    """Parse YOLO ``class cx cy w h`` lines (normalized) into xyxy boxes in image px.

    Raises ``LabelError`` naming the line: ``bad_label_line``/``unknown_class``/``outside`` cases
    are told apart by :func:`_label_reason`.
    """
    w, h = size
    boxes: list[dict[str, float]] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 5:
            raise LabelError(f"{source}:{n}: expected 'class cx cy w h', got {_short(line)}")
        # ASCII only: int() and float() also read other scripts' digits and '1_000'.
        if not (_ASCII_INT.fullmatch(parts[0]) and all(map(_ASCII_FLOAT.fullmatch, parts[1:]))):
            raise LabelError(
                f"{source}:{n}: expected an integer class and 4 numbers (ASCII digits), "
                f"got {_short(line)}"
            )
        cls = int(parts[0])
        cx, cy, bw, bh = (float(v) for v in parts[1:])
        if not all(math.isfinite(v) for v in (cx, cy, bw, bh)) or bw <= 0 or bh <= 0:
            raise LabelError(f"{source}:{n}: expected finite numbers and w, h > 0, got {line!r}")
        if not 0 <= cls < num_classes:
            raise LabelError(f"{source}:{n}: unknown class {cls} (there are {num_classes} classes)")
        x1, y1, x2, y2 = cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2
        tol = _YOLO_TOLERANCE
        if x1 < -tol or y1 < -tol or x2 > 1 + tol or y2 > 1 + tol:
            raise LabelError(f"{source}:{n}: box {line!r} is outside the image (normalized [0, 1])")
        boxes.append(
            {
                "class_id": cls,
                "x1": max(0.0, x1) * w,
                "y1": max(0.0, y1) * h,
                "x2": min(1.0, x2) * w,
                "y2": min(1.0, y2) * h,
            }
        )
    return boxes


_ASCII_INT = re.compile(r"-?[0-9]+")
_MAX_MANIFEST_BYTES = 64 * 1024 * 1024
_ASCII_FLOAT = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
_MAX_LABEL_BYTES = 1024 * 1024  # a YOLO label file is a few lines


def _label_reason(msg: str) -> str:
    if "unknown class" in msg:
        return "unknown_class"
    if "outside" in msg:
        return "label_outside_image"
    return "bad_label_line"


def iter_yolo_folder(
    src: str | Path,
    classes: Sequence[str],
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    missing_label: str = "skip",
) -> Iterator[Item | Problem]:
    """Yield the samples of a YOLO folder (``images/**`` with ``labels/**.txt`` of the same
    relative name, or labels beside the images). An image without a label file is a problem
    ``missing_label`` unless ``missing_label="empty"`` (then it is a negative image); an empty
    label file is always a negative image. Session defaults to the folder's name."""
    if missing_label not in ("skip", "empty"):
        raise ValueError(f"missing_label must be 'skip' or 'empty' (got {missing_label!r})")
    root = Path(src)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a directory")
    pairs, orphans, unsafe = _yolo_pairs(root)
    yield from unsafe
    if not pairs and not unsafe:
        yield Problem(str(root), "no_images", "no .jpg/.png files found (expected images/)")
    for lbl in orphans:
        yield Problem(str(lbl), "missing_image", "label file has no image of the same name")
    seen: dict[str, Path] = {}
    for img, lbl in pairs:
        key = str(lbl.with_suffix(""))
        if key in seen:
            yield Problem(
                str(img), "duplicate_id", f"same name as {seen[key]} (one label file for both)"
            )
            continue
        seen[key] = img
        try:
            size = probe_image(img)
        except ImageFileError as err:
            yield Problem(str(img), err.reason, err.detail)
            continue
        try:
            safe_path(root, lbl.relative_to(root))
        except UnsafePathError as err:
            yield Problem(str(lbl), err.reason, err.detail)
            continue
        if lbl.is_file():
            if lbl.stat().st_size > _MAX_LABEL_BYTES:
                yield Problem(str(lbl), "bad_label_line", f"over {_MAX_LABEL_BYTES} bytes")
                continue
            try:
                boxes = parse_yolo_lines(
                    lbl.read_text(encoding="utf-8"), size, len(classes), str(lbl)
                )
            except LabelError as err:
                yield Problem(str(lbl), _label_reason(str(err)), str(err))
                continue
            except UnicodeDecodeError as err:
                yield Problem(str(lbl), "bad_label_line", f"not UTF-8 text: {err}")
                continue
        elif missing_label == "empty":
            boxes = []
        else:
            yield Problem(str(img), "missing_label", f"no label file {lbl}")
            continue
        sess = _session_of(session, img, root.resolve().name)
        rel = img.relative_to(root).as_posix()
        prov = {"bag": None, "stamp": None, "world": None, "condition": condition, "source": rel}
        sid = f"{safe_name(sess)}-{safe_name(img.relative_to(root).with_suffix('').as_posix())}"
        yield Item(img, {"boxes": boxes}, sess, prov, size, sid)


def import_yolo_folder(
    src: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    missing_label: str = "skip",
    strict: bool = False,
) -> ImportReport:
    """Import a YOLO folder into a boxes-task ``writer``.

    The folder's class names (data.yaml / classes.txt), if any, must equal ``writer.classes``
    (a renumbered class list would silently relabel every box).
    """
    if writer.task is not Task.BOXES:
        raise ValueError(f"YOLO folders hold boxes; the writer's task is {writer.task.value}")
    found = read_yolo_classes(src)
    if found is not None and list(found) != list(writer.classes):
        raise ValueError(
            f"{src}: the folder's classes {found} differ from the dataset's {writer.classes}"
        )
    report = ImportReport(str(src), "yolo")
    items = iter_yolo_folder(
        src, writer.classes, session=session, condition=condition, missing_label=missing_label
    )
    return _drain(items, writer, report, strict)


# ---------------------------------------------------------------------------------------------
# DonkeyCar tub v2
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TubManifest:
    """The parts of a tub v2 manifest.json an importer needs."""

    inputs: list[str]
    types: list[str]
    metadata: dict[str, Any]
    catalog_paths: list[str]
    deleted_indexes: frozenset[int]


def read_tub_manifest(tub: str | Path) -> TubManifest:
    """Parse ``manifest.json``: lines of JSON (inputs, types, metadata, manifest metadata,
    catalog metadata with ``paths`` and ``deleted_indexes``). Raises ``ValueError`` naming the line."""
    p = safe_path(tub, "manifest.json")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: file not found (not a DonkeyCar tub v2)")
    if p.stat().st_size > _MAX_MANIFEST_BYTES:
        raise ValueError(f"{p}: larger than {_MAX_MANIFEST_BYTES} bytes; not a tub manifest")
    lines = [ln for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()]
    parsed: list[Any] = []
    for n, ln in enumerate(lines, start=1):
        try:
            parsed.append(load_json(ln))
        except JSONNestingError as err:
            raise ValueError(f"{p}:{n}: {err}") from None
        except json.JSONDecodeError as err:
            raise ValueError(f"{p}:{n}: not valid JSON: {err}") from None
    if len(parsed) < 5:
        raise ValueError(
            f"{p}: expected 5 JSON lines (inputs, types, metadata, manifest, catalogs), got {len(parsed)}"
        )
    inputs, types, metadata, _manifest_meta, catalogs = parsed[:5]
    if not isinstance(inputs, list) or not isinstance(types, list):
        raise ValueError(f"{p}:1-2: expected JSON arrays of input names and types")
    if not isinstance(catalogs, dict) or "paths" not in catalogs:
        raise ValueError(f"{p}:5: expected the catalog metadata object with 'paths'")
    paths = catalogs["paths"]
    if not isinstance(paths, list) or not all(isinstance(c, str) for c in paths):
        raise ValueError(
            f"{p}:5: paths: expected a list of catalog file names, got {_short(paths)}"
        )
    deleted = catalogs.get("deleted_indexes", [])
    if not isinstance(deleted, list) or not all(_is_int(i) for i in deleted):
        raise ValueError(
            f"{p}:5: deleted_indexes: expected a list of integers, got {_short(deleted)}"
        )
    return TubManifest(
        [str(i) for i in inputs],
        [str(t) for t in types],
        metadata if isinstance(metadata, dict) else {},
        list(paths),
        frozenset(deleted),
    )


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def iter_donkey_tub(
    tub: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    angle_key: str = "user/angle",
    throttle_key: str = "user/throttle",
    image_key: str | None = None,
    angle_sign: float = -1.0,
) -> Iterator[Item | Problem | Excluded]:
    """Yield the records of a DonkeyCar tub v2 as drive samples.

    Donkey's ``angle`` is +1 for full *right*; edgedrive's ``steering`` is +1 for full left
    (REP 103), so ``steering = angle_sign * angle`` with ``angle_sign = -1`` by default.
    Session is the record's ``_session_id`` (else the tub's name); stamp is ``_timestamp_ms``/1000 s.
    Records whose ``_index`` is in ``deleted_indexes`` are yielded as :class:`Excluded`.
    """
    root = Path(tub)
    man = read_tub_manifest(root)
    if image_key is None:
        image_key = next(
            (i for i, t in zip(man.inputs, man.types, strict=False) if t == "image_array"),
            "cam/image_array",
        )
    position = 0
    try:
        images_dir = safe_path(root, "images")
    except UnsafePathError as err:
        yield Problem(err.path, err.reason, err.detail)
        return
    for cat in man.catalog_paths:
        try:
            cpath = safe_path(root, cat)  # manifest.json's paths are the tub's own files
        except UnsafePathError as err:
            yield Problem(err.path, err.reason, f"{err.detail} (manifest.json: paths)")
            continue
        if not cpath.is_file():
            yield Problem(str(cpath), "missing_file", "catalog listed in manifest.json is missing")
            continue
        with cpath.open(encoding="utf-8") as f:
            for n, raw in enumerate(f, start=1):
                if not raw.strip():
                    continue
                where = f"{cpath}"
                try:
                    rec = load_json(raw)
                    if not isinstance(rec, dict):
                        raise ValueError(f"expected a JSON object, got {type(rec).__name__}")
                except ValueError as err:  # bad JSON, too deeply nested, not an object
                    position += 1
                    yield Problem(where, "bad_record", str(err), n)
                    continue
                index = rec.get("_index", position)
                position += 1
                if not _is_int(index):
                    yield Problem(
                        where, "bad_record", f"_index: expected an integer, got {_short(index)}", n
                    )
                    continue
                if index in man.deleted_indexes:
                    yield Excluded(f"{where}:{n}", "deleted")
                    continue
                img_name = rec.get(image_key)
                if not isinstance(img_name, str):
                    yield Problem(where, "missing_image", f"record has no {image_key!r}", n)
                    continue
                try:
                    # A name that is absolute or climbs with '..' would read outside the tub.
                    img = safe_path(images_dir, img_name)
                    size = probe_image(img)
                except ImageFileError as err:
                    # err.path: the offending path of this record (img may be unset or stale).
                    yield Problem(err.path, err.reason, f"{err.detail} (record {cpath.name}:{n})")
                    continue
                angle, throttle = rec.get(angle_key), rec.get(throttle_key)
                try:
                    label = check_label(
                        Task.DRIVE,
                        {
                            "steering": angle_sign * angle if _num(angle) else angle,
                            "throttle": throttle,
                        },
                        source=f"{angle_key}/{throttle_key}",
                    )
                except LabelError as err:
                    yield Problem(where, "bad_label", str(err), n)
                    continue
                default = str(rec.get("_session_id") or root.resolve().name)
                sess = _session_of(session, img, default)
                ts = rec.get("_timestamp_ms")
                prov = {
                    "bag": root.as_posix(),
                    "stamp": ts / 1000.0 if _num(ts) else None,
                    "world": None,
                    "condition": condition,
                    "source": f"{cat}:{n}",
                    "index": index,
                }
                yield Item(img, label, sess, prov, size, f"{safe_name(sess)}-{index}")


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def import_donkey_tub(
    tub: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    angle_key: str = "user/angle",
    throttle_key: str = "user/throttle",
    angle_sign: float = -1.0,
    strict: bool = False,
) -> ImportReport:
    """Import a DonkeyCar tub v2 into a drive-task ``writer``; see :func:`iter_donkey_tub`."""
    if writer.task is not Task.DRIVE:
        raise ValueError(
            f"Donkey tubs hold drive commands; the writer's task is {writer.task.value}"
        )
    report = ImportReport(str(tub), "donkey")
    items = iter_donkey_tub(
        tub,
        session=session,
        condition=condition,
        angle_key=angle_key,
        throttle_key=throttle_key,
        angle_sign=angle_sign,
    )
    return _drain(items, writer, report, strict)


# ---------------------------------------------------------------------------------------------
# Seed 001's pickle index, loaded without ever constructing a Python object
# ---------------------------------------------------------------------------------------------


class UnsafePickleError(ValueError):
    """A pickle refers to a Python object (class or function) and was refused unread."""


class _DataOnlyUnpickler(pickle.Unpickler):
    """Loads only lists, dicts, tuples, strings, bytes, numbers, bools and None.

    Every reference to a global (a class, a function like ``os.system``, numpy's array
    reconstructor) goes through ``find_class``, which refuses all of them, so nothing in the
    file can run; persistent ids are refused by the base class.
    """

    def find_class(self, module: str, name: str) -> Any:
        raise UnsafePickleError(
            f"the pickle contains Python objects ({module}.{name}); only lists, dicts, strings "
            "and numbers are loaded, because unpickling objects can run arbitrary code. If the "
            "file is yours, convert it where you trust it (e.g. numpy arrays with .tolist())."
        )


# Seed 001's index is ~100 bytes a frame: 256 MiB is two million frames.
MAX_PICKLE_BYTES = 256 * 1024 * 1024


def load_data_pickle(path: str | Path) -> Any:
    """Load a pickle holding only plain data; raises :class:`UnsafePickleError` otherwise.

    The file may be at most :data:`MAX_PICKLE_BYTES`; a string or list it declares larger than
    memory (15 bytes can declare 2^40) is refused as unreadable instead of raising MemoryError.
    """
    p = Path(path)
    size = p.stat().st_size
    if size > MAX_PICKLE_BYTES:
        raise ValueError(
            f"{p}: {size} bytes, more than the {MAX_PICKLE_BYTES} a pickle index may have"
        )
    data = p.read_bytes()
    try:
        return _DataOnlyUnpickler(io.BytesIO(data), encoding="utf-8").load()
    except UnsafePickleError as err:
        raise UnsafePickleError(f"{p}: {err}") from None
    except MemoryError:
        raise ValueError(
            f"{p}: not a readable pickle: it declares an object larger than memory "
            f"(the file has {size} bytes)"
        ) from None
    except (
        pickle.UnpicklingError,
        EOFError,
        ValueError,
        TypeError,
        IndexError,
        KeyError,
        OverflowError,
        RecursionError,
    ) as err:
        raise ValueError(f"{p}: not a readable pickle: {_short(str(err))}") from None


def iter_pickle_index(
    path: str | Path,
    *,
    images_root: str | Path | None = None,
    session: SessionSpec = None,
    condition: str | None = None,
) -> Iterator[Item | Problem]:
    """Yield the samples of seed 001's index ``{"images": [paths], "control_commands":
    [[throttle, steer], ...]}`` as drive labels (steering, throttle in [-1, 1]).

    A path is used as stored when it exists inside ``images_root`` (default: the pickle's
    folder), else looked up there by file name, as the seed's loader does; nothing outside
    that folder is read, and a symbolic link is refused. A file name that is an integer
    (the seed's ``{rostime}.png``, ns) gives the stamp.
    """
    p = Path(path)
    data = load_data_pickle(p)
    if not isinstance(data, dict) or "images" not in data or "control_commands" not in data:
        raise ValueError(f"{p}: expected a dict with 'images' and 'control_commands'")
    images, commands = data["images"], data["control_commands"]
    if not isinstance(images, list | tuple) or not isinstance(commands, list | tuple):
        raise ValueError(f"{p}: 'images' and 'control_commands' must be lists")
    base = Path(images_root) if images_root is not None else p.parent
    base_abs = Path(os.path.abspath(base))
    if len(images) != len(commands):
        yield Problem(
            str(p),
            "length_mismatch",
            f"{len(images)} images but {len(commands)} commands; the extra entries are skipped",
        )
    for i in range(max(len(images), len(commands))):
        if i >= len(images) or i >= len(commands):
            yield Problem(
                str(p), "missing_label" if i >= len(commands) else "missing_image", f"entry {i}"
            )
            continue
        raw = images[i]
        if isinstance(raw, bytes):
            raw = raw.decode("utf-8", "replace")
        if not isinstance(raw, str):
            yield Problem(
                str(p),
                "bad_record",
                f"images[{i}]: expected a path string, got {type(raw).__name__}",
            )
            continue
        if not raw or "\x00" in raw:
            yield Problem(str(p), "bad_record", f"images[{i}]: not a file name: {_short(raw)}")
            continue
        # Seed 001 stored absolute paths of the recording machine: one under the images
        # folder is used as stored when it exists, any other is looked up by its file name
        # in the folder (as the seed's loader does), so nothing outside the folder is read.
        stored = Path(os.path.normpath(raw)) if Path(raw).is_absolute() else None
        rel: str | Path = Path(raw.replace("\\", "/")).name
        if stored is not None and stored.is_relative_to(base_abs) and stored.is_file():
            rel = stored.relative_to(base_abs)
        cmd = commands[i]
        if not (isinstance(cmd, list | tuple) and len(cmd) == 2):
            yield Problem(
                str(p),
                "bad_label",
                f"control_commands[{i}]: expected [throttle, steer], got {_short(cmd)}",
            )
            continue
        try:
            label = check_label(
                Task.DRIVE,
                {"throttle": cmd[0], "steering": cmd[1]},
                source=f"control_commands[{i}]",
            )
        except LabelError as err:
            yield Problem(str(p), "bad_label", str(err))
            continue
        try:
            img = safe_path(base, rel)
            size = probe_image(img)
        except ImageFileError as err:
            yield Problem(err.path, err.reason, f"{err.detail} (images[{i}])")
            continue
        digits = _ASCII_INT.fullmatch(img.stem) and not img.stem.startswith("-")
        stamp = int(img.stem) / 1e9 if digits and len(img.stem) > 12 else None
        sess = _session_of(session, img, p.parent.resolve().name)
        prov = {"bag": None, "stamp": stamp, "world": None, "condition": condition, "source": raw}
        yield Item(img, label, sess, prov, size, f"{safe_name(sess)}-{i:06d}")


def import_pickle_index(
    path: str | Path,
    writer: DatasetWriter,
    *,
    images_root: str | Path | None = None,
    session: SessionSpec = None,
    condition: str | None = None,
    strict: bool = False,
) -> ImportReport:
    """Import seed 001's pickle index into a drive-task ``writer``; see :func:`iter_pickle_index`."""
    if writer.task is not Task.DRIVE:
        raise ValueError(
            f"seed 001's index holds drive commands; the writer's task is {writer.task.value}"
        )
    report = ImportReport(str(path), "pickle")
    items = iter_pickle_index(path, images_root=images_root, session=session, condition=condition)
    return _drain(items, writer, report, strict)


# ---------------------------------------------------------------------------------------------
# One entry point for the CLI
# ---------------------------------------------------------------------------------------------

FORMATS: dict[str, Task] = {
    "xy": Task.LINE,
    "yolo": Task.BOXES,
    "donkey": Task.DRIVE,
    "pickle": Task.DRIVE,
}


def import_dataset(
    fmt: str,
    sources: Sequence[str | Path],
    out_dir: str | Path,
    *,
    classes: Sequence[str] | None = None,
    val_fraction: float = 0.1,
    test_fraction: float = 0.0,
    salt: str = "edgedrive",
    strict: bool = False,
    overwrite: bool = False,
    jpeg_quality: int = 95,
    condition: str | None = None,
    session: str | None = None,
    **options: Any,
) -> ImportReport:
    """Import one or more sources of format ``fmt`` ('xy', 'yolo', 'donkey', 'pickle') into a new
    dataset at ``out_dir``; returns the merged report. ``options`` go to the format's importer
    (e.g. ``rescale=True`` for xy, ``missing_label='empty'`` for yolo)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown import format {fmt!r}; expected one of: {', '.join(FORMATS)}")
    task = FORMATS[fmt]
    if task is Task.BOXES and classes is None:
        found = read_yolo_classes(sources[0]) if sources else None
        classes = found if found is not None else default_sign_classes()
    importer: Callable[..., ImportReport] = {
        "xy": import_xy_folder,
        "yolo": import_yolo_folder,
        "donkey": import_donkey_tub,
        "pickle": import_pickle_index,
    }[fmt]
    total = ImportReport(", ".join(str(s) for s in sources), fmt)
    read: list[str | Path] = list(sources)
    if fmt == "pickle":  # its images are read from a folder too
        read += [options.get("images_root") or Path(s).parent for s in sources]
    with DatasetWriter(
        out_dir,
        task,
        classes=classes if task is Task.BOXES else None,
        val_fraction=val_fraction,
        test_fraction=test_fraction,
        salt=salt,
        jpeg_quality=jpeg_quality,
        overwrite=overwrite,
        created_by=f"edgedrive dataset import {fmt}",
        sources=read,
    ) as writer:
        for src in sources:
            total.merge(
                importer(
                    src, writer, session=session, condition=condition, strict=strict, **options
                )
            )
        if total.imported == 0:
            # Raised inside the writer: nothing is written, and --out stays as it was.
            raise EmptyImportError(total)
    total.splits = writer.split_counts
    return total
