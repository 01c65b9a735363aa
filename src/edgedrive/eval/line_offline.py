"""Offline line scores: a line model on labelled frames of a dataset, no simulator.

``edgedrive eval line --model M.onnx --data DATASET`` runs :func:`score_offline`: every frame
of the chosen split (``val`` by default) goes through the robot's own detector
(:class:`~edgedrive.perception.line.OnnxLineDetector`, its preprocessing from
``edgedrive.perception``; no torch) and its line point is compared with the label:

* the error is the Euclidean distance in px of the contract's 960x544 frame between the
  estimate and the label (the figure ``train line`` reports); mean, P95 and max, and the mean
  |x error|;
* a frame on which the detector says *lost* scores :data:`MISS_PX` (half the frame width, as
  :func:`~edgedrive.perception.line.tune_threshold` scores a miss: no better than a guess) and
  is counted (``lost``); ``found_px_mean`` is the mean over the other frames;
* overall, per session and per condition tag (``provenance.condition``), beside the
  ``threshold`` baseline (:class:`~edgedrive.perception.line.ThresholdLineDetector`, its grey
  level tuned with labels on the dataset's ``train`` split, nominal-light frames first, as
  the closed-loop eval tunes it on nominal frames; on the scored frames themselves when there
  is no train split, and the report says so);
* the worst frames of each model as a contact sheet, ``worst_<model>.png``: the label (green
  circle) and the estimate (red cross) drawn on the line crop.

Frame sizes. A line dataset's image is normally the 960x224 contract crop, labels in its
pixels. An image of the ``camera`` profile's size (a camera frame), or of that camera's line
crop (:meth:`edgedrive.camera.Camera.line_crop_rows`), is scored as the robot's line follower
sees it (:class:`~edgedrive.ros.camera_line.CameraLineDetector`: the camera's crop rows,
resized to the model's input), and its label and estimate are converted to the contract frame
(x scaled by 960 / width, y onto rows 160..384), so every figure is in px of the 960-px frame.

Nothing is dropped silently: index lines that carry no usable label (bad, outside the image,
duplicate, a split leak), frames excluded with ``dataset exclude``, images that cannot be read
or are of a size no camera explains, and the label app's frames saved without a point
(``no_line``, ``skipped``) are each counted by reason in ``results.json`` and the summary.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgedrive import contract
from edgedrive.errors import UserError
from edgedrive.eval.require import Metric

THRESHOLD = "threshold"
#: The error (px) a lost estimate scores: half the frame width, a guess at random.
MISS_PX = contract.FRAME_WIDTH / 2.0
#: Frames the baseline's threshold is tuned on (spread over the tuning split).
TUNE_FRAMES = 60
DEFAULT_WORST = 8
#: How the label app counts frames saved without a point (``dataset.json``'s ``labelling``).
UNLABELLED_STATUSES = ("no_line", "skipped", "unlabelled")

#: ``--require`` names of ``eval line --data`` (the worst of the given models counts).
LINE_OFFLINE_METRICS: dict[str, Metric] = {
    "px_mean": Metric(False, "mean error, px of the 960-px frame (lost frames 480), worst model"),
    "px_p95": Metric(False, "P95 error, px of the 960-px frame, worst model"),
    "px_max": Metric(False, "largest error, px of the 960-px frame, worst model"),
    "lost_frac": Metric(False, "share of the scored frames with no estimate, worst model"),
}


# --------------------------------------------------------------------------------------------
# Frame geometry: which camera an image comes from, and its pixels in the contract frame
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Geometry:
    """The sizes an image may have and how its pixels map to the contract's 960x544 frame."""

    camera: Any  # CameraSpec
    top: int
    bottom: int

    @classmethod
    def of(cls, camera: str) -> _Geometry:
        from edgedrive.camera import Camera, load_camera

        spec = load_camera(camera)
        top, bottom = Camera(spec).line_crop_rows()
        return cls(spec, top, bottom)

    def kind(self, size: tuple[int, int]) -> str | None:
        """``crop`` (the contract crop), ``camera`` (a frame of the camera profile),
        ``camera_crop`` (that camera's line crop) or None (no camera explains it)."""
        if size == (contract.CROP_WIDTH, contract.CROP_HEIGHT):
            return "crop"
        if size == (self.camera.width, self.camera.height):
            return "camera"
        if size == (self.camera.width, self.bottom - self.top):
            return "camera_crop"
        return None

    def to_frame(self, kind: str, x: float, y: float) -> tuple[float, float]:
        """Image px (x right, y down) of an image of ``kind`` -> contract frame px."""
        if kind == "crop":
            return contract.crop_to_frame(x, y)
        sx = contract.FRAME_WIDTH / self.camera.width
        sy = contract.CROP_HEIGHT / (self.bottom - self.top)
        row = y - self.top if kind == "camera" else y
        return x * sx, contract.CROP_TOP + row * sy

    def camera_frame(self, kind: str, img: np.ndarray) -> np.ndarray:
        """A camera-sized frame holding ``img``: a camera crop goes onto its rows (the rest
        black, never read), so the line follower's own crop takes it back unchanged."""
        if kind == "camera":
            return img
        frame = np.zeros((self.camera.height, self.camera.width, 3), np.uint8)
        frame[self.top : self.bottom] = img
        return frame

    def contract_crop(self, kind: str, img: np.ndarray) -> np.ndarray:
        """The image's line crop at the contract's 960x224 (for drawing and tuning)."""
        if kind == "crop":
            return img
        crop = img[self.top : self.bottom] if kind == "camera" else img
        size = (contract.CROP_WIDTH, contract.CROP_HEIGHT)
        return cv2.resize(crop, size, interpolation=cv2.INTER_AREA)


