"""The road-sign detector (seed 002): build, train, evaluate and export to ONNX.

The detector is torchvision's SSDlite (MobileNetV3-Large backbone, BSD-3-Clause), built with
``weights=None, weights_backbone=None`` (nothing is downloaded) and adapted to seed 002's small
300x150 px images: the model's own transform resizes to ``input_size`` (320x160 px, not the
320x320 square), and the default-box scales start at 5% of the image instead of 20% so that
8..20 px signs have matching anchors. FCOS and RetinaNet (MobileNetV3-FPN backbone) are
available as ``arch`` for comparison; see docs/detector.md for the measurements behind the choice.

Labels: torchvision reserves label 0 for background, so network label = class_id + 1.

Augmentation: photometric jitter (``torchvision.transforms.v2.ColorJitter``) and a horizontal flip
that **swaps the class** of direction-bearing signs (``edgedrive.signs.flip_permutation``). Faces
with text (speed, stop) are not mirror images of any class, so an image holding one is never
flipped (the seed's advice, "no left/right flip", is kept for them).

The checkpoint is a plain dict of tensors and primitives (``torch.load(weights_only=True)``).
The ONNX graph takes ``input`` float32 (1, 3, 150, 300) RGB in [0, 1] and returns ``boxes``
(N, 4) xyxy in input px, ``scores`` (N,) and ``labels`` (N,) int64 (class_id + 1); resizing,
normalization, box decoding and per-class NMS are in the graph.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final, Literal

import cv2
import numpy as np
import torch
from torch import nn
from torchvision.models.detection import FCOS, RetinaNet, ssdlite320_mobilenet_v3_large
from torchvision.models.detection.anchor_utils import AnchorGenerator, DefaultBoxGenerator
from torchvision.models.detection.backbone_utils import mobilenet_backbone
from torchvision.models.detection.transform import GeneralizedRCNNTransform
from torchvision.transforms import v2

from edgedrive.eval.detection_metrics import ImageBoxes, evaluate_detections, save_confusion_png
from edgedrive.learn.sign_synth import IMAGE_HEIGHT, IMAGE_WIDTH, BoxSample, read_boxes_dataset
from edgedrive.signs import SIGN_CLASSES, flip_permutation
from edgedrive.sim.sign_faces import MIRROR_SYMMETRIC

Arch = Literal["ssdlite", "fcos", "retinanet"]
CHECKPOINT_FORMAT: Final = "edgedrive-sign-detector"
CHECKPOINT_VERSION: Final = 1
DEFAULT_INPUT_SIZE: Final = (320, 160)  # width, height px fed to the network after resizing
DEFAULT_OPSET: Final = 17
ONNX_INPUT: Final = "input"
ONNX_OUTPUTS: Final = ("boxes", "scores", "labels")


def build_detector(
    arch: Arch = "ssdlite",
    num_classes: int = len(SIGN_CLASSES),
    input_size: tuple[int, int] = DEFAULT_INPUT_SIZE,
) -> nn.Module:
    """A randomly initialised torchvision detector for ``num_classes`` classes (+ background).

    ``input_size`` is (width, height) in px; images of any size are resized to it in the model.
    """
    w, h = input_size
    n = num_classes + 1
    if arch == "ssdlite":
        m = ssdlite320_mobilenet_v3_large(weights=None, weights_backbone=None, num_classes=n)
        # Same normalization as the builder, but a 2:1 input instead of the 320x320 square.
        m.transform = GeneralizedRCNNTransform(
            min(w, h), max(w, h), [0.5] * 3, [0.5] * 3, size_divisible=1, fixed_size=(w, h)
        )
        # Same aspect ratios (so the head still fits), smaller scales: signs are 8..70 px tall.
        m.anchor_generator = DefaultBoxGenerator([[2, 3]] * 6, min_ratio=0.05, max_ratio=0.6)
        m.detections_per_img = 50
        m.topk_candidates = 200
        return m
    if arch in ("fcos", "retinanet"):
        bb = mobilenet_backbone(
            backbone_name="mobilenet_v3_large", weights=None, fpn=True, trainable_layers=6
        )
        if arch == "fcos":
            ag = AnchorGenerator(sizes=((16,), (32,), (64,)), aspect_ratios=((1.0,),) * 3)
            m = FCOS(bb, n, min_size=h, max_size=w, anchor_generator=ag)
        else:
            ag = AnchorGenerator(
                sizes=((16, 24), (32, 48), (64, 96)), aspect_ratios=((0.5, 1.0, 2.0),) * 3
            )
            m = RetinaNet(bb, n, min_size=h, max_size=w, anchor_generator=ag)
        m.detections_per_img = 50
        return m
    raise ValueError(f"unknown detector arch {arch!r}; expected one of ssdlite, fcos, retinanet")


# ---------------------------------------------------------------- data


def _load_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"{path}: image missing or unreadable")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _flippable(sample: BoxSample, classes: Sequence[str]) -> bool:
    """An image may be flipped only if every sign in it has a correct mirror class."""
    perm = flip_permutation()
    return all(
        perm[b.class_id] != b.class_id or classes[b.class_id] in MIRROR_SYMMETRIC
        for b in sample.boxes
    )


def _to_target(sample: BoxSample, width: int, flip: bool) -> dict[str, torch.Tensor]:
    perm = flip_permutation()
    boxes, labels = [], []
    for b in sample.boxes:
        if flip:
            boxes.append([width - b.x2, b.y1, width - b.x1, b.y2])
            labels.append(perm[b.class_id] + 1)
        else:
            boxes.append([b.x1, b.y1, b.x2, b.y2])
            labels.append(b.class_id + 1)
    return {
        "boxes": torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
        "labels": torch.tensor(labels, dtype=torch.int64),
    }


class _Augment:
    """Training augmentation: colour jitter, and flip-with-class-swap where that is correct."""

    def __init__(self, classes: Sequence[str], flip_prob: float, rng: np.random.Generator):
        self.classes = classes
        self.flip_prob = flip_prob
        self.rng = rng
        self.jitter = v2.ColorJitter(brightness=0.3, contrast=0.3, saturation=0.3, hue=0.03)

    def __call__(self, sample: BoxSample) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        rgb = _load_rgb(sample.image)
        flip = self.rng.random() < self.flip_prob and _flippable(sample, self.classes)
        if flip:
            rgb = np.ascontiguousarray(rgb[:, ::-1])
        t = torch.from_numpy(rgb).permute(2, 0, 1)  # uint8 CHW
        t = self.jitter(t).float().div_(255.0)
        return t, _to_target(sample, rgb.shape[1], flip)


def _as_input(rgb: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)


# ---------------------------------------------------------------- checkpoints


def save_detector_checkpoint(path: str | Path, model: nn.Module, meta: dict[str, Any]) -> Path:
    """Save weights and JSON-able metadata as a ``weights_only``-loadable dict."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "meta": meta,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    tmp = p.with_suffix(p.suffix + ".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(p)
    return p


