"""Metrics of the sign detector: the torch model on dataset samples, and the exported ONNX
model through the robot-side runtime (mAP50, mAP50-95, per-class precision and recall at a
confidence, recall by box height, the confusion matrix)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from edgedrive.data.dataset.boxes import BoxSample, read_boxes_dataset
from edgedrive.detection_metrics import (
    ImageBoxes,
    evaluate_detections,
    recall_by_height,
    save_confusion_png,
)
from edgedrive.errors import UserError
from edgedrive.learn.signs.samples import as_input, gt_of, load_rgb
from edgedrive.signs import CONTROLLER_CONFIDENCE


@torch.no_grad()
def predict_torch(
    model: nn.Module,
    samples: Sequence[BoxSample],
    batch: int = 16,
    counts: dict[str, int] | None = None,
) -> list[ImageBoxes]:
    """Run the torch model over samples; boxes in image px, class ids 0-based.

    FCOS and RetinaNet keep a logit for network label 0 (background, never a training target);
    a detection with that label is not a sign: it is dropped and counted in
    ``counts["background_label"]`` when ``counts`` is given.
    """
    model.eval()
    dev = next(model.parameters()).device
    out: list[ImageBoxes] = []
    for i in range(0, len(samples), batch):
        imgs = [as_input(load_rgb(s.image)).to(dev) for s in samples[i : i + batch]]
        for d in model(imgs):
            labels = d["labels"].cpu().numpy()
            sign = labels >= 1
            if counts is not None:
                counts["background_label"] = counts.get("background_label", 0) + int((~sign).sum())
            out.append(
                ImageBoxes.make(
                    d["boxes"].cpu().numpy()[sign],
                    labels[sign] - 1,
                    d["scores"].cpu().numpy()[sign],
                )
            )
    return out


def evaluate_split(
    preds: Sequence[ImageBoxes],
    samples: Sequence[BoxSample],
    classes: Sequence[str],
    conf: float,
    png: Path | None = None,
) -> dict[str, Any]:
    """Metrics dict (see ``DetectionReport.to_dict``); optionally the confusion-matrix PNG."""
    gts = [gt_of(s) for s in samples]
    rep = evaluate_detections(gts, preds, classes, conf=conf)
    if png is not None:
        save_confusion_png(rep.confusion, classes, png)
    d = rep.to_dict()
    d["recall_by_height"] = recall_by_height(gts, preds, conf=conf)
    rec = [r for r in rep.recall if np.isfinite(r)]
    d["min_class_recall"] = round(float(min(rec)), 4) if rec else None
    return d


def evaluate_onnx(
    onnx_path: str | Path,
    data_dir: str | Path,
    split: str = "test",
    conf: float = CONTROLLER_CONFIDENCE,
    threads: int = 1,
    png: str | Path | None = None,
    agnostic_iou: float | None = 0.7,
) -> dict[str, Any]:
    """Metrics of an exported model through the robot-side runtime
    (:func:`~edgedrive.perception.yolo_onnx.open_sign_detector`: edgedrive's export or an
    Ultralytics one).

    ``agnostic_iou`` is the runtime's class-agnostic NMS (None: per-class NMS only, as in torch).
    """
    from edgedrive.perception.yolo_onnx import open_sign_detector

    classes, samples = read_boxes_dataset(data_dir)
    chosen = [s for s in samples if s.split == split]
    if not chosen:
        raise UserError(f"{data_dir}: no samples with split {split!r}")
    det = open_sign_detector(onnx_path, conf=0.0, threads=threads, agnostic_iou=agnostic_iou)
    preds = []
    for s in chosen:
        bgr = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"{s.image}: image missing or unreadable")
        dets = det.detect(bgr)
        preds.append(ImageBoxes.from_detections(dets))
    return evaluate_split(preds, chosen, classes, conf, png=Path(png) if png else None)
