"""YOLO folders: ``images/`` with ``labels/*.txt`` of ``class cx cy w h`` normalized to [0, 1]."""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

from edgedrive.config import load_yaml
from edgedrive.data.dataset import (
    DatasetWriter,
    ImageFileError,
    LabelError,
    Problem,
    Task,
    UnsafePathError,
    probe_image,
    safe_name,
    safe_path,
)
from edgedrive.data.importers.common import (
    _ASCII_INT,
    ImportReport,
    Item,
    SessionSpec,
    _drain,
    _image_files,
    _session_of,
    _short,
)
from edgedrive.errors import UserError
from edgedrive.signs import match_class_names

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
            raise UserError(f"{p}: larger than {_MAX_LABEL_BYTES} bytes; not a class list")
        if p.suffix in (".yaml", ".yml"):
            # The project's bounded loader: an alias bomb is refused, not expanded.
            data = load_yaml(p) or {}
            names = data.get("names") if isinstance(data, dict) else None
            if isinstance(names, dict):
                try:
                    keys = sorted(int(k) for k in names)
                except (TypeError, ValueError):
                    raise UserError(f"{p}: names: keys must be class indices") from None
                if keys != list(range(len(keys))):
                    raise UserError(f"{p}: names: indices must be 0..{len(keys) - 1}, got {keys}")
                return [str(names[k] if k in names else names[str(k)]) for k in keys]
            if isinstance(names, list):
                return [str(n) for n in names]
            raise UserError(f"{p}: names: expected a list or a mapping of index to name")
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
    """Parse YOLO label lines (normalized) into xyxy boxes in image px; see
    :func:`parse_yolo_label`, which also says how many lines were polygons."""
    return parse_yolo_label(text, size, num_classes, source)[0]


def parse_yolo_label(
    text: str, size: tuple[int, int], num_classes: int, source: str = "labels"
) -> tuple[list[dict[str, float]], int]:
    """Parse a YOLO label file into xyxy boxes in image px and the number of polygon lines.

    A line is a box ``class cx cy w h`` or a segmentation polygon ``class x1 y1 x2 y2 ...``
    (3 points or more, as Roboflow mixes into detection exports), which becomes its bounding
    box. Raises ``LabelError`` naming the line: ``bad_label_line``/``unknown_class``/``outside``
    cases are told apart by :func:`_label_reason`.
    """
    w, h = size
    boxes: list[dict[str, float]] = []
    polygons = 0
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = line.split()
        is_polygon = len(parts) >= 7 and len(parts) % 2 == 1
        if len(parts) != 5 and not is_polygon:
            raise LabelError(
                f"{source}:{n}: expected 'class cx cy w h' or a polygon 'class x1 y1 x2 y2 x3 "
                f"y3 ...', got {_short(line)}"
            )
        # ASCII only: int() and float() also read other scripts' digits and '1_000'.
        if not (_ASCII_INT.fullmatch(parts[0]) and all(map(_ASCII_FLOAT.fullmatch, parts[1:]))):
            raise LabelError(
                f"{source}:{n}: expected an integer class and {len(parts) - 1} numbers (ASCII "
                f"digits), got {_short(line)}"
            )
        cls = int(parts[0])
        values = [float(v) for v in parts[1:]]
        if not all(math.isfinite(v) for v in values):
            raise LabelError(f"{source}:{n}: expected finite numbers, got {_short(line)}")
        if is_polygon:
            xs, ys = values[0::2], values[1::2]
            x1, y1, x2, y2 = min(xs), min(ys), max(xs), max(ys)
            if x2 <= x1 or y2 <= y1:
                raise LabelError(f"{source}:{n}: the polygon has no area, got {_short(line)}")
        else:
            cx, cy, bw, bh = values
            if bw <= 0 or bh <= 0:
                raise LabelError(f"{source}:{n}: expected w, h > 0, got {_short(line)}")
            x1, y1, x2, y2 = cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2
        if not 0 <= cls < num_classes:
            raise LabelError(f"{source}:{n}: unknown class {cls} (there are {num_classes} classes)")
        tol = _YOLO_TOLERANCE
        if x1 < -tol or y1 < -tol or x2 > 1 + tol or y2 > 1 + tol:
            raise LabelError(
                f"{source}:{n}: {'polygon' if is_polygon else 'box'} {_short(line)} is outside "
                "the image (normalized [0, 1])"
            )
        polygons += is_polygon
        boxes.append(
            {
                "class_id": cls,
                "x1": max(0.0, x1) * w,
                "y1": max(0.0, y1) * h,
                "x2": min(1.0, x2) * w,
                "y2": min(1.0, y2) * h,
            }
        )
    return boxes, polygons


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
    class_map: Mapping[int, int | None] | None = None,
) -> Iterator[Item | Problem]:
    """Yield the samples of a YOLO folder (``images/**`` with ``labels/**.txt`` of the same
    relative name, or labels beside the images). An image without a label file is a problem
    ``missing_label`` unless ``missing_label="empty"`` (then it is a negative image); an empty
    label file is always a negative image. Session defaults to the folder's name.

    ``classes`` are the folder's class names (what its class ids index). ``class_map``, if
    given, renumbers them (folder id -> dataset id); a box whose class maps to None is left
    out of its image, which is kept, and the item names it in ``dropped_boxes``.
    """
    if missing_label not in ("skip", "empty"):
        raise UserError(f"missing_label must be 'skip' or 'empty' (got {missing_label!r})")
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
                boxes, polygons = parse_yolo_label(
                    lbl.read_text(encoding="utf-8"), size, len(classes), str(lbl)
                )
            except LabelError as err:
                yield Problem(str(lbl), _label_reason(str(err)), str(err))
                continue
            except UnicodeDecodeError as err:
                yield Problem(str(lbl), "bad_label_line", f"not UTF-8 text: {err}")
                continue
        elif missing_label == "empty":
            boxes, polygons = [], 0
        else:
            yield Problem(str(img), "missing_label", f"no label file {lbl}")
            continue
        sess = _session_of(session, img, root.resolve().name)
        rel = img.relative_to(root).as_posix()
        prov = {"bag": None, "stamp": None, "world": None, "condition": condition, "source": rel}
        sid = f"{safe_name(sess)}-{safe_name(img.relative_to(root).with_suffix('').as_posix())}"
        dropped: list[str] = []
        if class_map is not None:
            kept = []
            for b in boxes:
                new_id = class_map.get(int(b["class_id"]))
                if new_id is None:
                    dropped.append(str(classes[int(b["class_id"])]))
                else:
                    kept.append({**b, "class_id": new_id})
            boxes = kept
        yield Item(
            img, {"boxes": boxes}, sess, prov, size, sid, polygons=polygons, dropped_boxes=dropped
        )