class _Scorer:
    """One model (an ONNX file or the threshold baseline) on frames of any :class:`_Geometry`
    kind; estimates in contract frame px."""

    def __init__(self, model: str, geometry: _Geometry, threshold: float | None) -> None:
        from edgedrive.perception.line import OnnxLineDetector, ThresholdLineDetector
        from edgedrive.ros.camera_line import CameraLineDetector

        self.name = model
        if model == THRESHOLD:
            self.detector: Any = ThresholdLineDetector(threshold=threshold)
            self.arch = f"threshold {threshold:g}"
        else:
            # A self-check that fails on this CPU is a warning: the scores show its effect.
            self.detector = OnnxLineDetector(model, threads=1, selfcheck="warn")
            spec = self.detector.spec
            self.arch = f"ONNX {spec.width}x{spec.height} input"
        self.geometry = geometry
        self.camera = CameraLineDetector(self.detector, geometry.camera)

    def point(self, kind: str, img: np.ndarray) -> tuple[float, float] | None:
        """The estimate in contract frame px, None when lost."""
        from edgedrive.types import Image

        if kind == "crop":
            est = self.detector.detect(img, "bgr8")
        else:
            frame = self.geometry.camera_frame(kind, img)
            _, est = self.camera.detect(Image(stamp=0.0, data=frame, encoding="bgr8"))
        if est.lost or not (math.isfinite(est.x_px) and math.isfinite(est.y_px)):
            return None
        return float(est.x_px), float(est.y_px)


# --------------------------------------------------------------------------------------------
# The figures
# --------------------------------------------------------------------------------------------


@dataclass
class _Rows:
    """Per scored frame of one model: error (px), |x error| (px), lost, and the estimate."""

    err: list[float] = field(default_factory=list)
    ex: list[float] = field(default_factory=list)
    lost: list[bool] = field(default_factory=list)
    pred: list[tuple[float, float] | None] = field(default_factory=list)

    def add(self, pred: tuple[float, float] | None, label: tuple[float, float]) -> None:
        self.pred.append(pred)
        if pred is None:
            self.err.append(MISS_PX)
            self.ex.append(MISS_PX)
            self.lost.append(True)
        else:
            self.err.append(math.hypot(pred[0] - label[0], pred[1] - label[1]))
            self.ex.append(abs(pred[0] - label[0]))
            self.lost.append(False)


