"""Boxes-dataset samples as the detector trains on them: in the model's image size.

The robot-side runtime (:class:`edgedrive.perception.detector.OnnxSignDetector`) stretches
every frame to the model's 300x150 px image before the graph. Training does the same: an
image of another size (a user's photos, ``dataset import yolo``) is resized to it
when read (:func:`load_rgb`), and its boxes are scaled with it once, up front
(:func:`read_training_samples`). Simulator data at 300x150 px is used as it is.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch

from edgedrive.data.dataset.boxes import BoxSample, IgnoredBox, SignBox, read_boxes_dataset
from edgedrive.detection_metrics import ImageBoxes
from edgedrive.errors import UserError
from edgedrive.learn.signs.synth import IMAGE_HEIGHT, IMAGE_WIDTH
from edgedrive.signs import SIGN_CLASSES

SPLITS = ("train", "val", "test")


def load_rgb(path: Path) -> np.ndarray:
    """An image file as HxWx3 uint8 RGB at the model's image size (resized if it differs)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"{path}: image missing or unreadable")
    if img.shape[:2] != (IMAGE_HEIGHT, IMAGE_WIDTH):
        # INTER_AREA, as the runtime resizes.
        img = cv2.resize(img, (IMAGE_WIDTH, IMAGE_HEIGHT), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def as_input(rgb: np.ndarray) -> torch.Tensor:
    """HxWx3 uint8 RGB -> float32 (3, H, W) in [0, 1], the torch detector's input."""
    return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)


def xyxy(boxes: Sequence[SignBox]) -> np.ndarray:
    """Boxes as a float64 (N, 4) xyxy px array."""
    return np.array([[b.x1, b.y1, b.x2, b.y2] for b in boxes], dtype=np.float64).reshape(-1, 4)


def ignored_xyxy(sample: BoxSample) -> np.ndarray:
    """The sample's ignore regions as (N, 4) xyxy px."""
    return xyxy([g.box for g in sample.ignored])


def gt_of(sample: BoxSample) -> ImageBoxes:
    """The sample's labelled boxes and ignore regions, for the metrics."""
    return ImageBoxes.make(
        xyxy(sample.boxes), [b.class_id for b in sample.boxes], ignore=ignored_xyxy(sample)
    )


def _scaled_box(b: SignBox, sx: float, sy: float) -> SignBox:
    return SignBox(b.class_id, b.x1 * sx, b.y1 * sy, b.x2 * sx, b.y2 * sy)


def fitted_to_model(sample: BoxSample, width: int, height: int) -> BoxSample:
    """``sample`` (an image of ``width`` x ``height`` px) with its boxes in model image px."""
    if (width, height) == (IMAGE_WIDTH, IMAGE_HEIGHT):
        return sample
    sx, sy = IMAGE_WIDTH / width, IMAGE_HEIGHT / height
    return dataclasses.replace(
        sample,
        boxes=tuple(_scaled_box(b, sx, sy) for b in sample.boxes),
        ignored=tuple(IgnoredBox(_scaled_box(g.box, sx, sy), g.reason) for g in sample.ignored),
    )


def read_training_samples(
    data_dirs: str | Path | Sequence[str | Path],
) -> tuple[list[str], dict[str, list[BoxSample]]]:
    """The samples of one or more boxes datasets by split, boxes in model image px.

    Every dataset must have the sign classes (``edgedrive.signs.SIGN_CLASSES``, in order; a
    YOLO import maps its names onto them). Each image's header is read for its size.
    """
    from edgedrive.data.dataset import image_header_size

    dirs = [data_dirs] if isinstance(data_dirs, (str, Path)) else list(data_dirs)
    if not dirs:
        raise UserError("no dataset given")
    by_split: dict[str, list[BoxSample]] = {s: [] for s in SPLITS}
    seen: set[str] = set()
    for d in dirs:
        classes, samples = read_boxes_dataset(d)
        if tuple(classes) != SIGN_CLASSES:
            raise UserError(f"{d}: classes: expected {list(SIGN_CLASSES)}, got {classes}")
        tag = f"{Path(d).name}/" if len(dirs) > 1 else ""
        for s in samples:
            w, h = image_header_size(s.image)
            s = fitted_to_model(s, w, h)
            if tag:  # ids and sessions of two datasets may coincide
                s = dataclasses.replace(s, id=tag + s.id, session=tag + s.session)
            if s.id in seen:
                raise UserError(f"{d}: sample id {s.id!r} appears twice")
            seen.add(s.id)
            by_split[s.split].append(s)
    return list(SIGN_CLASSES), by_split