def import_yolo_folder(
    src: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    missing_label: str = "skip",
    strict: bool = False,
    names: Sequence[str] | None = None,
    by_name: bool = False,
) -> ImportReport:
    """Import a YOLO folder into a boxes-task ``writer``.

    ``names`` are the folder's class names (default: its data.yaml / classes.txt, if any).
    Without ``by_name`` they must equal ``writer.classes`` (a renumbered class list would
    silently relabel every box). With ``by_name`` each name is matched to the writer's class
    of the same name (case, spaces and dashes aside), so another order is renumbered; a name
    that matches none is reported in the summary, and its boxes are left out of their images
    (the images are kept) and counted.
    """
    if writer.task is not Task.BOXES:
        raise UserError(f"YOLO folders hold boxes; the writer's task is {writer.task.value}")
    found = list(names) if names is not None else read_yolo_classes(src)
    report = ImportReport(str(src), "yolo")
    class_map: dict[int, int | None] | None = None
    if found is not None and by_name:
        class_map = match_class_names(found, writer.classes)
        unknown = [found[i] for i, j in class_map.items() if j is None]
        if unknown:
            report.notes.append(
                f"{src}: class name(s) {', '.join(map(repr, unknown))} match none of the "
                f"dataset's classes ({', '.join(writer.classes)}): their boxes are left out "
                "(the images are kept); rename them in data.yaml to keep them"
            )
    elif found is not None and list(found) != list(writer.classes):
        raise UserError(
            f"{src}: the folder's classes {found} differ from the dataset's {writer.classes}"
        )
    items = iter_yolo_folder(
        src,
        found if found is not None else writer.classes,
        session=session,
        condition=condition,
        missing_label=missing_label,
        class_map=class_map,
    )
    return _drain(items, writer, report, strict)