def stats(err: np.ndarray, ex: np.ndarray, lost: np.ndarray) -> dict[str, Any]:
    """The figures of one set of frames (px of the 960-px frame; lost frames at MISS_PX)."""
    n = int(len(err))
    if n == 0:
        return {"frames": 0}
    found = ~lost
    return {
        "frames": n,
        "px_mean": float(err.mean()),
        "px_p95": float(np.percentile(err, 95)),
        "px_max": float(err.max()),
        "x_px_mean": float(ex.mean()),
        "lost": int(lost.sum()),
        "lost_frac": float(lost.mean()),
        "found_px_mean": float(err[found].mean()) if found.any() else None,
    }


def _grouped(keys: list[str], err: np.ndarray, ex: np.ndarray, lost: np.ndarray) -> dict:
    """:func:`stats` per key (a session or condition name per frame), keys sorted."""
    idx: dict[str, list[int]] = defaultdict(list)
    for i, k in enumerate(keys):
        idx[k].append(i)
    return {k: stats(err[v], ex[v], lost[v]) for k, v in sorted(idx.items())}


def _open(data: str | Path, split: str) -> tuple[Any, list[Any], Counter, dict[str, int]]:
    """The dataset (every line parsed, problems collected, not raised), the samples of
    ``split``, the index problems by reason (any split) and the exclusions in the split."""
    from edgedrive.data.dataset import SPLITS, Dataset
    from edgedrive.data.dataset import exclusions as excl
    from edgedrive.data.dataset.reader import parse_header, parse_samples
    from edgedrive.data.dataset.schema import HEADER_FILE, DatasetError, Problem

    if split != "all" and split not in SPLITS:
        raise UserError(f"--split: expected all or one of {', '.join(SPLITS)}, got {split!r}")
    root = Path(data)
    if root.name == HEADER_FILE:
        root = root.parent
    if not root.is_dir():
        raise DatasetError(f"{root}: not a directory (--data expects a dataset folder)")
    header = parse_header(root / HEADER_FILE, None)  # a bad header is an error naming it
    assert header is not None
    if header.task != "line":
        other = {"drive": "eval pilot --data", "boxes": "eval signs --data"}[header.task]
        raise UserError(
            f"{root}: task: expected 'line' (labelled line points), got {header.task!r}; "
            f"a {header.task} dataset is scored by `edgedrive {other}`"
        )
    problems: list[Problem] = []
    samples = parse_samples(root, header, problems)
    if any(p.reason == "missing_file" for p in problems):
        raise DatasetError(f"{root}: no samples.jsonl")
    in_force = excl.active(excl.read_log(root))
    parts = excl.partition(samples, in_force)
    ds = Dataset(root, header, parts.kept, parts.excluded, in_force)
    scored = list(ds) if split == "all" else ds.split(split)
    # Counted by the id of the exclusion that covers them.
    excluded = Counter(x for s, x in ds.excluded if split == "all" or s.split == split)
    return ds, scored, Counter(p.reason for p in problems), dict(excluded)


def _tuning_frames(ds: Any, split: str, scored: list[Any]) -> tuple[list[Any], str]:
    """The frames the baseline is tuned on, and what they are."""
    train = ds.split("train")
    if train:
        pool, what = train, "the dataset's train split"
        if split in ("train", "all"):
            what += f" (scored too, --split {split}: flatters it)"
    else:
        pool, what = scored, "the scored frames themselves (no train split: flatters it)"
    nominal = [s for s in pool if s.provenance.get("condition") in (None, "nominal")]
    if nominal and len(nominal) < len(pool):
        pool, what = nominal, what + ", nominal-light frames"
    if len(pool) > TUNE_FRAMES:  # evenly spread over the pool, in index order
        idx = np.linspace(0, len(pool) - 1, TUNE_FRAMES).round().astype(int)
        pool = [pool[i] for i in sorted(set(idx.tolist()))]
    return pool, what


