"""What the labelling app labels: the frames of an image folder, a dataset or a bag.

Every source lists its frames as :class:`Item` objects up front; the page addresses a frame by
its index in that list, never by a path, so no request can name a file. Files are opened only
through :func:`edgedrive.data.dataset.safe_path` below the source's root (a symbolic link or a
path leaving the root is listed as a problem, never read). A file that is not a readable image
(corrupt, truncated, not an image at all) is listed with its reason and skipped: at listing
when its header already fails, else when it is first loaded.

Point mode works on the OriginBot camera frame, 960x544 px, whose crop rows 160..384 become the
dataset image (``crop_top`` = 160), or on frames that already are the 960x224 crop
(``crop_top`` = 0). Pixel coordinates are image px, x right, y down.
"""

from __future__ import annotations

import os
import threading
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.contract import CROP_HEIGHT, CROP_TOP, CROP_WIDTH, FRAME_HEIGHT, FRAME_WIDTH
from edgedrive.data.dataset import (
    IMAGE_EXTENSIONS,
    Dataset,
    ImageFileError,
    Problem,
    UnsafePathError,
    image_header_size,
    is_dataset_dir,
    probe_image,
    read_image_bgr,
    safe_path,
)
from edgedrive.errors import UserError


@dataclass(slots=True)
class Item:
    """One frame to label. ``key`` is stable across runs (the log refers to it); ``name`` is
    what the page shows; ``prelabel`` is set by :mod:`edgedrive.label.prelabels`."""

    key: str
    name: str
    session: str
    provenance: dict[str, Any] = field(default_factory=dict)
    size: tuple[int, int] | None = None  # (width, height) px, when known from the header
    prelabel: dict[str, Any] | None = None
    bad: str | None = None  # reason, once loading failed


def line_crop_top(size: tuple[int, int]) -> int | None:
    """The first crop row of a frame of ``size`` (w, h px) in point mode: 160 for the 960x544
    camera frame, 0 for a frame that is already the 960x224 crop, None for any other size."""
    if size == (FRAME_WIDTH, FRAME_HEIGHT):
        return CROP_TOP
    if size == (CROP_WIDTH, CROP_HEIGHT):
        return 0
    return None


class Source:
    """Frames to label. Subclasses fill ``items`` and implement :meth:`_read`."""

    kind = "source"

    def __init__(self, root: Path) -> None:
        self.root = root
        self.items: list[Item] = []
        self.problems: list[Problem] = []
        self.ignored: Counter[str] = Counter()  # files that are not images, by extension
        self._lock = threading.Lock()

    def describe(self) -> str:
        return f"{self.kind} {self.root}"

    def _read(self, item: Item) -> np.ndarray:
        raise NotImplementedError

    def load(self, item: Item) -> np.ndarray:
        """The frame as BGR uint8 HxWx3; raises :class:`ImageFileError` (and marks the item
        bad, listing it under ``problems``)."""
        if item.bad:
            with self._lock:  # the detail it was listed with (a wrong size says the size wanted)
                why = next((p.detail for p in self.problems if p.file == item.name), None)
            raise ImageFileError(item.name, item.bad, why or "listed under problems")
        try:
            return self._read(item)
        except ImageFileError as err:
            with self._lock:
                if item.bad is None:
                    item.bad = err.reason
                    self.problems.append(Problem(item.name, err.reason, err.detail))
            raise

    def encoded(self, item: Item) -> tuple[bytes, str] | None:
        """The frame's own encoded bytes and media type, to serve as they are (no re-encoding,
        so the page shows the very pixels labelled), or None. Call after :meth:`load`."""
        return None

    def mark_bad(self, item: Item, reason: str, detail: str) -> None:
        with self._lock:
            if item.bad is None:
                item.bad = reason
                self.problems.append(Problem(item.name, reason, detail))


