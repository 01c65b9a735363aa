"""A ``boxes`` dataset read back for the sign detector: each sample's image and its boxes.

Boxes are image px, xyxy (x right, y down), with the class index in the dataset's class list;
``provenance.ignored`` holds the signs in view that are not labels (*don't care* regions, see
:mod:`edgedrive.sim.sign_data`). :func:`read_boxes_dataset` checks every line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgedrive.data.dataset import HEADER_FILE, SAMPLES_FILE, Dataset, DatasetError, Task
from edgedrive.errors import UserError


@dataclass(frozen=True)
class SignBox:
    """One labelled box in image px (xyxy) with its class index."""

    class_id: int
    x1: float
    y1: float
    x2: float
    y2: float


@dataclass(frozen=True)
class IgnoredBox:
    """A sign in view that is not a label (``provenance.ignored``): a *don't care* region.

    ``reason`` is the dataset's rule that made it so (``tiny``, ``hidden``, ``ignore_occluded``,
    ...; see :mod:`edgedrive.sim.sign_data`). Evaluation neither asks for it nor counts a
    detection on it as a false alarm.
    """

    box: SignBox
    reason: str


@dataclass(frozen=True)
class BoxSample:
    """One sample of a ``boxes`` dataset as read back: absolute image path and its boxes."""

    id: str
    image: Path
    split: str
    session: str
    boxes: tuple[SignBox, ...]
    ignored: tuple[IgnoredBox, ...] = ()


def _sign_box(b: dict[str, Any], n_classes: int, name: str, empty_ok: bool = False) -> SignBox:
    """A :class:`SignBox` from a JSON box; errors name the field ``name``. ``empty_ok``
    accepts a zero-area box (an ignored sign clipped to nothing by the image border)."""
    cid = int(b["class_id"])
    if not 0 <= cid < n_classes:
        raise UserError(f"{name}.class_id: expected 0..{n_classes - 1}, got {cid}")
    x1, y1, x2, y2 = (float(b[key]) for key in ("x1", "y1", "x2", "y2"))
    ok = (x2 >= x1 and y2 >= y1) if empty_ok else (x2 > x1 and y2 > y1)
    if not ok:
        op = ">=" if empty_ok else ">"
        raise UserError(f"{name}: expected x2 {op} x1 and y2 {op} y1, got {b}")
    return SignBox(cid, x1, y1, x2, y2)


def read_boxes_dataset(data_dir: str | Path) -> tuple[list[str], list[BoxSample]]:
    """Read a ``boxes`` dataset's class list and samples with :meth:`Dataset.open`, which
    checks every line; the ignore regions in ``provenance.ignored`` are checked here.

    A malformed line raises ValueError naming the file, the line number and the field.
    """
    root = Path(data_dir)
    head_p = root / HEADER_FILE
    if not head_p.is_file():
        raise FileNotFoundError(f"{head_p}: not found (not an edgedrive dataset?)")
    try:
        ds = Dataset.open(root)
    except DatasetError as err:
        p, le = err.problem, err.label_error
        if p is not None and p.line is not None and le is not None and le.field:
            raise DatasetError(f"{p.file}:{p.line}: label.{le.field}: {le.what}", p, le) from None
        raise
    if ds.task is not Task.BOXES:
        raise UserError(f"{head_p}: task: expected 'boxes', got {ds.task.value!r}")
    classes = ds.classes
    idx_p = root / SAMPLES_FILE
    samples: list[BoxSample] = []
    for s in ds:
        boxes = tuple(SignBox(*b) for b in s.boxes())
        ignored = []
        for k, b in enumerate(s.provenance.get("ignored") or []):
            name = f"provenance.ignored[{k}]"
            try:
                if not isinstance(b, dict):
                    raise UserError(f"{name}: expected an object, got {b!r}")
                if not isinstance(b.get("reason"), str):
                    raise UserError(f"{name}.reason: expected a string, got {b.get('reason')!r}")
                ignored.append(IgnoredBox(_sign_box(b, len(classes), name, True), b["reason"]))
            except KeyError as e:
                raise UserError(f"{idx_p}:{s.line}: {name}: missing field {e}") from None
            except (ValueError, TypeError) as e:
                raise UserError(f"{idx_p}:{s.line}: {e}") from None
        samples.append(BoxSample(s.id, root / s.image, s.split, s.session, boxes, tuple(ignored)))
    return classes, samples