def _tune(ds: Any, geometry: _Geometry, pool: list[Any]) -> tuple[float, int, Counter]:
    """The baseline's threshold tuned with labels on ``pool``: (value, frames used, frames
    left out by reason)."""
    from edgedrive.data.dataset import ImageFileError
    from edgedrive.perception.line import tune_threshold

    crops, xs, skipped = [], [], Counter()
    for s in pool:
        try:
            img = ds.load_image(s)
        except ImageFileError as err:
            skipped[err.reason] += 1
            continue
        kind = geometry.kind((img.shape[1], img.shape[0]))
        if kind is None:
            skipped["size_not_camera"] += 1
            continue
        crops.append(geometry.contract_crop(kind, img))
        xs.append(geometry.to_frame(kind, *s.point())[0])
    if not crops:
        raise UserError(
            f"{ds.root}: no readable frame to tune the threshold baseline on "
            f"({dict(skipped)}); give --threshold VALUE"
        )
    return float(tune_threshold(crops, xs)), len(crops), skipped


def _check_models(models: list[str]) -> None:
    """Refuse what is not an ONNX line model (a checkpoint with the export command to run)
    before the dataset is read."""
    from edgedrive.perception.onnx import check_model_file

    for m in models:
        if m != THRESHOLD:
            export = (
                f"`edgedrive export line --checkpoint {m} --out {Path(m).with_suffix('.onnx')}`"
            )
            check_model_file(m, "--model", expect="line", export=export)


def _stem(model: str) -> str:
    return Path(model).name.removesuffix(".onnx").replace(".", "_") if model != THRESHOLD else model


def _draw_tile(
    crop: np.ndarray, label: tuple[float, float], pred: tuple[float, float] | None
) -> np.ndarray:
    """The contract crop with the label (green circle) and the estimate (red cross)."""
    img = crop.copy()
    top = contract.CROP_TOP
    lx, ly = int(round(label[0])), int(round(label[1] - top))
    cv2.circle(img, (lx, ly), 12, (0, 255, 0), 3, cv2.LINE_AA)
    if pred is not None:
        px, py = int(round(pred[0])), int(round(pred[1] - top))
        cv2.drawMarker(img, (px, py), (0, 0, 255), cv2.MARKER_TILTED_CROSS, 28, 4, cv2.LINE_AA)
        cv2.line(img, (lx, ly), (px, py), (0, 0, 255), 1, cv2.LINE_AA)
    return img