def load_detector_checkpoint(path: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """Load a checkpoint with ``weights_only=True``; returns (model in eval mode, meta)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: checkpoint not found")
    ckpt = torch.load(p, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{p}: format: expected {CHECKPOINT_FORMAT!r}")
    meta = ckpt["meta"]
    model = build_detector(meta["arch"], len(meta["classes"]), tuple(meta["input_size"]))
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return model, meta


# ---------------------------------------------------------------- evaluation


def _gt_of(sample: BoxSample) -> ImageBoxes:
    return ImageBoxes.make(
        [[b.x1, b.y1, b.x2, b.y2] for b in sample.boxes], [b.class_id for b in sample.boxes]
    )


@torch.no_grad()
def predict_torch(
    model: nn.Module, samples: Sequence[BoxSample], batch: int = 16
) -> list[ImageBoxes]:
    """Run the torch model over samples; boxes in image px, class ids 0-based."""
    model.eval()
    dev = next(model.parameters()).device
    out: list[ImageBoxes] = []
    for i in range(0, len(samples), batch):
        imgs = [_as_input(_load_rgb(s.image)).to(dev) for s in samples[i : i + batch]]
        for d in model(imgs):
            out.append(
                ImageBoxes.make(
                    d["boxes"].cpu().numpy(),
                    (d["labels"].cpu().numpy() - 1),
                    d["scores"].cpu().numpy(),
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
    rep = evaluate_detections([_gt_of(s) for s in samples], preds, classes, conf=conf)
    if png is not None:
        save_confusion_png(rep.confusion, classes, png)
    d = rep.to_dict()
    rec = [r for r in rep.recall if np.isfinite(r)]
    d["min_class_recall"] = round(float(min(rec)), 4) if rec else None
    return d


# ---------------------------------------------------------------- training


def _lr_at(progress: float, base_lr: float, warmup: float = 0.03) -> float:
    """Linear warm-up, then cosine decay to 2% of ``base_lr``; progress in [0, 1]."""
    if progress < warmup:
        return base_lr * (0.1 + 0.9 * progress / warmup)
    p = (progress - warmup) / (1 - warmup)
    return base_lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, p))))


def train_detector(
    data_dir: str | Path,
    out_dir: str | Path,
    *,
    epochs: int | None = None,
    time_budget_s: float | None = None,
    seed: int = 0,
    arch: Arch = "ssdlite",
    batch_size: int = 16,
    lr: float = 3e-3,
    weight_decay: float = 1e-4,
    flip_prob: float = 0.5,
    conf: float = 0.6,
    threads: int | None = None,
    device: str | None = None,
    log_every: int = 20,
) -> dict[str, Any]:
    """Train on split ``train``, evaluate on ``val`` and ``test``; write the run to ``out_dir``.

    Stops after ``epochs`` or after ``time_budget_s`` seconds of training, whichever comes first
    (give at least one). The learning-rate schedule follows progress through whichever limit is
    set (the time budget when both are). Writes ``detector.pt`` (weights-only checkpoint),
    ``metrics.json`` and ``confusion_{val,test}.png``; returns the metrics dict.
    """
    if epochs is None and time_budget_s is None:
        raise ValueError("train_detector: give epochs or time_budget_s")
    if threads is not None:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    classes, samples = read_boxes_dataset(data_dir)
    if tuple(classes) != SIGN_CLASSES:
        raise ValueError(f"{data_dir}: classes: expected {list(SIGN_CLASSES)}, got {classes}")
    by_split = {s: [x for x in samples if x.split == s] for s in ("train", "val", "test")}
    train = by_split["train"]
    if not train:
        raise ValueError(f"{data_dir}: no samples with split 'train'")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    model = build_detector(arch, len(classes)).to(dev)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    aug = _Augment(classes, flip_prob, rng)
    steps_per_epoch = math.ceil(len(train) / batch_size)
    total_steps = epochs * steps_per_epoch if epochs is not None else None
    history: list[dict[str, float]] = []
    t0 = time.perf_counter()
    step = 0
    epoch = 0
    seen = 0
    stop = False
    while not stop:
        model.train()
        order = rng.permutation(len(train))
        for b in range(steps_per_epoch):
            elapsed = time.perf_counter() - t0
            if time_budget_s is not None:
                progress = elapsed / time_budget_s
            else:
                assert total_steps is not None
                progress = step / total_steps
            if progress >= 1.0:
                stop = True
                break
            for g in opt.param_groups:
                g["lr"] = _lr_at(progress, lr)
            batch = [aug(train[i]) for i in order[b * batch_size : (b + 1) * batch_size]]
            imgs = [x.to(dev) for x, _ in batch]
            tgts = [{k: v.to(dev) for k, v in t.items()} for _, t in batch]
            losses = model(imgs, tgts)
            loss = sum(losses.values())
            if not torch.isfinite(loss):
                raise FloatingPointError(f"train_detector: loss is {loss.item()} at step {step}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            step += 1
            seen += len(batch)
            if step % log_every == 0:
                history.append(
                    {
                        "step": step,
                        "t_s": round(time.perf_counter() - t0, 1),
                        "loss": round(float(loss.item()), 4),
                        **{k: round(float(v.item()), 4) for k, v in losses.items()},
                    }
                )
                print(json.dumps(history[-1]), flush=True)
        else:
            epoch += 1
            if epochs is not None and epoch >= epochs:
                stop = True
    train_s = time.perf_counter() - t0

    meta = {
        "arch": arch,
        "classes": list(classes),
        "input_size": list(DEFAULT_INPUT_SIZE),
        "image_size": [IMAGE_WIDTH, IMAGE_HEIGHT],
        "label_offset": 1,
        "seed": seed,
    }
    save_detector_checkpoint(out / "detector.pt", model, meta)
    metrics: dict[str, Any] = {
        "arch": arch,
        "train_s": round(train_s, 1),
        "steps": step,
        "epochs_completed": epoch,
        "images_seen": seen,
        "train_images_per_s": round(seen / max(train_s, 1e-9), 2),
        "threads": torch.get_num_threads(),
        "device": str(dev),
        "n_train": len(train),
        "history": history,
    }
    model.eval()
    for split in ("val", "test"):
        if by_split[split]:
            preds = predict_torch(model, by_split[split])
            metrics[split] = evaluate_split(
                preds, by_split[split], classes, conf, png=out / f"confusion_{split}.png"
            )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    return metrics


# ---------------------------------------------------------------- export


class _OnnxWrapper(nn.Module):
    """A single NCHW tensor in, flat (boxes, scores, labels) out: what ONNX Runtime sees."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        d = self.model([x[0]])[0]
        return d["boxes"], d["scores"], d["labels"]


def export_detector_onnx(
    checkpoint: str | Path,
    onnx_path: str | Path,
    opset: int = DEFAULT_OPSET,
    score_thresh: float = 0.01,
) -> Path:
    """Export a checkpoint to ONNX (TorchScript exporter) with decoding and NMS in the graph.

    ``score_thresh`` is the in-graph floor (the runtime applies its own, higher, confidence);
    metadata (classes, sizes, label offset) is stored in the model's ``metadata_props``.
    """
    import onnx

    model, meta = load_detector_checkpoint(checkpoint)
    model.score_thresh = score_thresh
    w, h = meta["image_size"]
    dummy = torch.rand(1, 3, h, w)
    out = Path(onnx_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    # The tracer warns about every Python int in torchvision's postprocessing; the shapes
    # are fixed by the metadata's image size, so those constants are the intended ones.
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(
            _OnnxWrapper(model).eval(),
            (dummy,),
            str(out),
            input_names=[ONNX_INPUT],
            output_names=list(ONNX_OUTPUTS),
            opset_version=opset,
            dynamo=False,
            dynamic_axes={k: {0: "n"} for k in ONNX_OUTPUTS},
        )
    m = onnx.load(str(out))
    for k, v in {
        "edgedrive_format": CHECKPOINT_FORMAT,
        "classes": json.dumps(meta["classes"]),
        "image_size": json.dumps(meta["image_size"]),
        "label_offset": str(meta["label_offset"]),
        "arch": meta["arch"],
    }.items():
        entry = m.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(m)
    onnx.save(m, str(out))
    return out


def evaluate_onnx(
    onnx_path: str | Path,
    data_dir: str | Path,
    split: str = "test",
    conf: float = 0.6,
    threads: int = 1,
    png: str | Path | None = None,
    agnostic_iou: float | None = 0.7,
) -> dict[str, Any]:
    """Metrics of the exported model through the robot-side runtime (``OnnxSignDetector``).

    ``agnostic_iou`` is the runtime's class-agnostic NMS (None: per-class NMS only, as in torch).
    """
    from edgedrive.perception.detector import OnnxSignDetector

    classes, samples = read_boxes_dataset(data_dir)
    chosen = [s for s in samples if s.split == split]
    if not chosen:
        raise ValueError(f"{data_dir}: no samples with split {split!r}")
    det = OnnxSignDetector(onnx_path, threads=threads, conf=0.0, agnostic_iou=agnostic_iou)
    preds = []
    for s in chosen:
        bgr = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"{s.image}: image missing or unreadable")
        dets = det.detect(bgr)
        preds.append(
            ImageBoxes.make(
                [[d.x1, d.y1, d.x2, d.y2] for d in dets],
                [d.class_id for d in dets],
                [d.confidence for d in dets],
            )
        )
    return evaluate_split(preds, chosen, classes, conf, png=Path(png) if png else None)
