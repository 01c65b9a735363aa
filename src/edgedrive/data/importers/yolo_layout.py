"""A YOLO dataset root as Ultralytics and Roboflow export it: ``data.yaml`` names the splits.

::

    ROOT/data.yaml          train: ../train/images, val: ../valid/images, test: ../test/images,
                            names: [...] (a list, or {index: name}); optionally path: ROOT
    ROOT/train/images/*.jpg with ROOT/train/labels/*.txt, and so on for valid/ and test/

Each split's path (one path or a list) is resolved as Ultralytics resolves it: relative to the
dataset root (``path:``, itself relative to the yaml's folder, else the yaml's folder), and,
when that is not found and the path starts with ``../``, without that ``../`` (Roboflow writes
``../train/images`` for ``ROOT/train/images``). Nothing outside ROOT is read: a path that
resolves outside it is reported, never opened. Each split folder becomes one session, kept in
its split.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from edgedrive.config import load_yaml
from edgedrive.data.dataset import UnsafePathError, safe_path
from edgedrive.data.importers.yolo import _MAX_LABEL_BYTES, read_yolo_classes
from edgedrive.errors import UserError

LAYOUT_FILES = ("data.yaml", "dataset.yaml")
# data.yaml's split keys and the dataset split each fills ("valid" is the folder's usual name).
SPLIT_KEYS: dict[str, str] = {"train": "train", "val": "val", "valid": "val", "test": "test"}


@dataclass(frozen=True)
class YoloSplit:
    """One split folder named by data.yaml: ``folder`` holds ``images/`` and ``labels/`` (or
    the images with their labels beside them)."""

    split: str  # train, val or test
    folder: Path
    session: str
    given: str  # the path as data.yaml writes it


@dataclass
class YoloLayout:
    """What a data.yaml says: its class names, the split folders found, and notes for the user
    (a split not found, a ``path:`` from another machine)."""

    yaml: Path
    names: list[str] | None
    splits: list[YoloSplit] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def read_yolo_layout(src: str | Path) -> YoloLayout | None:
    """The splits of a YOLO root's data.yaml; None when ``src`` has no data.yaml naming any.

    Raises ``ValueError`` for a data.yaml that cannot be used (a split path that is not text,
    two splits naming one folder).
    """
    root = Path(src)
    yml = next((safe_path(root, n) for n in LAYOUT_FILES if safe_path(root, n).is_file()), None)
    if yml is None:
        return None
    if yml.stat().st_size > _MAX_LABEL_BYTES:
        raise UserError(f"{yml}: larger than {_MAX_LABEL_BYTES} bytes; not a dataset file")
    data = load_yaml(yml)
    if not isinstance(data, dict) or not any(k in data for k in SPLIT_KEYS):
        return None
    layout = YoloLayout(yml, read_yolo_classes(root))
    base = _dataset_root(root, yml, data.get("path"), layout.notes)
    seen: dict[Path, str] = {}
    for key, split in SPLIT_KEYS.items():
        value = data.get(key)
        if value is None:
            continue
        given = value if isinstance(value, list) else [value]
        for g in given:
            if not isinstance(g, str) or not g.strip():
                raise UserError(
                    f"{yml}: {key}: expected a folder path or a list of them, got {g!r}"
                )
            folder = _resolve(root, base, g, f"{yml.name}: {key}: {g}", layout.notes)
            if folder is None:
                continue
            yolo_root = folder.parent if folder.name == "images" else folder
            if yolo_root in seen:
                raise UserError(
                    f"{yml}: {seen[yolo_root]} and {key} both name {yolo_root}; a folder's "
                    "images can be in one split only"
                )
            seen[yolo_root] = key
            rel = yolo_root.relative_to(root).as_posix()
            session = root.resolve().name if rel == "." else f"{root.resolve().name}/{rel}"
            layout.splits.append(YoloSplit(split, yolo_root, session, g))
    return layout


def _inside(root: Path, path: Path) -> Path | None:
    """``path`` normalized, when it lies inside ``root`` (by its name; nothing is opened)."""
    abs_root = Path(os.path.abspath(root))
    abs_path = Path(os.path.normpath(os.path.join(abs_root, path)))
    if abs_path == abs_root or abs_root in abs_path.parents:
        return abs_path
    return None


def _dataset_root(root: Path, yml: Path, given: object, notes: list[str]) -> Path:
    """The folder the split paths are relative to: ``path:`` when it lies inside ROOT, else
    the yaml's folder (a ``path:`` elsewhere is usually the machine the export was made on)."""
    if given is None or given == "":
        return Path(os.path.abspath(root))
    if not isinstance(given, str):
        raise UserError(f"{yml}: path: expected a folder path, got {given!r}")
    found = _inside(root, yml.parent / given)
    if found is None:
        notes.append(
            f"{yml.name}: path: {given} is not inside {root} (made on another machine?); "
            f"the splits are read relative to {root}"
        )
        return Path(os.path.abspath(root))
    return found


def _resolve(root: Path, base: Path, given: str, where: str, notes: list[str]) -> Path | None:
    """The split folder ``given`` names, or None (with a note saying why)."""
    tries = [Path(given) if os.path.isabs(given) else base / given]
    if given.startswith("../"):
        tries.append(base / given[3:])
    refused = []
    for cand in tries:
        inside = _inside(root, cand)
        if inside is None:
            refused.append(str(cand))
            continue
        try:
            path = safe_path(root, inside.relative_to(Path(os.path.abspath(root))))
        except UnsafePathError as err:
            notes.append(f"{where}: {err.reason}: {err.detail}; that split is not read")
            return None
        if path.is_dir():
            return path
        if path.is_file():
            notes.append(
                f"{where}: a list file of image paths, which edgedrive does not read; name "
                "the images folder instead"
            )
            return None
    tried = [str(c) for c in tries if str(c) not in refused]
    if tried:
        notes.append(f"{where}: not found (looked for {', '.join(tried)}); that split is empty")
    else:
        notes.append(f"{where}: {', '.join(refused)} lies outside {root} and is not read")
    return None