def score_offline(
    models: list[str],
    data: str | Path,
    out: str | Path,
    *,
    split: str = "val",
    camera: str = "originbot_x3",
    threshold: float | None = None,
    worst: int = DEFAULT_WORST,
) -> dict[str, Any]:
    """Score each line model in ``models`` (ONNX files, or ``threshold``) on ``split`` of the
    line dataset ``data`` beside the threshold baseline; write ``results.json``,
    ``predictions_<model>.csv`` and ``worst_<model>.png`` under ``out``. ``camera``: the
    profile whose frames (or line crops) images of other sizes are; ``threshold``: the
    baseline's grey level (None: tuned, see the module docstring). Returns the report."""
    from edgedrive.data.dataset import ImageFileError
    from edgedrive.media import contact_sheet, write_png

    if not models:
        raise UserError("--model: expected at least one model")
    if worst < 0:
        raise UserError(f"--worst: expected >= 0, got {worst}")
    if threshold is not None and not 0 <= threshold <= 255:
        raise UserError(f"--threshold: expected a grey level in [0, 255], got {threshold}")
    _check_models(models)
    geometry = _Geometry.of(camera)
    ds, samples, index_problems, excluded = _open(data, split)
    if not samples:
        raise UserError(
            f"{ds.root}: no frames in split {split!r} (splits: "
            + ", ".join(f"{k} {len(ds.split(k))}" for k in ("train", "val", "test"))
            + "); give --split all or another split"
        )
    names = list(dict.fromkeys(models))  # a model given twice is scored once
    baseline_added = THRESHOLD not in names
    all_models = names + ([THRESHOLD] if baseline_added else [])
    tuned: dict[str, Any] = {}
    if threshold is None:
        pool, what = _tuning_frames(ds, split, samples)
        threshold, used, skipped = _tune(ds, geometry, pool)
        tuned = {"tuned_on": what, "frames": used, "left_out": dict(skipped)}
    else:
        tuned = {"tuned_on": "given (--threshold)"}
    scorers = [_Scorer(m, geometry, threshold) for m in all_models]
    stems: dict[str, str] = {}
    for m in all_models:  # one file name per model, two model.onnx in two folders included
        stem = _stem(m)
        stems[m] = stem if stem not in stems.values() else f"{stem}_{len(stems)}"

    rows = {m: _Rows() for m in all_models}
    kept: list[tuple[Any, str, tuple[float, float]]] = []  # sample, kind, label in frame px
    not_scored: Counter = Counter()
    for s in samples:
        try:
            img = ds.load_image(s)
        except ImageFileError as err:
            not_scored[f"unreadable: {err.reason}"] += 1
            continue
        kind = geometry.kind((img.shape[1], img.shape[0]))
        if kind is None:
            not_scored["size_not_camera"] += 1
            continue
        label = geometry.to_frame(kind, *s.point())
        kept.append((s, kind, label))
        for sc in scorers:
            rows[sc.name].add(sc.point(kind, img), label)
    if not kept:
        raise UserError(
            f"{ds.root}: no frame of split {split!r} could be scored ({dict(not_scored)}); "
            f"images must be the 960x224 crop or camera {geometry.camera.name}'s frame "
            f"({geometry.camera.width}x{geometry.camera.height}) or line crop (--camera)"
        )
    for i, n in sorted(excluded.items()):
        not_scored[f"excluded: {i}"] += n
    labelling = (ds.header.model_extra or {}).get("labelling")
    label_log = (
        {k: int(labelling[k]) for k in UNLABELLED_STATUSES if isinstance(labelling.get(k), int)}
        if isinstance(labelling, dict)
        else {}
    )

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sessions = [s.session for s, _, _ in kept]
    conditions = [s.provenance.get("condition") or "unknown" for s, _, _ in kept]
    report: dict[str, Any] = {
        "data": str(ds.root),
        "split": split,
        "camera": geometry.camera.name,
        "units": "px of the 960x544 contract frame; a lost frame scores "
        f"{MISS_PX:g} px and is counted",
        "frames": {
            "in_split": len(samples) + sum(excluded.values()),
            "scored": len(kept),
            "not_scored": dict(sorted(not_scored.items())),
            "index_problems_any_split": dict(sorted(index_problems.items())),
            "label_log_without_point": label_log,
            "image_kinds": dict(Counter(k for _, k, _ in kept)),
        },
        "sessions": sorted(set(sessions)),
        "conditions": sorted(set(conditions)),
        "threshold": {"value": threshold, **tuned},
        "models": [],
    }
    for sc in scorers:
        r = rows[sc.name]
        err, ex, lost = np.array(r.err), np.array(r.ex), np.array(r.lost, dtype=bool)

        order = np.argsort(-err, kind="stable")[:worst]
        worst_rows = []
        tiles = []
        for i in order.tolist():
            s, kind, label = kept[i]
            pred = r.pred[i]
            worst_rows.append({
                "id": s.id, "session": s.session, "condition": conditions[i],
                "error_px": float(err[i]), "label": list(label),
                "pred": list(pred) if pred is not None else None,
            })  # fmt: skip
            crop = geometry.contract_crop(kind, ds.load_image(s))
            what = "lost" if pred is None else f"{err[i]:.0f} px"
            tiles.append((f"{s.id} ({conditions[i]}): {what}", _draw_tile(crop, label, pred)))
        stem = stems[sc.name]
        sheet = f"worst_{stem}.png"
        if tiles:
            write_png(out / sheet, contact_sheet(tiles, columns=2, width=480))
        with open(out / f"predictions_{stem}.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(["id", "session", "condition", "label_x", "label_y", "pred_x", "pred_y",
                        "lost", "error_px"])  # fmt: skip
            for (s, _, label), cond, p, e, lo in zip(
                kept, conditions, r.pred, r.err, r.lost, strict=True
            ):
                xy = ("", "") if p is None else (f"{p[0]:.3f}", f"{p[1]:.3f}")
                w.writerow([s.id, s.session, cond, f"{label[0]:.3f}", f"{label[1]:.3f}", *xy,
                            int(lo), f"{e:.3f}"])  # fmt: skip
        report["models"].append({
            "model": sc.name, "arch": sc.arch,
            "baseline": sc.name == THRESHOLD and baseline_added,
            "overall": stats(err, ex, lost),
            "per_session": _grouped(sessions, err, ex, lost),
            "per_condition": _grouped(conditions, err, ex, lost),
            "worst": worst_rows, "sheet": sheet if tiles else None,
            "predictions": f"predictions_{stem}.csv",
        })  # fmt: skip
    report["table"] = format_table(report)
    (out / "results.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    return report


def verdict_values(report: dict[str, Any]) -> dict[str, float | None]:
    """The worst given model's figure for each of :data:`LINE_OFFLINE_METRICS` (the baseline
    that was only added beside them does not count)."""
    given = [m for m in report["models"] if not m["baseline"]]
    values: dict[str, float | None] = {}
    for key, m in LINE_OFFLINE_METRICS.items():
        vals = [float(r["overall"][key]) for r in given if r["overall"].get(key) is not None]
        values[key] = ((min if m.higher_is_better else max)(vals)) if vals else None
    return values


def _cell(s: dict[str, Any] | None) -> str:
    if not s or not s.get("frames"):
        return "- | -"
    return f"{s['px_mean']:.1f} / {s['px_p95']:.1f} / {s['px_max']:.1f} | {s['lost']}"


def format_table(report: dict[str, Any]) -> list[str]:
    """A Markdown table: one row per group (all, each session, each condition), per model
    mean / P95 / max error (px) and lost frames."""
    models = report["models"]
    head = "| frames | " + " | ".join(
        f"{Path(m['model']).name} mean / P95 / max px | lost" for m in models
    )
    lines = [f"| group {head} |", "|---|---|" + "---|---|" * len(models)]
    groups: list[tuple[str, str | None, str | None]] = [("all", None, None)]
    groups += [(f"session {k}", "per_session", k) for k in report["sessions"]]
    groups += [(f"condition {k}", "per_condition", k) for k in report["conditions"]]
    for name, where, key in groups:
        cells = [m["overall"] if where is None else m[where].get(key) for m in models]
        frames = cells[0]["frames"] if cells and cells[0] else 0
        lines.append(f"| {name} | {frames} | " + " | ".join(_cell(c) for c in cells) + " |")
    return lines


def format_lines(report: dict[str, Any]) -> list[str]:
    """The summary the CLI prints: what was scored, what was not and why, the table."""
    f = report["frames"]
    t = report["threshold"]
    lines = [
        f"{report['data']} split {report['split']}: {f['scored']} of {f['in_split']} frames "
        f"scored, {len(report['sessions'])} sessions, conditions "
        f"{', '.join(report['conditions'])}; errors in {report['units']}",
        f"threshold baseline: grey level {t['value']:g}, "
        + (
            f"tuned on {t['frames']} frames of {t['tuned_on']}" if "frames" in t else t["tuned_on"]
        ),  # fmt: skip
    ]
    for reason, n in f["not_scored"].items():
        lines.append(f"  not scored: {reason}: {n}")
    for reason, n in f["index_problems_any_split"].items():
        lines.append(
            f"  not scored: samples.jsonl lines without a usable label ({reason}): {n} "
            "(`edgedrive dataset validate` lists them)"
        )
    for status, n in f["label_log_without_point"].items():
        if n:
            lines.append(f"  not scored: label log frames saved as {status}: {n}")
    lines += report["table"]
    for m in report["models"]:
        if m["sheet"]:
            lines.append(f"  {m['model']}: worst frames in {m['sheet']}")
    return lines
