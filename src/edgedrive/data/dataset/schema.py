"""The dataset format's names and records: file layout, tasks, labels, the index line, the header.

The full specification is ``docs/dataset-format.md``. Pixel coordinates are image pixels, x
right, y down, continuous (a label may lie anywhere in ``[0, width] x [0, height]``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from edgedrive.compat import StrEnum
from edgedrive.config import StrictModel, format_validation_error, parse_choice
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH, crop_to_norm
from edgedrive.errors import UserError

FORMAT_NAME = "edgedrive-dataset"
FORMAT_VERSION = 1
HEADER_FILE = "dataset.json"
SAMPLES_FILE = "samples.jsonl"
IMAGES_DIR = "images"
EXCLUSIONS_FILE = "exclusions.jsonl"  # reversible excluded ranges (dataset exclude)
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
    EXCLUSIONS_FILE,
)
_MAX_HEADER_BYTES = 16 * 1024 * 1024  # dataset.json is a few hundred bytes
# The size every line-task image has: the image *is* the contract's crop.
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


class DatasetError(UserError):
    """A dataset on disk is invalid; the message names the file (and line, field) and why.

    ``problem`` is the offending line's :class:`Problem` when there is one, ``label_error`` the
    :class:`LabelError` behind a label problem (for callers that word messages their own way).
    """

    def __init__(
        self,
        message: str,
        problem: Problem | None = None,
        label_error: LabelError | None = None,
    ) -> None:
        super().__init__(message)
        self.problem = problem
        self.label_error = label_error


class LabelError(UserError):
    """A label does not fit its task or its image; the message says which field and why.

    ``field`` is the path inside the label (``boxes[0].class_id``; empty when the message
    names several) and ``what`` the message without its source and field.
    """

    def __init__(self, message: str, field: str = "", what: str = "") -> None:
        super().__init__(message)
        self.field = field
        self.what = what or message


class DuplicateIdError(UserError):
    """A sample id was added twice to one dataset."""


class ImageFileError(UserError):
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


class JSONNestingError(UserError):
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
    """The 10 sign classes, in order, from :mod:`edgedrive.signs`."""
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
                what = (
                    f"unknown class {box['class_id']} "
                    f"(the dataset has {num_classes} classes, 0..{num_classes - 1})"
                )
                field = f"boxes[{i}].class_id"
                raise LabelError(f"{source}: {field}: {what}", field, what)
            if size is not None:
                w, h = size
                if not (
                    box["x1"] >= 0.0 and box["y1"] >= 0.0 and box["x2"] <= w and box["y2"] <= h
                ):
                    what = (
                        f"({box['x1']}, {box['y1']}, {box['x2']}, {box['y2']}) is outside the "
                        f"{w}x{h} image"
                    )
                    raise LabelError(f"{source}: boxes[{i}]: {what}", f"boxes[{i}]", what)
    return out


def line_target(label: Mapping[str, Any]) -> tuple[float, float]:
    """The normalized network target (xn, yn) of a line label (what the line model is trained on)."""
    return crop_to_norm(float(label["x"]), float(label["y"]))
