"""Object-detection metrics: COCO-style mAP, per-class precision/recall, confusion matrix.

Boxes are xyxy in image pixels (x right, y down). Conventions:

* **AP** follows COCO: predictions of one class from all images are sorted by confidence
  (descending), each is matched greedily to the unmatched ground-truth box of the same class
  with the highest IoU >= the threshold; the precision curve is made monotone and sampled at
  101 recall points 0, 0.01, ..., 1.0. mAP50 averages AP@0.50 over the classes that have ground
  truth; mAP50-95 averages over IoU 0.50:0.05:0.95 too. A class without ground truth has AP NaN
  and is left out of the means (COCO writes -1).
* **Precision/recall at the operating confidence** counts predictions with score >= ``conf``,
  matched at IoU >= 0.5 with the same rule.
* **Confusion matrix** rows are the true class, columns the predicted class; the last row and
  column are *background*. Predictions with score >= ``conf`` are matched one-to-one to ground
  truth of any class at IoU >= 0.5, highest IoU first: a pair counts at [true, predicted]; an
  unmatched ground-truth box counts at [true, background] (a miss); an unmatched prediction at
  [background, predicted] (a false alarm).
* **Ignore regions** (``ImageBoxes.ignore``): objects in view that the dataset's rules do not
  label (too small, mostly hidden). A prediction on one is left out of every figure, neither hit
  nor false alarm (:func:`ignored_predictions`).

numpy only; matplotlib is imported only by :func:`save_confusion_png`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from edgedrive.signs import CONTROLLER_CONFIDENCE
from edgedrive.types import Detection

IOU_THRESHOLDS: tuple[float, ...] = tuple(np.round(np.arange(0.50, 0.951, 0.05), 2).tolist())
RECALL_POINTS = np.linspace(0.0, 1.0, 101)


@dataclass(frozen=True)
class ImageBoxes:
    """Boxes of one image: ``boxes`` (N, 4) xyxy px, ``classes`` (N,) int, ``scores`` (N,) or None.

    Ground truth leaves ``scores`` None; predictions give one confidence in [0, 1] per box.
    """

    boxes: np.ndarray
    classes: np.ndarray
    scores: np.ndarray | None = None
    ignore: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    @staticmethod
    def make(
        boxes: Sequence[Sequence[float]] | np.ndarray,
        classes: Sequence[int] | np.ndarray,
        scores: Sequence[float] | np.ndarray | None = None,
        ignore: Sequence[Sequence[float]] | np.ndarray = (),
    ) -> ImageBoxes:
        """Build from lists, checking shapes (a wrong shape is an error, not a silent reshape).

        ``ignore`` (ground truth only): xyxy *don't care* regions, objects in view that are not
        labels (too small, mostly hidden); see :func:`ignored_predictions`.
        """
        b = _as_boxes(boxes)
        c = np.asarray(classes, dtype=np.int64).reshape(-1)
        if len(b) != len(c):
            raise ValueError(f"ImageBoxes: {len(b)} boxes but {len(c)} classes")
        s = None
        if scores is not None:
            s = np.asarray(scores, dtype=np.float64).reshape(-1)
            if len(s) != len(b):
                raise ValueError(f"ImageBoxes: {len(b)} boxes but {len(s)} scores")
        return ImageBoxes(b, c, s, _as_boxes(ignore))

    @staticmethod
    def from_detections(dets: Sequence[Detection]) -> ImageBoxes:
        """A detector's output for one image as predictions (boxes, class ids, confidences)."""
        return ImageBoxes.make(
            [[d.x1, d.y1, d.x2, d.y2] for d in dets],
            [d.class_id for d in dets],
            [d.confidence for d in dets],
        )