class FolderSource(Source):
    """Every .jpg/.jpeg/.png below ``root`` (sorted); a file's session is its sub-folder's
    path, or the folder's own name for files at the top."""

    kind = "folder"

    def __init__(self, root: str | Path) -> None:
        super().__init__(Path(root))
        if not self.root.is_dir():
            raise UserError(f"{self.root}: not a folder")
        for base, dirs, files in os.walk(self.root):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            for name in sorted(files):
                if name.startswith("."):
                    continue
                rel = Path(base, name).relative_to(self.root).as_posix()
                if not _utf8(rel):  # the page, the store and JSON all need a text name
                    shown = os.fsencode(rel).decode("utf-8", "backslashreplace")
                    self.problems.append(
                        Problem(shown, "bad_name", "the file name is not UTF-8; rename it")
                    )
                    continue
                if Path(name).suffix.lower() not in IMAGE_EXTENSIONS:
                    self.ignored[Path(name).suffix.lower() or "(none)"] += 1
                    continue
                self._add(rel)
            # Linked folders are not walked (os.walk does not follow them); say so.
            for d in list(dirs):
                if Path(base, d).is_symlink():
                    self.problems.append(
                        Problem(
                            Path(base, d).relative_to(self.root).as_posix(),
                            "symlink",
                            "a symbolic link to a folder; not read",
                        )
                    )

    def _add(self, rel: str) -> None:
        try:
            path = safe_path(self.root, rel)
            size = image_header_size(path)
        except ImageFileError as err:  # UnsafePathError too
            self.problems.append(Problem(rel, err.reason, err.detail))
            return
        parent = Path(rel).parent.as_posix()
        session = parent if parent != "." else (self.root.resolve().name or "folder")
        self.items.append(
            Item(key=rel, name=rel, session=session, provenance={"source": rel}, size=size)
        )

    def path_of(self, item: Item) -> Path:
        return safe_path(self.root, item.key)

    def encoded(self, item: Item) -> tuple[bytes, str] | None:
        return _file_bytes(self.path_of(item))

    def _read(self, item: Item) -> np.ndarray:
        path = self.path_of(item)
        probe_image(path)  # PIL refuses a truncated JPEG that OpenCV would fill with grey
        return read_image_bgr(path)


class DatasetSource(Source):
    """The samples of an edgedrive dataset (its labels are available as pre-labels)."""

    kind = "dataset"

    def __init__(self, root: str | Path) -> None:
        super().__init__(Path(root))
        self.dataset = Dataset.open(self.root)
        self._samples = {}
        for s in self.dataset.samples:
            prov = {k: v for k, v in s.provenance.items() if v is not None}
            prov["source"] = f"{self.root.name}:{s.id}"
            self.items.append(
                Item(
                    key=s.id,
                    name=s.image,
                    session=s.session,
                    provenance=prov,
                    size=(s.width, s.height) if s.width and s.height else self.dataset.image_size,
                )
            )
            self._samples[s.id] = s

    def sample(self, item: Item) -> Any:
        return self._samples[item.key]

    def encoded(self, item: Item) -> tuple[bytes, str] | None:
        return _file_bytes(self.dataset.image_path(self._samples[item.key]))

    def _read(self, item: Item) -> np.ndarray:
        s = self._samples[item.key]
        probe_image(self.dataset.image_path(s))
        return self.dataset.load_image(s)


def _utf8(name: str) -> bool:
    """Whether ``name`` (as os.walk gives it, undecodable bytes as surrogates) is valid UTF-8."""
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _file_bytes(path: Path) -> tuple[bytes, str] | None:
    kind = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}.get(
        path.suffix.lower()
    )
    return (path.read_bytes(), kind) if kind else None


def open_source(source: str | Path) -> Source:
    """A folder of images or an edgedrive dataset (a bag is :mod:`edgedrive.label.bag_source`)."""
    p = Path(source)
    if not p.exists():
        raise UserError(f"{p}: no such file or folder")
    if is_dataset_dir(p):
        return DatasetSource(p)
    from edgedrive.label.bag_source import BagSource, is_bag

    if is_bag(p):
        return BagSource(p)
    if p.is_dir():
        return FolderSource(p)
    raise UserError(
        f"{p}: expected an image folder, an edgedrive dataset (dataset.json) or a rosbag2 "
        "recording (metadata.yaml or .mcap)"
    )


__all__ = [
    "DatasetSource",
    "FolderSource",
    "ImageFileError",
    "Item",
    "Source",
    "UnsafePathError",
    "line_crop_top",
    "open_source",
]
