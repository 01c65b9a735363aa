"""``edgedrive eval signs --data``: a sign detector scored on a labelled dataset's split.

The dataset is any edgedrive ``boxes`` dataset (simulator data, ``dataset import yolo``, or
both mixed). Its class names are matched by name onto the detector's classes; a
dataset class the detector does not have is reported with its box count and left out of the
figures (a box of it can be neither found nor missed). Ignore regions (the samples'
``provenance.ignored`` boxes) are *don't care*: a detection on one is neither a hit nor a false
alarm (:func:`edgedrive.detection_metrics.ignored_predictions`).

Figures (:func:`edgedrive.detection_metrics.evaluate_detections`): mAP50 and mAP50-95 over
every detection the model reports from confidence ``AP_CONF`` up (as COCO evaluates), and
per-class precision and recall at the operating confidence ``conf`` (the sign controller's).
Writes ``results.json`` and ``confusion.png`` (rows true class, columns predicted, the last
one background, at ``conf``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.detection_metrics import (
    ImageBoxes,
    evaluate_detections,
    recall_by_height,
    save_confusion_png,
)
from edgedrive.signs import CONTROLLER_CONFIDENCE

#: The lowest confidence a detection is kept at for AP (Ultralytics' validation uses 0.001).
AP_CONF = 0.001
RESULTS_FILE = "results.json"
CONFUSION_FILE = "confusion.png"


def _boxes(items: list[dict[str, Any]], table: dict[int, int]) -> tuple[np.ndarray, list[int]]:
    keep = [b for b in items if int(b["class_id"]) in table]
    xyxy = [[float(b[k]) for k in ("x1", "y1", "x2", "y2")] for b in keep]
    return np.asarray(xyxy, dtype=np.float64).reshape(-1, 4), [
        table[int(b["class_id"])] for b in keep
    ]


def evaluate_on_dataset(
    detector: Any,
    data: str | Path,
    out: str | Path,
    split: str = "val",
    conf: float = CONTROLLER_CONFIDENCE,
    model: str = "",
    progress: bool = True,
) -> dict[str, Any]:
    """Score ``detector`` (opened with a confidence of at most ``AP_CONF``) on ``split`` of
    ``data``; write results.json and confusion.png into ``out`` and return the results."""
    from edgedrive.data.dataset import Dataset, DatasetError
    from edgedrive.progress import progress_bar

    ds = Dataset.open(data)
    if ds.task != "boxes":
        raise DatasetError(f"{data}: a {ds.task} dataset; eval signs needs a boxes dataset")
    samples = ds.split(split)
    if not samples:
        have = sorted({s.split for s in ds.samples})
        raise DatasetError(f"{data}: no samples in split {split!r} (splits: {have or 'none'})")
    classes = list(detector.classes)
    index = {name: i for i, name in enumerate(classes)}
    table = {i: index[n] for i, n in enumerate(ds.classes) if n in index}
    if not table:
        raise DatasetError(
            f"{data}: none of the dataset's classes {ds.classes} is one of the model's {classes}"
        )
    unmatched = {n: 0 for i, n in enumerate(ds.classes) if i not in table}
    gts: list[ImageBoxes] = []
    preds: list[ImageBoxes] = []
    for s in progress_bar(samples, desc=f"eval {split}", unit="img", disable=not progress):
        bgr = ds.load_image(s)  # ImageFileError (a ValueError) names the file
        boxes = s.label.get("boxes", [])
        for b in boxes:
            if int(b["class_id"]) not in table:
                unmatched[ds.classes[int(b["class_id"])]] += 1
        ignored = (s.provenance or {}).get("ignored") or []
        gt_xyxy, gt_cls = _boxes(boxes, table)
        ig_xyxy, _ = _boxes(ignored, {i: 0 for i in range(len(ds.classes))})
        gts.append(ImageBoxes.make(gt_xyxy, gt_cls, ignore=ig_xyxy))
        dets = detector.detect(bgr)
        preds.append(ImageBoxes.from_detections(dets))
    report = evaluate_detections(gts, preds, classes, conf=conf)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_confusion_png(report.confusion, classes, out / CONFUSION_FILE)
    results = {
        "mode": "offline",
        "model": model,
        "detector": type(detector).__name__,
        "data": str(data),
        "split": split,
        "ap_conf": AP_CONF,
        **report.to_dict(),
        "recall_by_height": recall_by_height(gts, preds, conf=conf),
        "dataset_classes_not_in_model": {n: c for n, c in unmatched.items()},
        "confusion_png": CONFUSION_FILE,
    }
    (out / RESULTS_FILE).write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    return results


def format_offline(results: dict[str, Any]) -> str:
    """A short table: mAP, then precision and recall per class at the operating confidence."""

    def f(x: float | None) -> str:
        return "-" if x is None else f"{x:.3f}"

    lines = [
        f"{results['n_images']} images ({results['split']}): mAP50 {f(results['map50'])}, "
        f"mAP50-95 {f(results['map50_95'])}; at confidence {results['conf']:g}:",
        f"  {'class':<12} {'boxes':>5} {'precision':>9} {'recall':>6}",
    ]
    for name, v in results["per_class"].items():
        lines.append(f"  {name:<12} {v['n_gt']:>5} {f(v['precision']):>9} {f(v['recall']):>6}")
    missing = {n: c for n, c in results["dataset_classes_not_in_model"].items()}
    if missing:
        lines.append(
            "  dataset classes the model does not have (left out): "
            + ", ".join(f"{n} ({c} boxes)" for n, c in missing.items())
        )
    return "\n".join(lines)