def _as_boxes(boxes: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    if not len(boxes):
        return np.zeros((0, 4))
    b = np.asarray(boxes, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"ImageBoxes: expected (N, 4) xyxy boxes, got shape {b.shape}")
    return b


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix (len(a), len(b)) of xyxy boxes; degenerate boxes have IoU 0."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[..., 0] * wh[..., 1]
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(union > 0, inter / union, 0.0)
    return iou


def ignored_predictions(gt: ImageBoxes, pred_boxes: np.ndarray, iou_thr: float = 0.5) -> np.ndarray:
    """Mask of predictions that fall on a *don't care* region of ``gt`` (``gt.ignore``).

    A prediction is ignored when its IoU with some ignore region is >= ``iou_thr`` and larger
    than its IoU with every labelled box, class regardless: a detection that would be right if
    that sign were labelled. The evaluation then neither counts it as a false alarm nor as a
    hit (the rule of PASCAL VOC's *difficult* objects and KITTI's *DontCare* regions).
    """
    pred_boxes = np.asarray(pred_boxes, dtype=np.float64).reshape(-1, 4)
    if not len(gt.ignore) or not len(pred_boxes):
        return np.zeros(len(pred_boxes), dtype=bool)
    to_ignore = box_iou(pred_boxes, gt.ignore).max(axis=1)
    to_label = box_iou(pred_boxes, gt.boxes).max(axis=1) if len(gt.boxes) else 0.0
    return (to_ignore >= iou_thr) & (to_ignore > to_label)


def drop_ignored(
    gts: Sequence[ImageBoxes], preds: Sequence[ImageBoxes], iou_thr: float = 0.5
) -> tuple[list[ImageBoxes], int]:
    """``preds`` without the predictions on ignore regions, and how many were removed."""
    out: list[ImageBoxes] = []
    n = 0
    for g, p in zip(gts, preds, strict=True):
        m = ignored_predictions(g, p.boxes, iou_thr)
        n += int(m.sum())
        out.append(
            p
            if not m.any()
            else ImageBoxes(p.boxes[~m], p.classes[~m], None if p.scores is None else p.scores[~m])
        )
    return out, n


def _match_class(
    gts: Sequence[ImageBoxes], preds: Sequence[ImageBoxes], cls: int, iou_thr: float, conf: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """Sorted scores, TP flags (per prediction of ``cls`` with score >= conf) and the GT count."""
    records: list[tuple[float, int, int]] = []  # (score, image index, box index)
    for i, p in enumerate(preds):
        assert p.scores is not None
        for j in np.flatnonzero((p.classes == cls) & (p.scores >= conf)):
            records.append((float(p.scores[j]), i, int(j)))
    # Stable sort by descending score so ties keep image order (deterministic).
    records.sort(key=lambda r: -r[0])
    n_gt = 0
    gt_boxes: list[np.ndarray] = []
    for g in gts:
        boxes = g.boxes[g.classes == cls]
        gt_boxes.append(boxes)
        n_gt += len(boxes)
    used = [np.zeros(len(b), dtype=bool) for b in gt_boxes]
    tp = np.zeros(len(records), dtype=bool)
    scores = np.array([r[0] for r in records], dtype=np.float64)
    for k, (_, i, j) in enumerate(records):
        cand = gt_boxes[i]
        if len(cand) == 0:
            continue
        ious = box_iou(preds[i].boxes[j : j + 1], cand)[0]
        ious[used[i]] = -1.0
        best = int(np.argmax(ious))
        if ious[best] >= iou_thr:
            used[i][best] = True
            tp[k] = True
    return scores, tp, n_gt


def average_precision(tp: np.ndarray, n_gt: int) -> float:
    """COCO 101-point interpolated AP from TP flags sorted by descending score."""
    if n_gt == 0:
        return float("nan")
    if len(tp) == 0:
        return 0.0
    ctp = np.cumsum(tp)
    cfp = np.cumsum(~tp)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1)
    # Monotone envelope: precision at recall r is the best precision at any recall >= r.
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    idx = np.searchsorted(recall, RECALL_POINTS, side="left")
    sampled = np.where(idx < len(precision), precision[np.minimum(idx, len(precision) - 1)], 0.0)
    return float(np.mean(sampled))


def _match_one_to_one(ious: np.ndarray, iou_thr: float) -> list[tuple[int, int]]:
    """(ground truth, prediction) index pairs, highest IoU first, each used once, IoU >= iou_thr."""
    pairs: list[tuple[int, int]] = []
    if not ious.size:
        return pairs
    gt_used = np.zeros(ious.shape[0], dtype=bool)
    pr_used = np.zeros(ious.shape[1], dtype=bool)
    for flat in np.argsort(-ious, axis=None, kind="stable"):
        gi, pj = (int(v) for v in np.unravel_index(flat, ious.shape))
        if ious[gi, pj] < iou_thr:
            break
        if not (gt_used[gi] or pr_used[pj]):
            gt_used[gi] = pr_used[pj] = True
            pairs.append((gi, pj))
    return pairs


def confusion_matrix(
    gts: Sequence[ImageBoxes],
    preds: Sequence[ImageBoxes],
    num_classes: int,
    conf: float = CONTROLLER_CONFIDENCE,
    iou_thr: float = 0.5,
) -> np.ndarray:
    """(num_classes + 1)^2 counts; rows true class, columns predicted; last index = background."""
    bg = num_classes
    cm = np.zeros((num_classes + 1, num_classes + 1), dtype=np.int64)
    for g, p in zip(gts, preds, strict=True):
        assert p.scores is not None
        keep = p.scores >= conf
        pb, pc = p.boxes[keep], p.classes[keep]
        gt_used = np.zeros(len(g.boxes), dtype=bool)
        pr_used = np.zeros(len(pb), dtype=bool)
        for gi, pj in _match_one_to_one(box_iou(g.boxes, pb), iou_thr):
            gt_used[gi] = pr_used[pj] = True
            cm[g.classes[gi], pc[pj]] += 1
        for gi in np.flatnonzero(~gt_used):
            cm[g.classes[gi], bg] += 1
        for pj in np.flatnonzero(~pr_used):
            cm[bg, pc[pj]] += 1
    return cm


HEIGHT_BINS_PX: tuple[float, ...] = (0.0, 12.0, 16.0, 24.0, 32.0, 48.0, float("inf"))


def recall_by_height(
    gts: Sequence[ImageBoxes],
    preds: Sequence[ImageBoxes],
    conf: float = CONTROLLER_CONFIDENCE,
    bins: Sequence[float] = HEIGHT_BINS_PX,
    iou_thr: float = 0.5,
) -> list[dict[str, float | int | None]]:
    """Recall per ground-truth box height bin (px): found = a prediction of the same class with
    score >= ``conf`` and IoU >= ``iou_thr`` (each prediction finds at most one box, best IoU
    first). Says where in the distance range a detector stops seeing signs."""
    preds, _ = drop_ignored(gts, preds, iou_thr)
    edges = np.asarray(bins, dtype=np.float64)
    n = np.zeros(len(edges) - 1, dtype=np.int64)
    hit = np.zeros(len(edges) - 1, dtype=np.int64)
    for g, p in zip(gts, preds, strict=True):
        assert p.scores is not None
        keep = p.scores >= conf
        pb, pc = p.boxes[keep], p.classes[keep]
        ious = box_iou(g.boxes, pb)
        ious[g.classes[:, None] != pc[None, :]] = 0.0
        found = np.zeros(len(g.boxes), dtype=bool)
        for gi, _ in _match_one_to_one(ious, iou_thr):
            found[gi] = True
        heights = g.boxes[:, 3] - g.boxes[:, 1]
        which = np.clip(np.searchsorted(edges, heights, side="right") - 1, 0, len(n) - 1)
        np.add.at(n, which, 1)
        np.add.at(hit, which, found.astype(np.int64))
    return [
        {
            "min_px": float(edges[i]),
            "max_px": float(edges[i + 1]) if np.isfinite(edges[i + 1]) else None,
            "boxes": int(n[i]),
            "recall": round(float(hit[i] / n[i]), 4) if n[i] else None,
        }
        for i in range(len(n))
    ]


@dataclass
class DetectionReport:
    """Results of :func:`evaluate_detections`. Per-class lists are indexed by class id."""

    class_names: list[str]
    conf: float
    ap50: list[float]
    ap50_95: list[float]
    precision: list[float]
    recall: list[float]
    n_gt: list[int]
    n_images: int
    confusion: np.ndarray = field(repr=False)
    n_ignored: int = 0  # predictions on ignore regions, left out of every figure

    @property
    def map50(self) -> float:
        """Mean AP@0.5 over classes that have ground truth."""
        v = np.array(self.ap50)
        return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")

    @property
    def map50_95(self) -> float:
        """Mean AP over IoU 0.50:0.05:0.95 and classes that have ground truth."""
        v = np.array(self.ap50_95)
        return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")

    def to_dict(self) -> dict:
        """JSON-ready summary (NaN becomes None)."""

        def clean(xs: list[float]) -> list[float | None]:
            return [None if not np.isfinite(x) else round(float(x), 4) for x in xs]

        per_class = {
            name: {
                "ap50": clean([self.ap50[i]])[0],
                "ap50_95": clean([self.ap50_95[i]])[0],
                "precision": clean([self.precision[i]])[0],
                "recall": clean([self.recall[i]])[0],
                "n_gt": self.n_gt[i],
            }
            for i, name in enumerate(self.class_names)
        }
        m50, m5095 = self.map50, self.map50_95
        return {
            "map50": None if not np.isfinite(m50) else round(m50, 4),
            "map50_95": None if not np.isfinite(m5095) else round(m5095, 4),
            "conf": self.conf,
            "n_images": self.n_images,
            "ignored_predictions": self.n_ignored,
            "per_class": per_class,
            "confusion": {
                "rows": "true class (last = background)",
                "cols": "predicted class (last = background)",
                "labels": [*self.class_names, "background"],
                "matrix": self.confusion.tolist(),
            },
        }


def evaluate_detections(
    gts: Sequence[ImageBoxes],
    preds: Sequence[ImageBoxes],
    class_names: Sequence[str],
    conf: float = CONTROLLER_CONFIDENCE,
) -> DetectionReport:
    """Evaluate predictions against ground truth, image by image (same order, same length).

    AP uses every prediction (confidence from 0), as COCO does; precision, recall and the
    confusion matrix use only predictions with score >= ``conf`` (the operating point).
    Predictions on the ground truth's ignore regions are removed first
    (:func:`ignored_predictions`) and counted in ``n_ignored``.
    """
    if len(gts) != len(preds):
        raise ValueError(
            f"evaluate_detections: {len(gts)} ground-truth images, {len(preds)} predicted"
        )
    for k, p in enumerate(preds):
        if p.scores is None:
            raise ValueError(f"evaluate_detections: prediction for image {k} has no scores")
    preds, n_ignored = drop_ignored(gts, preds)
    n_cls = len(class_names)
    for k, item in enumerate([*gts, *preds]):
        if len(item.classes) and (item.classes.min() < 0 or item.classes.max() >= n_cls):
            raise ValueError(
                f"evaluate_detections: class id out of range 0..{n_cls - 1} (item {k})"
            )
    ap50: list[float] = []
    ap50_95: list[float] = []
    prec: list[float] = []
    rec: list[float] = []
    n_gts: list[int] = []
    for c in range(n_cls):
        aps = []
        for t in IOU_THRESHOLDS:
            _, tp, n_gt = _match_class(gts, preds, c, t, conf=0.0)
            aps.append(average_precision(tp, n_gt))
        ap50.append(aps[0])
        ap50_95.append(float(np.mean(aps)) if n_gt else float("nan"))
        _, tp_op, n_gt = _match_class(gts, preds, c, 0.5, conf=conf)
        n_tp = int(tp_op.sum())
        prec.append(n_tp / len(tp_op) if len(tp_op) else float("nan"))
        rec.append(n_tp / n_gt if n_gt else float("nan"))
        n_gts.append(n_gt)
    cm = confusion_matrix(gts, preds, n_cls, conf=conf)
    return DetectionReport(
        class_names=list(class_names),
        conf=conf,
        ap50=ap50,
        ap50_95=ap50_95,
        precision=prec,
        recall=rec,
        n_gt=n_gts,
        n_images=len(gts),
        confusion=cm,
        n_ignored=n_ignored,
    )


def save_confusion_png(
    cm: np.ndarray, class_names: Sequence[str], path: str | Path, normalize: bool = True
) -> Path:
    """Plot the confusion matrix (rows true, columns predicted, + background) to a PNG.

    With ``normalize`` each row is divided by its total, so a cell reads "fraction of this true
    class predicted as that"; the raw count is printed in every non-empty cell.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [*class_names, "background"]
    if cm.shape != (len(labels), len(labels)):
        raise ValueError(f"confusion matrix shape {cm.shape} does not fit {len(labels)} labels")
    totals = cm.sum(axis=1, keepdims=True)
    shown = cm / np.maximum(totals, 1) if normalize else cm.astype(float)
    fig, ax = plt.subplots(figsize=(0.6 * len(labels) + 2.5, 0.6 * len(labels) + 2))
    im = ax.imshow(shown, cmap="Blues", vmin=0.0, vmax=1.0 if normalize else None)
    ax.set_xticks(range(len(labels)), labels, rotation=60, ha="right")
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            if cm[i, j]:
                color = "white" if shown[i, j] > 0.5 * (shown.max() or 1) else "black"
                ax.text(j, i, str(int(cm[i, j])), ha="center", va="center", fontsize=7, color=color)
    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
