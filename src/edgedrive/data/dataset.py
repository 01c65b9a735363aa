"""The edgedrive dataset format (version 1): writer, reader and session-level splits.

One directory holds one dataset of one task (``line``, ``drive`` or ``boxes``)::

    <dataset>/dataset.json                 header (format, version, task, classes, image size, ...)
    <dataset>/samples.jsonl                one JSON object per line, one line per sample
    <dataset>/images/<session>/<id>.jpg

The full specification is ``docs/dataset-format.md``. Splits are assigned per *session* (a recording
session or episode) with a salted SHA-256 of the session name, never per frame, so near-duplicate or
augmented frames of one session can never straddle train and validation (seed 001's leak), adding a
session never moves another, and the result does not depend on Python's ``hash()`` seed.

Pixel coordinates are image pixels, x right, y down, continuous (a label may lie anywhere in
``[0, width] x [0, height]``). This module is robot-side code: it does not import torch.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
import stat
import warnings
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import cv2
import numpy as np
from PIL import Image as PILImage
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from edgedrive import __version__
from edgedrive.config import StrictModel, format_validation_error, parse_choice
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH, crop_to_norm
from edgedrive.outputs import ExistingOutput, OutputSwap

FORMAT_NAME = "edgedrive-dataset"
FORMAT_VERSION = 1
HEADER_FILE = "dataset.json"
SAMPLES_FILE = "samples.jsonl"
IMAGES_DIR = "images"
# Every on-disk path is built from these templates (relative to the dataset directory).
IMAGE_PATH_TEMPLATE = IMAGES_DIR + "/{session_dir}/{id}{ext}"
SPLITS: tuple[str, ...] = ("train", "val", "test")
IMAGE_EXTENSIONS: tuple[str, ...] = (".jpg", ".jpeg", ".png")
DEFAULT_JPEG_QUALITY = 95
DEFAULT_SALT = "edgedrive"
# What a dataset folder is made of, including the leftovers of an unfinished one.
_DATASET_ENTRIES: tuple[str, ...] = (
    HEADER_FILE,
    SAMPLES_FILE,
    IMAGES_DIR,
    SAMPLES_FILE + ".partial",
    HEADER_FILE + ".partial",
)
_MAX_HEADER_BYTES = 16 * 1024 * 1024  # dataset.json is a few hundred bytes
# The size every line-task image has: the image *is* the seed's crop.
LINE_IMAGE_SIZE: tuple[int, int] = (CROP_WIDTH, CROP_HEIGHT)


class Task(StrEnum):
    """The three label kinds a dataset can hold."""

    LINE = "line"
    DRIVE = "drive"
    BOXES = "boxes"

    @classmethod
    def parse(cls, value: str | Task) -> Task:
        """Parse a task name; the error lists the allowed values."""
        return parse_choice(cls, value, "task")


class DatasetError(ValueError):
    """A dataset on disk is invalid; the message names the file (and line, field) and why."""


class LabelError(ValueError):
    """A label does not fit its task or its image; the message says which field and why."""


class DuplicateIdError(ValueError):
    """A sample id was added twice to one dataset."""


class ImageFileError(ValueError):
    """An image file is missing, unreadable, corrupt or truncated; ``reason`` is a short code."""

    def __init__(self, path: str | Path, reason: str, detail: str) -> None:
        super().__init__(f"{path}: {reason}: {detail}")
        self.path = str(path)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True, slots=True)
class Problem:
    """One offending file (or line of a file) with a short reason code and a human detail."""

    file: str
    reason: str
    detail: str = ""
    line: int | None = None

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line is not None else self.file
        return (
            f"{where}: {self.reason}: {self.detail}" if self.detail else f"{where}: {self.reason}"
        )


class JSONNestingError(ValueError):
    """JSON nested deeper than Python's parser can follow (it raises RecursionError)."""


def load_json(text: str | bytes) -> Any:
    """``json.loads``, with nesting too deep for Python (``[`` 100,000 times) raised as
    :class:`JSONNestingError`, a ``ValueError`` like every other malformed JSON."""
    try:
        return json.loads(text)
    except RecursionError:
        raise JSONNestingError(
            "not valid JSON: arrays or objects nested too deeply to read"
        ) from None


def default_sign_classes() -> list[str]:
    """The 10 sign classes of seed 002, in order, from :mod:`edgedrive.signs`."""
    from edgedrive.signs import SIGN_CLASSES  # imported late: the module is owned elsewhere

    return list(SIGN_CLASSES)


# --------------------------------------------------------------------------------------------
# Schema (pydantic, strict: unknown keys and NaN/inf are errors, strings are not numbers)
# --------------------------------------------------------------------------------------------


