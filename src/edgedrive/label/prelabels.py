"""Review mode's pre-labels: each item's automatic label with its confidence and where it came from.

A pre-label is ``{"kind": "point" | "no_line" | "boxes", "label": ..., "confidence": c,
"by": "auto" | "model", "model": "<what made it>"}``: points in crop px of the 960x224 crop,
boxes in image px. Makers:

* ``truth``: the labels a source already carries: a dataset's own labels (the simulator's
  ground truth when ``dataset build`` wrote it, ``by`` = auto), a bag's ``/sim/ground_truth``
  (:mod:`edgedrive.label.bag_source`), or the point of an ``xy_XXX_YYY_<uuid>.jpg`` name.
  Confidence 1.
* a line ONNX model (:class:`edgedrive.perception.line.OnnxLineDetector`): its point and
  confidence, or ``no_line`` when it reports the line lost.
* a sign detector ONNX (:func:`edgedrive.perception.yolo_onnx.open_sign_detector`): boxes at
  or above ``keep`` confidence. The image's confidence is the least certain detection's
  ``max(c, 1 - c)`` among those above 0.05, so a box near 0.5 (kept or not) comes up first;
  an image with none is 1.

Review sorts by confidence, lowest first (:func:`review_order`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.contract import CROP_HEIGHT, CROP_TOP
from edgedrive.data.dataset import ImageFileError
from edgedrive.data.importers.xy import XY_NAME
from edgedrive.label.sources import DatasetSource, Item, Source, line_crop_top

Prelabeler = Callable[[Item, np.ndarray], dict[str, Any] | None]


def _model_name(path: Path) -> str:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    return f"{path.name} sha256:{digest}"


def truth_prelabels(source: Source, task: str) -> int:
    """Set each item's pre-label from the labels its source carries; returns how many."""
    n = 0
    if isinstance(source, DatasetSource):
        ds_task = source.dataset.task.value
        if ds_task != task:
            return 0
        for item in source.items:
            s = source.sample(item)
            auto = s.provenance.get("world") is not None or s.provenance.get("bag") is not None
            by = s.provenance.get("labelled_by") or ("auto" if auto else "import")
            what = "simulator ground truth" if auto else f"dataset {source.root.name}"
            if task == "line":
                item.prelabel = {"kind": "point", "label": dict(s.label)}
            else:
                item.prelabel = {"kind": "boxes", "label": {"boxes": list(s.label["boxes"])}}
            item.prelabel.update(confidence=1.0, by=by, model=what)
            n += 1
        return n
    for item in source.items:
        if item.prelabel is not None:
            n += 1
            continue
        m = XY_NAME.match(Path(item.key).name)
        if task == "line" and m and item.size is not None:
            top = line_crop_top(item.size)
            x, y = float(m.group(1)), float(m.group(2))
            if top is not None and 0 <= x <= item.size[0] and 0 <= y <= CROP_HEIGHT:
                item.prelabel = {
                    "kind": "point",
                    "label": {"x": x, "y": y},
                    "confidence": 1.0,
                    "by": "import",
                    "model": "xy_ file name",
                }
                n += 1
    return n


def line_model_prelabeler(path: str | Path, threads: int = 1) -> Prelabeler:
    """Pre-labels from a line ONNX model (its metadata states its crop and input)."""
    from edgedrive.perception.line import OnnxLineDetector

    p = Path(path)
    det = OnnxLineDetector(p, threads=threads)
    name = _model_name(p)

    def run(item: Item, bgr: np.ndarray) -> dict[str, Any] | None:
        top = line_crop_top((bgr.shape[1], bgr.shape[0]))
        if top is None:
            return None
        frame = bgr
        if top == 0:  # the detector wants the camera frame: put the crop back in its rows
            frame = np.zeros((CROP_TOP * 2 + CROP_HEIGHT, bgr.shape[1], 3), np.uint8)
            frame[CROP_TOP : CROP_TOP + CROP_HEIGHT] = bgr
        est = det.detect(frame)
        if est.lost or not np.isfinite(est.x_px):
            return {
                "kind": "no_line",
                "label": None,
                "confidence": float(est.confidence),
                "by": "model",
                "model": name,
            }
        x = float(np.clip(est.x_px, 0, bgr.shape[1]))
        y = float(np.clip(est.y_px - CROP_TOP, 0, CROP_HEIGHT))
        return {
            "kind": "point",
            "label": {"x": x, "y": y},
            "confidence": float(est.confidence),
            "by": "model",
            "model": name,
        }

    return run


def sign_model_prelabeler(path: str | Path, keep: float = 0.5, threads: int = 1) -> Prelabeler:
    """Pre-labels from a sign detector ONNX (edgedrive's export or an Ultralytics one)."""
    from edgedrive.perception.yolo_onnx import open_sign_detector

    p = Path(path)
    det = open_sign_detector(p, conf=0.05, threads=threads)
    name = _model_name(p)

    def run(item: Item, bgr: np.ndarray) -> dict[str, Any] | None:
        h, w = bgr.shape[:2]
        dets = det.detect(bgr)
        boxes = []
        for d in dets:
            if d.confidence < keep:
                continue
            x1, y1 = max(0.0, float(d.x1)), max(0.0, float(d.y1))
            x2, y2 = min(float(w), float(d.x2)), min(float(h), float(d.y2))
            if x2 > x1 and y2 > y1:
                boxes.append(
                    {
                        "class_id": int(d.class_id),
                        "x1": x1,
                        "y1": y1,
                        "x2": x2,
                        "y2": y2,
                        "confidence": round(float(d.confidence), 4),
                    }
                )
        conf = min((max(d.confidence, 1 - d.confidence) for d in dets), default=1.0)
        return {
            "kind": "boxes",
            "label": {"boxes": boxes},
            "confidence": float(conf),
            "by": "model",
            "model": name,
        }

    return run


def run_prelabeler(
    source: Source, fn: Prelabeler, progress: Callable[[int], None] | None = None
) -> int:
    """Run ``fn`` over every item (bad files are listed by the source and skipped)."""
    n = 0
    for i, item in enumerate(source.items):
        try:
            bgr = source.load(item)
        except ImageFileError:
            continue
        item.prelabel = fn(item, bgr)
        n += item.prelabel is not None
        if progress:
            progress(i + 1)
    return n


def review_order(items: list[Item]) -> list[int]:
    """Indices of ``items`` by pre-label confidence, lowest first (ties keep source order);
    items without a pre-label go last."""

    def key(i: int) -> tuple[int, float, int]:
        pre = items[i].prelabel
        return (0, float(pre["confidence"]), i) if pre else (1, 0.0, i)

    return sorted(range(len(items)), key=key)