class _Strict(StrictModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class LineLabel(_Strict):
    """A guide-line point in crop pixels (x right, y down) of the 960x224 crop."""

    x: float
    y: float


class DriveLabel(_Strict):
    """A driving command: steering/throttle in [-1, 1] and/or a Twist (m/s, rad/s).

    steering > 0 turns left (counter-clockwise, REP 103), throttle > 0 drives forward.
    """

    steering: float | None = Field(default=None, ge=-1.0, le=1.0)
    throttle: float | None = Field(default=None, ge=-1.0, le=1.0)
    linear_x: float | None = None
    angular_z: float | None = None

    @model_validator(mode="after")
    def _pairs(self) -> DriveLabel:
        car = (self.steering is not None, self.throttle is not None)
        twist = (self.linear_x is not None, self.angular_z is not None)
        if car[0] != car[1]:
            raise ValueError("steering and throttle must be given together")
        if twist[0] != twist[1]:
            raise ValueError("linear_x and angular_z must be given together")
        if not (car[0] or twist[0]):
            raise ValueError("expected steering+throttle and/or linear_x+angular_z")
        return self


class BoxLabel(_Strict):
    """One box: class index into the dataset's ``classes`` and corners in image px (xyxy)."""

    class_id: int = Field(ge=0)
    x1: float
    y1: float
    x2: float
    y2: float

    @model_validator(mode="after")
    def _ordered(self) -> BoxLabel:
        if not (self.x2 > self.x1 and self.y2 > self.y1):
            raise ValueError(
                f"expected x1 < x2 and y1 < y2 (got {self.x1}, {self.y1}, {self.x2}, {self.y2})"
            )
        return self


class BoxesLabel(_Strict):
    """All boxes of one image (an empty list is a negative image)."""

    boxes: list[BoxLabel]


_LABEL_MODELS: dict[Task, type[_Strict]] = {
    Task.LINE: LineLabel,
    Task.DRIVE: DriveLabel,
    Task.BOXES: BoxesLabel,
}


class Provenance(BaseModel):
    """Where a frame came from. Known keys may be null; extra keys (JSON values) are kept."""

    model_config = ConfigDict(extra="allow", strict=True, frozen=True, allow_inf_nan=False)

    bag: str | None = None
    stamp: float | None = None  # s; bag/log time of the frame
    world: str | None = None
    condition: str | None = None


class SampleRecord(_Strict):
    """One line of samples.jsonl (the label is checked separately, against the task)."""

    id: str = Field(min_length=1)
    image: str = Field(min_length=1)
    session: str = Field(min_length=1)
    split: Literal["train", "val", "test"]
    provenance: Provenance = Provenance()
    label: dict[str, Any]
    width: int | None = Field(default=None, gt=0)
    height: int | None = Field(default=None, gt=0)


class Header(BaseModel):
    """dataset.json. Unknown keys are kept and ignored (a new *required* key bumps the version)."""

    model_config = ConfigDict(extra="allow", strict=True, frozen=True)

    format: str
    version: int
    task: Literal["line", "drive", "boxes"]
    classes: list[str] = []
    image_size: list[int] | None = Field(default=None, min_length=2, max_length=2)
    created_by: str = ""
    notes: str = ""


# --------------------------------------------------------------------------------------------
# Labels
# --------------------------------------------------------------------------------------------


def check_label(
    task: Task | str,
    label: Mapping[str, Any],
    size: tuple[int, int] | None = None,
    num_classes: int | None = None,
    source: str = "label",
) -> dict[str, Any]:
    """Validate ``label`` for ``task`` and return it normalized (floats, no null keys).

    ``size`` is the image (width, height) in px; points and boxes must lie inside
    ``[0, width] x [0, height]``. ``num_classes`` bounds ``class_id``. Raises :class:`LabelError`.
    """
    task = Task.parse(task)
    if not isinstance(label, Mapping):
        raise LabelError(f"{source}: expected a JSON object, got {type(label).__name__}")
    try:
        model = _LABEL_MODELS[task].model_validate(dict(label))
    except ValidationError as err:
        raise LabelError(format_validation_error(source, err)) from None
    out = model.model_dump(exclude_none=True)
    if task is Task.LINE and size is not None:
        w, h = size
        if not (0.0 <= out["x"] <= w and 0.0 <= out["y"] <= h):
            raise LabelError(
                f"{source}: point ({out['x']}, {out['y']}) is outside the {w}x{h} image"
            )
    if task is Task.BOXES:
        for i, box in enumerate(out["boxes"]):
            if num_classes is not None and box["class_id"] >= num_classes:
                raise LabelError(
                    f"{source}: boxes[{i}].class_id: unknown class {box['class_id']} "
                    f"(the dataset has {num_classes} classes, 0..{num_classes - 1})"
                )
            if size is not None:
                w, h = size
                if not (
                    box["x1"] >= 0.0 and box["y1"] >= 0.0 and box["x2"] <= w and box["y2"] <= h
                ):
                    raise LabelError(
                        f"{source}: boxes[{i}]: ({box['x1']}, {box['y1']}, {box['x2']}, "
                        f"{box['y2']}) is outside the {w}x{h} image"
                    )
    return out


def line_target(label: Mapping[str, Any]) -> tuple[float, float]:
    """The normalized network target (xn, yn) of a line label (seed 000's get_x/get_y)."""
    return crop_to_norm(float(label["x"]), float(label["y"]))


# --------------------------------------------------------------------------------------------
# Splits
# --------------------------------------------------------------------------------------------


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


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(name: str) -> str:
    """A file-system-safe form of a session or id (``[A-Za-z0-9._-]``; other runs become '_')."""
    s = _UNSAFE.sub("_", name).strip("._") or "_"
    return s[:120]


# --------------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------------


class UnsafePathError(ImageFileError):
    """A path leaves its root (``outside_root``) or goes through a symbolic link
    (``symlink``). An :class:`ImageFileError`, so every reader that counts bad image files with
    their reason counts these too."""


def safe_path(root: str | Path, rel: str | Path, *, follow_symlinks: bool = False) -> Path:
    """``root / rel`` normalized, checked to stay inside ``root``; raises
    :class:`UnsafePathError`. Open the path it returns, not your own join.

    ``rel`` is relative to ``root`` (an absolute path is accepted only when it lies under
    ``root``, e.g. from a directory listing). A path that climbs out of ``root`` (``..``, an
    absolute path elsewhere) is ``outside_root``; a name the OS cannot use (a NUL byte) is
    ``bad_path``. A symbolic link below ``root`` is refused as ``symlink`` (it may point
    anywhere: a dataset's "image" could be /etc/passwd); with ``follow_symlinks`` it is
    followed only while the resolved path stays inside the resolved ``root``. ``root`` itself
    may be a link: it is what the user named. Every reader of source files goes through here.
    """
    base = Path(root)
    path = base / rel
    abs_base, abs_path = Path(os.path.abspath(base)), Path(os.path.abspath(path))
    if abs_path != abs_base and abs_base not in abs_path.parents:
        raise UnsafePathError(path, "outside_root", f"{str(rel)!r} leaves {base}")
    cur = abs_base
    for part in abs_path.relative_to(abs_base).parts:
        cur = cur / part
        try:
            st = os.lstat(cur)
        except (FileNotFoundError, NotADirectoryError):
            break  # nothing below exists: the caller reports the missing file
        except (OSError, ValueError) as err:  # a NUL byte, a name too long, ...
            raise UnsafePathError(path, "bad_path", f"not a usable path: {err}") from None
        if not stat.S_ISLNK(st.st_mode):
            continue
        if not follow_symlinks:
            raise UnsafePathError(
                path, "symlink", f"{cur} is a symbolic link to {os.readlink(cur)}"
            )
        real, real_base = Path(os.path.realpath(path)), Path(os.path.realpath(base))
        if real != real_base and real_base not in real.parents:
            raise UnsafePathError(path, "outside_root", f"{cur} links outside {base}")
        break
    return Path(os.path.normpath(path))


# The most pixels an image may declare: 8K video is 33 MP; a 200-byte PNG can declare 900 MP
# (a decompression bomb: gigabytes when decoded), so the header is checked before decoding.
MAX_IMAGE_PIXELS = 50_000_000


def _check_pixels(p: Path, width: int, height: int) -> None:
    if width * height > MAX_IMAGE_PIXELS:
        raise ImageFileError(
            p,
            "image_too_large",
            f"declares {width}x{height} px, more than the {MAX_IMAGE_PIXELS} px edgedrive "
            "decodes (a decompression bomb, or not a camera frame)",
        )


def _open_pil(p: Path | io.BytesIO, name: Path) -> PILImage.Image:
    """PIL's ``Image.open`` (reads the header only), with the pixel limit checked."""
    try:
        with warnings.catch_warnings():
            # Our own, lower limit applies below; PIL's warning would only be noise.
            warnings.simplefilter("ignore", PILImage.DecompressionBombWarning)
            im = PILImage.open(p)
    except PILImage.DecompressionBombError as err:
        raise ImageFileError(name, "image_too_large", str(err)) from None
    except (OSError, SyntaxError, ValueError) as err:  # header unreadable: not an image
        raise ImageFileError(name, "corrupt_image", str(err) or type(err).__name__) from None
    try:
        _check_pixels(name, int(im.width), int(im.height))
    except ImageFileError:
        im.close()
        raise
    return im


def image_header_size(path: str | Path) -> tuple[int, int]:
    """The (width, height) px an image file's header declares, without decoding the pixels.

    Raises :class:`ImageFileError` (``missing_image``, ``corrupt_image``, ``image_too_large``).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageFileError(p, "missing_image", "file not found")
    with _open_pil(p, p) as im:
        return int(im.width), int(im.height)


def probe_image(path: str | Path) -> tuple[int, int]:
    """Fully decode an image file and return its (width, height) in px.

    Raises :class:`ImageFileError` with reason ``missing_image``, ``corrupt_image``,
    ``truncated_image`` or ``image_too_large`` (over :data:`MAX_IMAGE_PIXELS`, checked from the
    header before decoding). PIL is used because it refuses truncated JPEGs (OpenCV decodes
    them with a grey tail and only a warning).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageFileError(p, "missing_image", "file not found")
    im = _open_pil(p, p)
    try:
        with im:
            im.load()
            return int(im.width), int(im.height)
    except OSError as err:
        msg = str(err)
        reason = "truncated_image" if "truncated" in msg.lower() else "corrupt_image"
        raise ImageFileError(p, reason, msg) from None
    except (SyntaxError, ValueError) as err:  # PIL raises these for some malformed streams
        raise ImageFileError(p, "corrupt_image", str(err)) from None


def read_image_bgr(path: str | Path) -> np.ndarray:
    """Read an image as BGR uint8 HxWx3 with OpenCV; raises :class:`ImageFileError`.

    The header's size is checked against :data:`MAX_IMAGE_PIXELS` before decoding (OpenCV's
    own limit is 2^30 px, gigabytes of memory).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageFileError(p, "missing_image", "file not found")
    data = np.fromfile(p, dtype=np.uint8)
    if data.size:
        _open_pil(io.BytesIO(data.tobytes()), p).close()
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise ImageFileError(p, "corrupt_image", "OpenCV could not decode it")
    return img


def _as_bgr(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError(
            f"image must be a uint8 numpy array (got {getattr(image, 'dtype', type(image))})"
        )
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3)):
        return image
    raise ValueError(f"image must be HxW or HxWx3 (BGR), got shape {image.shape}")


def dataset_listing(root: str | Path) -> tuple[set[str], set[str]] | None:
    """(files, folders) of a dataset written before output markers existed, from its own
    index: dataset.json, samples.jsonl (or the .partial of an unfinished one) and the images
    they name; None when ``root`` holds no dataset. Anything else in ``root`` is foreign."""
    base = Path(root)
    files = {n for n in _DATASET_ENTRIES if n != IMAGES_DIR and (base / n).is_file()}
    if not files:
        return None
    dirs = {IMAGES_DIR}
    for index in (SAMPLES_FILE, SAMPLES_FILE + ".partial"):
        if index not in files:
            continue
        with (base / index).open(encoding="utf-8", errors="replace") as f:
            for line in f:
                try:
                    rel = load_json(line).get("image")
                except (ValueError, AttributeError):
                    continue  # an unreadable line names no file
                if not isinstance(rel, str):
                    continue
                pp = PurePosixPath(rel)
                if pp.is_absolute() or ".." in pp.parts or len(pp.parts) < 2:
                    continue
                files.add(pp.as_posix())
                dirs.update(p.as_posix() for p in pp.parents if p.parts)
    return files, dirs


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


class DatasetWriter:
    """Writes a version-1 dataset: images under images/<session>/, one index line per sample.

    Each session's split is fixed on its first sample by :func:`split_for_session` (or
    ``split_overrides``). ``image_size`` (width, height px), if given, is enforced for every
    image; the line task always requires the 960x224 crop. Nothing is dropped: a bad label or
    image raises (:class:`LabelError`, :class:`DuplicateIdError`, ``ValueError``) and the caller
    counts it. Everything is written into a hidden sibling folder of ``out_dir``; ``close()``
    writes dataset.json and moves the dataset in, ``abort()`` (or an exception inside a ``with``
    block) deletes it, leaving ``out_dir`` as it was. ``sources`` (the folders or files read)
    may not overlap ``out_dir``; ``overwrite`` replaces only an earlier dataset, never
    foreign files (:func:`edgedrive.outputs.check_output_dir`).
    """

    def __init__(
        self,
        out_dir: str | Path,
        task: Task | str,
        classes: Sequence[str] | None = None,
        image_size: tuple[int, int] | None = None,
        val_fraction: float = 0.1,
        test_fraction: float = 0.0,
        salt: str = DEFAULT_SALT,
        *,
        jpeg_quality: int = DEFAULT_JPEG_QUALITY,
        image_format: Literal["jpg", "png"] = "jpg",
        split_overrides: Mapping[str, str] | None = None,
        overwrite: bool = False,
        created_by: str | None = None,
        notes: str = "",
        sources: Sequence[str | Path] = (),
    ) -> None:
        self.task = Task.parse(task)
        _check_fractions(val_fraction, test_fraction)
        if not 0 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 0..100 (got {jpeg_quality})")
        if image_format not in ("jpg", "png"):
            raise ValueError(f"image_format must be 'jpg' or 'png' (got {image_format!r})")
        if self.task is Task.BOXES:
            self.classes = list(classes) if classes is not None else default_sign_classes()
            if not self.classes or len(set(self.classes)) != len(self.classes):
                raise ValueError(f"classes must be non-empty and unique (got {self.classes})")
        else:
            if classes:
                raise ValueError(
                    f"classes are only used by the boxes task (task is {self.task.value})"
                )
            self.classes = []
        if self.task is Task.LINE:
            if image_size is not None and tuple(image_size) != LINE_IMAGE_SIZE:
                raise ValueError(
                    f"line-task images are the {LINE_IMAGE_SIZE[0]}x{LINE_IMAGE_SIZE[1]} crop "
                    f"(edgedrive.contract); got image_size={tuple(image_size)}"
                )
            image_size = LINE_IMAGE_SIZE
        self._fixed_size = tuple(image_size) if image_size is not None else None
        self._sizes: set[tuple[int, int]] = set()
        self.root = Path(out_dir)
        self.val_fraction = val_fraction
        self.test_fraction = test_fraction
        self.salt = salt
        self.jpeg_quality = int(jpeg_quality)
        self.image_format = image_format
        self.created_by = created_by or f"edgedrive {__version__} DatasetWriter"
        self.notes = notes
        self._overrides: dict[str, str] = {}
        for s, sp in (split_overrides or {}).items():
            if sp not in SPLITS:
                raise ValueError(f"split_overrides[{s!r}]: expected one of {SPLITS}, got {sp!r}")
            self._overrides[s] = sp
        self._prepare_dir(overwrite, sources)
        self._index = (self._work / (SAMPLES_FILE + ".partial")).open("w", encoding="utf-8")
        self._ids: set[str] = set()
        self._session_split: dict[str, str] = {}
        self._slugs: dict[str, str] = {}
        self._session_count: Counter[str] = Counter()
        self._split_count: Counter[str] = Counter()
        self._closed = False

    def _prepare_dir(self, overwrite: bool, sources: Sequence[str | Path]) -> None:
        """Check ``root`` and make the work folder the dataset is written into.

        The work folder is a hidden sibling of ``root`` (:class:`~edgedrive.outputs.OutputSwap`,
        same file system, so ``close()`` moves it in with a rename): a run that fails leaves
        ``root`` as it was, and the corrected rerun is not blocked by the failed run's
        half-written files. An existing ``root`` is replaced (with ``overwrite``) only when
        everything in it is an edgedrive dataset's: its marker file or its index lists it.
        """

        def what(existing: ExistingOutput) -> str:
            if HEADER_FILE in existing.files:
                return "a dataset"
            return "the remains of an unfinished dataset (no dataset.json)"

        self._swap = OutputSwap(
            self.root,
            self.created_by,
            sources=sources,
            overwrite=overwrite,
            listing=dataset_listing,
            what=what,
        )
        self._work = self._swap.work
        (self._work / IMAGES_DIR).mkdir()

    def abort(self) -> None:
        """Give up: close the index and delete the work folder; ``root`` is left as it was."""
        if self._closed:
            return
        self._index.close()
        self._swap.abort()
        self._closed = True

    # -- public -------------------------------------------------------------------------------

    def split_of(self, session: str) -> str:
        """The split a session gets (fixed by overrides, else by the salted hash)."""
        if session in self._overrides:
            return self._overrides[session]
        return split_for_session(session, self.val_fraction, self.test_fraction, self.salt)

    def add(
        self,
        image_bgr: np.ndarray,
        label: Mapping[str, Any],
        session: str,
        provenance: Mapping[str, Any] | None = None,
        *,
        sample_id: str | None = None,
    ) -> str:
        """Encode ``image_bgr`` (uint8 BGR, HxWx3) and index it; returns the sample id."""
        img = _as_bgr(image_bgr)
        size = (int(img.shape[1]), int(img.shape[0]))
        sid, norm_label, prov = self._prepare(label, session, provenance, sample_id, size)
        ext = ".png" if self.image_format == "png" else ".jpg"
        params = [] if ext == ".png" else [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality]
        ok, buf = cv2.imencode(ext, img, params)
        if not ok:
            raise ValueError(f"OpenCV could not encode the image of sample {sid} as {ext}")
        rel = self._image_rel(session, sid, ext)
        (self._work / rel).parent.mkdir(parents=True, exist_ok=True)
        (self._work / rel).write_bytes(buf.tobytes())
        self._commit(sid, rel, session, norm_label, prov, size)
        return sid

    def add_file(
        self,
        src: str | Path,
        label: Mapping[str, Any],
        session: str,
        provenance: Mapping[str, Any] | None = None,
        *,
        sample_id: str | None = None,
        size: tuple[int, int] | None = None,
    ) -> str:
        """Copy an encoded image file (JPEG/PNG) byte for byte, so importing never re-encodes.

        ``size`` is the (width, height) the caller already decoded; else the file is decoded
        here (:func:`probe_image`, raising :class:`ImageFileError`).
        """
        src = Path(src)
        if src.is_symlink():  # the caller checked its root; a link could still point anywhere
            raise UnsafePathError(src, "symlink", f"a symbolic link to {os.readlink(src)}")
        ext = src.suffix.lower()
        if ext not in IMAGE_EXTENSIONS:
            raise ValueError(f"{src}: expected one of {IMAGE_EXTENSIONS}, got {ext!r}")
        if size is None:
            size = probe_image(src)
        sid, norm_label, prov = self._prepare(label, session, provenance, sample_id, size)
        rel = self._image_rel(session, sid, ".jpg" if ext == ".jpeg" else ext)
        (self._work / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, self._work / rel)
        self._commit(sid, rel, session, norm_label, prov, size)
        return sid

    @property
    def num_samples(self) -> int:
        return len(self._ids)

    @property
    def split_counts(self) -> dict[str, int]:
        """Samples per split so far."""
        return {s: self._split_count.get(s, 0) for s in SPLITS}

    @property
    def session_splits(self) -> dict[str, str]:
        """The split of every session written so far."""
        return dict(self._session_split)

    def close(self) -> Path:
        """Finish the index and write dataset.json; returns the dataset directory. Idempotent."""
        if self._closed:
            return self.root
        self._index.close()
        os.replace(self._work / (SAMPLES_FILE + ".partial"), self._work / SAMPLES_FILE)
        size = next(iter(self._sizes)) if len(self._sizes) == 1 else None
        if self._fixed_size is not None:
            size = self._fixed_size
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "task": self.task.value,
            "classes": self.classes,
            "image_size": list(size) if size is not None else None,
            "created_by": self.created_by,
            "notes": self.notes,
            "counts": {
                "samples": self.num_samples,
                "sessions": len(self._session_split),
                **self.split_counts,
            },
            "split": {
                "method": "session-sha256",
                "salt": self.salt,
                "val_fraction": self.val_fraction,
                "test_fraction": self.test_fraction,
                "overrides": self._overrides,
            },
            "jpeg_quality": self.jpeg_quality,
        }
        (self._work / HEADER_FILE).write_text(json.dumps(header, indent=2) + "\n", encoding="utf-8")
        self._closed = True
        self._swap.commit()
        return self.root

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            # Nothing of a failed run is left behind: root is as it was before.
            self.abort()

    # -- internals ----------------------------------------------------------------------------

    def _prepare(
        self,
        label: Mapping[str, Any],
        session: str,
        provenance: Mapping[str, Any] | None,
        sample_id: str | None,
        size: tuple[int, int],
    ) -> tuple[str, dict[str, Any], dict[str, Any]]:
        if self._closed:
            raise RuntimeError(f"{self.root}: writer is closed")
        if not isinstance(session, str) or not session:
            raise ValueError(f"session must be a non-empty string (got {session!r})")
        if self._fixed_size is not None and size != self._fixed_size:
            raise ValueError(
                f"image is {size[0]}x{size[1]} px but this dataset's images are "
                f"{self._fixed_size[0]}x{self._fixed_size[1]}"
            )
        sid = sample_id or f"{self._slug(session)}-{self._session_count[session]:06d}"
        if sid in self._ids:
            raise DuplicateIdError(f"{self.root}: duplicate sample id {sid!r}")
        norm_label = check_label(
            self.task, label, size, len(self.classes) or None, source=f"sample {sid}: label"
        )
        try:
            prov = Provenance.model_validate(dict(provenance or {})).model_dump()
            json.dumps(prov, allow_nan=False)
        except (ValidationError, TypeError, ValueError) as err:
            raise ValueError(f"sample {sid}: provenance is not valid JSON data: {err}") from None
        return sid, norm_label, prov

    def _slug(self, session: str) -> str:
        """safe_name(session), made unique: 'a b' and 'a_b' must not share ids or a folder."""
        slug = self._slugs.get(session)
        if slug is None:
            slug = safe_name(session)
            if slug in self._slugs.values():
                slug += "-" + hashlib.sha256(session.encode()).hexdigest()[:8]
            self._slugs[session] = slug
        return slug

    def _image_rel(self, session: str, sid: str, ext: str) -> str:
        return IMAGE_PATH_TEMPLATE.format(
            session_dir=self._slug(session), id=safe_name(sid), ext=ext
        )

    def _commit(
        self,
        sid: str,
        rel: str,
        session: str,
        label: dict[str, Any],
        prov: dict[str, Any],
        size: tuple[int, int],
    ) -> None:
        split = self._session_split.get(session)
        if split is None:
            split = self._session_split[session] = self.split_of(session)
        record = {
            "id": sid,
            "image": rel,
            "session": session,
            "split": split,
            "provenance": prov,
            "label": label,
            "width": size[0],
            "height": size[1],
        }
        self._index.write(json.dumps(record, allow_nan=False) + "\n")
        self._ids.add(sid)
        self._sizes.add(size)
        self._session_count[session] += 1
        self._split_count[split] += 1


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Sample:
    """One indexed frame. ``image`` is relative to the dataset directory; ``line`` is its
    1-based line number in samples.jsonl. Pixel labels are image px (x right, y down)."""

    id: str
    image: str
    session: str
    split: str
    label: dict[str, Any]
    provenance: dict[str, Any] = field(default_factory=dict)
    width: int | None = None
    height: int | None = None
    line: int = 0

    def point(self) -> tuple[float, float]:
        """Line task: (x, y) in crop px."""
        return float(self.label["x"]), float(self.label["y"])

    def target(self) -> tuple[float, float]:
        """Line task: the normalized network target (xn, yn) via ``contract.crop_to_norm``."""
        return line_target(self.label)

    def boxes(self) -> list[tuple[int, float, float, float, float]]:
        """Boxes task: (class_id, x1, y1, x2, y2) in image px."""
        return [
            (int(b["class_id"]), float(b["x1"]), float(b["y1"]), float(b["x2"]), float(b["y2"]))
            for b in self.label.get("boxes", [])
        ]


def _parse_header(path: Path, problems: list[Problem] | None) -> Header | None:
    def fail(reason: str, detail: str) -> None:
        if problems is None:
            raise DatasetError(f"{path}: {detail}")
        problems.append(Problem(str(path), reason, detail))

    try:
        safe_path(path.parent, path.name)
    except UnsafePathError as err:
        fail(err.reason, err.detail)
        return None
    if not path.is_file():
        fail("missing_file", "file not found")
        return None
    if path.stat().st_size > _MAX_HEADER_BYTES:
        fail("bad_header", f"larger than {_MAX_HEADER_BYTES} bytes; not a dataset header")
        return None
    try:
        data = load_json(path.read_text(encoding="utf-8"))
    except JSONNestingError as err:
        fail("bad_header", str(err))
        return None
    except ValueError as err:  # JSONDecodeError, UnicodeDecodeError
        fail("bad_header", f"not valid JSON: {err}")
        return None
    if not isinstance(data, dict):
        fail("bad_header", f"expected a JSON object, got {type(data).__name__}")
        return None
    if data.get("format") != FORMAT_NAME:
        fail("bad_format", f"format: expected {FORMAT_NAME!r}, got {data.get('format')!r}")
        return None
    if data.get("version") != FORMAT_VERSION:
        fail(
            "bad_version",
            f"version: this edgedrive reads version {FORMAT_VERSION}, got {data.get('version')!r}",
        )
        return None
    try:
        header = Header.model_validate(data)
    except ValidationError as err:
        fail("bad_header", format_validation_error("", err).replace(": ", "", 1))
        return None
    if header.task == "boxes" and not header.classes:
        fail("bad_header", "classes: the boxes task needs a non-empty class list")
        return None
    return header


def _parse_samples(root: Path, header: Header, problems: list[Problem] | None) -> list[Sample]:
    """Parse samples.jsonl. With ``problems`` given, every problem is collected; else the first
    raises :class:`DatasetError`."""
    path = root / SAMPLES_FILE
    src = str(path)

    def fail(reason: str, detail: str, line: int | None) -> None:
        prob = Problem(src, reason, detail, line)
        if problems is None:
            raise DatasetError(str(prob))
        problems.append(prob)

    try:
        safe_path(root, SAMPLES_FILE)
    except UnsafePathError as err:
        fail(err.reason, err.detail, None)
        return []
    if not path.is_file():
        fail("missing_file", "file not found", None)
        return []
    task = Task.parse(header.task)
    size = tuple(header.image_size) if header.image_size else None
    num_classes = len(header.classes) if task is Task.BOXES else None
    out: list[Sample] = []
    first_line: dict[str, int] = {}
    session_split: dict[str, tuple[str, int]] = {}
    with path.open("rb") as f:  # bytes: one line that is not UTF-8 is that line's problem
        for lineno, raw in enumerate(f, start=1):
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as err:
                fail("bad_line", f"not UTF-8 text ({err.reason} at byte {err.start})", lineno)
                continue
            if not text.strip():
                fail("bad_line", "empty line", lineno)
                continue
            try:
                data = load_json(text)
            except JSONNestingError as err:
                fail("bad_line", str(err), lineno)
                continue
            except json.JSONDecodeError as err:
                fail("bad_line", f"not valid JSON: {err}", lineno)
                continue
            if not isinstance(data, dict):
                fail("bad_line", f"expected a JSON object, got {type(data).__name__}", lineno)
                continue
            try:
                rec = SampleRecord.model_validate(data)
            except ValidationError as err:
                fail("bad_line", format_validation_error("", err).replace(": ", "", 1), lineno)
                continue
            img_path = Path(rec.image)
            if img_path.is_absolute() or ".." in img_path.parts:
                fail(
                    "bad_line",
                    f"image: must be relative inside the dataset ({rec.image!r})",
                    lineno,
                )
                continue
            rec_size = (rec.width, rec.height) if rec.width and rec.height else size
            try:
                label = check_label(task, rec.label, rec_size, num_classes, source="label")
            except LabelError as err:
                msg = str(err)
                reason = (
                    "unknown_class"
                    if "unknown class" in msg
                    else ("label_outside_image" if "outside" in msg else "bad_label")
                )
                fail(reason, f"id {rec.id}: {msg}", lineno)
                continue
            if rec.id in first_line:
                fail("duplicate_id", f"id {rec.id!r} already on line {first_line[rec.id]}", lineno)
                continue
            first_line[rec.id] = lineno
            prev = session_split.setdefault(rec.session, (rec.split, lineno))
            if prev[0] != rec.split:
                fail(
                    "split_leak",
                    f"session {rec.session!r} is in split {rec.split!r} here but in "
                    f"{prev[0]!r} on line {prev[1]}; a session must lie wholly in one split",
                    lineno,
                )
                continue
            out.append(
                Sample(
                    id=rec.id,
                    image=rec.image,
                    session=rec.session,
                    split=rec.split,
                    label=label,
                    provenance=rec.provenance.model_dump(),
                    width=rec.width,
                    height=rec.height,
                    line=lineno,
                )
            )
    return out


class Dataset:
    """A version-1 dataset opened for reading. Iterating yields :class:`Sample` objects."""

    def __init__(self, root: Path, header: Header, samples: list[Sample]) -> None:
        self.root = root
        self.header = header
        self.samples = samples

    @classmethod
    def open(cls, path: str | Path) -> Dataset:
        """Open and check a dataset directory (or its dataset.json); raises :class:`DatasetError`
        naming the file, line and field of the first problem. Images are not decoded here
        (``edgedrive.data.inspect.validate`` does that)."""
        root = Path(path)
        if root.name == HEADER_FILE:
            root = root.parent
        if not root.is_dir():
            raise DatasetError(f"{root}: not a directory")
        header = _parse_header(root / HEADER_FILE, None)
        assert header is not None
        return cls(root, header, _parse_samples(root, header, None))

    @property
    def task(self) -> Task:
        return Task.parse(self.header.task)

    @property
    def classes(self) -> list[str]:
        return list(self.header.classes)

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(width, height) px of every image, or None when sizes are mixed."""
        return tuple(self.header.image_size) if self.header.image_size else None

    def __len__(self) -> int:
        return len(self.samples)

    def __iter__(self) -> Iterator[Sample]:
        return iter(self.samples)

    def __getitem__(self, i: int) -> Sample:
        return self.samples[i]

    def split(self, name: str) -> list[Sample]:
        """All samples of one split ('train', 'val' or 'test')."""
        if name not in SPLITS:
            raise ValueError(f"unknown split {name!r}; expected one of {SPLITS}")
        return [s for s in self.samples if s.split == name]

    def select(
        self,
        split: str | Sequence[str] | None = None,
        sessions: Sequence[str] | None = None,
        condition: str | None = None,
    ) -> list[Sample]:
        """Samples filtered by split(s), sessions and provenance condition (None = any)."""
        splits = {split} if isinstance(split, str) else set(split) if split else None
        if splits and not splits <= set(SPLITS):
            raise ValueError(f"unknown split in {sorted(splits)}; expected one of {SPLITS}")
        keep = set(sessions) if sessions is not None else None
        return [
            s
            for s in self.samples
            if (splits is None or s.split in splits)
            and (keep is None or s.session in keep)
            and (condition is None or s.provenance.get("condition") == condition)
        ]

    def sessions(self) -> dict[str, str]:
        """Session name -> split."""
        return {s.session: s.split for s in self.samples}

    def image_path(self, sample: Sample) -> Path:
        """The sample's image file, checked by :func:`safe_path` to lie inside the dataset
        and not through a symbolic link (raises :class:`UnsafePathError`)."""
        return safe_path(self.root, sample.image)

    def expected_size(self, sample: Sample) -> tuple[int, int] | None:
        """The (width, height) px the index states for ``sample`` (its own or the header's)."""
        if sample.width and sample.height:
            return sample.width, sample.height
        return self.image_size

    def check_size(self, sample: Sample, size: tuple[int, int], path: Path | None = None) -> None:
        """Raise :class:`ImageFileError` ``wrong_size`` when an image's actual ``size`` is not
        what the index states (a lying header would misplace every label)."""
        stated = self.expected_size(sample)
        if stated is not None and tuple(size) != tuple(stated):
            raise ImageFileError(
                path or self.root / sample.image,
                "wrong_size",
                f"image is {size[0]}x{size[1]} px but {SAMPLES_FILE} line {sample.line} (or "
                f"{HEADER_FILE}) says {stated[0]}x{stated[1]} (sample {sample.id})",
            )

    def header_size(self, sample: Sample) -> tuple[int, int]:
        """The image's size from its file header (no decoding), checked against the index;
        raises :class:`ImageFileError`."""
        path = self.image_path(sample)
        size = image_header_size(path)
        self.check_size(sample, size, path)
        return size

    def load_image(self, sample: Sample) -> np.ndarray:
        """The sample's image as BGR uint8 HxWx3 (OpenCV), checked against the index's size;
        raises :class:`ImageFileError` (``wrong_size``, ``symlink``, ``outside_root``, ...)."""
        path = self.image_path(sample)
        img = read_image_bgr(path)
        self.check_size(sample, (int(img.shape[1]), int(img.shape[0])), path)
        return img


def is_dataset_dir(path: str | Path) -> bool:
    """True when ``path`` holds an edgedrive dataset.json."""
    return (Path(path) / HEADER_FILE).is_file()
