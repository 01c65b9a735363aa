"""The road-sign detector (seed 002): build, train, evaluate and export to ONNX.

The default detector (``arch="fcos_tiny"``) is torchvision's FCOS (anchor-free; its own head
with GroupNorm, focal/GIoU/centerness losses, target assignment and NMS; BSD-3-Clause) on a small
backbone built here from standard layers: five conv-BN-ReLU stages (16..128 channels, each
halving the resolution) and torchvision's ``FeaturePyramidNetwork`` on strides 8, 16 and 32 px.
It takes seed 002's 300x150 px images at their native size (no upscaling) and is built with
random weights (nothing is downloaded). About 40x fewer multiply-adds than SSDlite-MobileNetV3,
so a CPU trains it for many epochs in minutes; docs/detector.md has the measurements.
``"ssdlite"``, ``"fcos"`` and ``"retinanet"`` (MobileNetV3-Large backbones) stay available for
comparison.

Labels: torchvision reserves label 0 for background, so network label = class_id + 1.

Augmentation: photometric (gain, contrast, saturation, colour tint, a directional shading ramp,
gamma, sensor noise; torchvision ``transforms.v2.functional`` where it has the operation) and a
horizontal flip that **swaps the class** of direction-bearing signs
(``edgedrive.signs.flip_permutation``). Faces with text (speed, stop) are not mirror images of any
class, so an image holding one is never flipped (the seed's advice, "no left/right flip", is kept
for them).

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
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal, get_args

import cv2
import numpy as np
import torch
from torch import nn
from torchvision.models.detection import FCOS, RetinaNet, ssdlite320_mobilenet_v3_large
from torchvision.models.detection.anchor_utils import AnchorGenerator, DefaultBoxGenerator
from torchvision.models.detection.backbone_utils import mobilenet_backbone
from torchvision.models.detection.fcos import FCOSHead
from torchvision.models.detection.ssd import SSD, SSDHead
from torchvision.models.detection.transform import GeneralizedRCNNTransform
from torchvision.ops import FeaturePyramidNetwork
from torchvision.transforms.v2 import functional as TF

from edgedrive.eval.detection_metrics import (
    ImageBoxes,
    box_iou,
    evaluate_detections,
    ignored_predictions,
    recall_by_height,
    save_confusion_png,
)
from edgedrive.learn.sign_classifier import (
    DEFAULT_CLASSIFIER_NORM,
    MAX_CROPS,
    ClassifierNorm,
    SignClassifier,
    TwoStageSignDetector,
    conv_bn_relu,
    crop,
    fit_calibration,
    square_rois,
)
from edgedrive.learn.sign_synth import (
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    BoxSample,
    SignBox,
    read_boxes_dataset,
)
from edgedrive.signs import SIGN_CLASSES, SIGN_IGNORE_REASONS, flip_permutation
from edgedrive.sim.sign_faces import MIRROR_SYMMETRIC

Arch = Literal["fcos_cls", "fcos_tiny", "ssd_tiny", "ssdlite", "fcos", "retinanet"]
ARCHS: Final[tuple[str, ...]] = get_args(Arch)
DEFAULT_ARCH: Final = "fcos_cls"
# Network input (width, height) px per arch; images of any size are resized to it in the model.
INPUT_SIZES: Final[dict[str, tuple[int, int]]] = {
    "fcos_cls": (IMAGE_WIDTH, IMAGE_HEIGHT),
    "fcos_tiny": (IMAGE_WIDTH, IMAGE_HEIGHT),
    "ssd_tiny": (IMAGE_WIDTH, IMAGE_HEIGHT),
    "ssdlite": (320, 160),
    "fcos": (IMAGE_WIDTH, IMAGE_HEIGHT),
    "retinanet": (IMAGE_WIDTH, IMAGE_HEIGHT),
}
DEFAULT_INPUT_SIZE: Final = INPUT_SIZES[DEFAULT_ARCH]
CHECKPOINT_FORMAT: Final = "edgedrive-sign-detector"
CHECKPOINT_VERSION: Final = 1
DEFAULT_OPSET: Final = 17
ONNX_INPUT: Final = "input"
ONNX_OUTPUTS: Final = ("boxes", "scores", "labels")

# fcos_tiny: channels and extra 3x3 convs per stage (each stage starts with a stride-2 conv),
# the stages that feed the FPN (strides 8, 16, 32 px) and the FPN/head width.
TINY_WIDTHS: Final = (16, 32, 64, 128, 128)
TINY_DEPTHS: Final = (0, 0, 1, 1, 1)
TINY_LEVELS: Final = (2, 3, 4)
TINY_FPN_CHANNELS: Final = 32
BOX_SCORE_FLOOR: Final = 0.15  # fcos_cls: first-stage boxes below this are not classified
# fcos_cls: backbone stages that feed the FPN, strides 4, 8, 16 px. A stride-4 level gives a
# 10 px sign ~4 FCOS locations instead of ~1; it halves training images/s and still won at
# equal time (docs/detector.md).
BOX_LEVELS: tuple[int, ...] = (1, 2, 3)
# fcos_cls: FCOS anchor size / stride. FCOS trains a location on the boxes whose largest
# centre-to-side distance lies in 4x..8x its anchor size. With anchor = stride, signs up to
# ~48 px tall fell to the stride-4 level, whose features see little more than 20 px; at 0.5
# that level takes signs up to ~24 px, stride 8 ~24-40 px and stride 16 the larger ones
# (docs/detector.md). torchvision rounds anchor corners to whole px: stride x scale must be
# an even integer.
BOX_ANCHOR_SCALE: float = 0.5
TINY_HEAD_CONVS: Final = 2
# ssd_tiny: square anchor sides per FPN level, px (a sqrt(2) progression: every sign 8..70 px
# overlaps one by IoU >= 0.5), and height/width ratios (yawed faces are taller than wide).
SSD_TINY_FPN_CHANNELS: Final = 64
SSD_TINY_SIZES: Final = ((10, 14), (20, 28), (40, 56))
SSD_TINY_RATIOS: Final = (1.0, 1.4)


class TinyFPNBackbone(nn.Module):
    """Conv-BN-ReLU stages (each halving the resolution) and a torchvision FPN.

    ``forward`` maps an (N, 3, H, W) batch to an ordered dict of FPN maps, finest first, each
    with ``out_channels`` channels; level ``i`` of ``levels`` has stride ``2 ** (i + 1)`` px.
    """

    def __init__(
        self,
        widths: Sequence[int] = TINY_WIDTHS,
        depths: Sequence[int] = TINY_DEPTHS,
        levels: Sequence[int] = TINY_LEVELS,
        fpn_channels: int = TINY_FPN_CHANNELS,
    ):
        super().__init__()
        if len(widths) != len(depths) or not levels or max(levels) >= len(widths):
            raise ValueError(f"TinyFPNBackbone: bad widths {widths} / depths {depths} / {levels}")
        stages, c = [], 3
        for w, d in zip(widths, depths, strict=True):
            stages.append(
                nn.Sequential(conv_bn_relu(c, w, 2), *[conv_bn_relu(w, w) for _ in range(d)])
            )
            c = w
        self.stages = nn.ModuleList(stages)
        self.levels = tuple(levels)
        self.fpn = FeaturePyramidNetwork([widths[i] for i in self.levels], fpn_channels)
        self.out_channels = fpn_channels
        self.strides = tuple(2 ** (i + 1) for i in self.levels)

    def forward(self, x: torch.Tensor) -> OrderedDict[str, torch.Tensor]:
        feats: OrderedDict[str, torch.Tensor] = OrderedDict()
        for i, stage in enumerate(self.stages):
            x = stage(x)
            if i in self.levels:
                feats[str(i)] = x
        return self.fpn(feats)


def build_detector(
    arch: Arch = DEFAULT_ARCH,
    num_classes: int = len(SIGN_CLASSES),
    input_size: tuple[int, int] | None = None,
    box_levels: Sequence[int] | None = None,
    box_anchor_scale: float | None = None,
    classifier_norm: ClassifierNorm = DEFAULT_CLASSIFIER_NORM,
) -> nn.Module:
    """A randomly initialised torchvision detector for ``num_classes`` classes (+ background).

    ``input_size`` is (width, height) in px (default: ``INPUT_SIZES[arch]``); images of any size
    are resized to it in the model. ``box_levels``: the backbone stages feeding the FPN of
    ``fcos_cls``'s box stage (default ``BOX_LEVELS``), ``box_anchor_scale`` its anchor size /
    stride (default ``BOX_ANCHOR_SCALE``), ``classifier_norm`` its classifier's input scaling;
    checkpoints store all three.
    """
    if arch not in ARCHS:
        raise ValueError(f"unknown detector arch {arch!r}; expected one of {', '.join(ARCHS)}")
    w, h = input_size or INPUT_SIZES[arch]
    n = num_classes + 1
    if arch == "fcos_cls":
        # FCOS's sigmoid classification needs no background logit: one class, label 0.
        # Boxes under BOX_SCORE_FLOOR end far below any useful confidence once calibrated
        # (measured, docs/detector.md), and each kept box costs a classifier run.
        box = _fcos_tiny(
            1,
            w,
            h,
            detections=MAX_CROPS,
            score_thresh=BOX_SCORE_FLOOR,
            levels=tuple(box_levels or BOX_LEVELS),
            anchor_scale=BOX_ANCHOR_SCALE if box_anchor_scale is None else box_anchor_scale,
        )
        return TwoStageSignDetector(box, SignClassifier(num_classes, norm=classifier_norm))
    if arch == "fcos_tiny":
        return _fcos_tiny(n, w, h)
    if arch == "ssd_tiny":
        bb = TinyFPNBackbone(fpn_channels=SSD_TINY_FPN_CHANNELS)
        ag = AnchorGenerator(SSD_TINY_SIZES, (SSD_TINY_RATIOS,) * len(SSD_TINY_SIZES))
        head = SSDHead([bb.out_channels] * len(bb.strides), ag.num_anchors_per_location(), n)
        return SSD(
            bb,
            ag,  # type: ignore[arg-type]  # same call and xyxy output as DefaultBoxGenerator
            (w, h),
            n,
            image_mean=[0.5] * 3,
            image_std=[0.25] * 3,
            head=head,
            score_thresh=0.05,
            nms_thresh=0.5,
            detections_per_img=50,
            topk_candidates=200,
        )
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


def _fcos_tiny(
    n: int,
    w: int,
    h: int,
    detections: int = 50,
    score_thresh: float = 0.05,
    levels: Sequence[int] = TINY_LEVELS,
    anchor_scale: float = 1.0,
) -> FCOS:
    """FCOS on :class:`TinyFPNBackbone` (FPN on stages ``levels``) for ``n`` network classes
    and (w, h) px input, with anchor size = ``anchor_scale`` x stride."""
    bb = TinyFPNBackbone(levels=levels)
    sizes = [s * anchor_scale for s in bb.strides]
    if any(a < 2 or a % 2 for a in sizes):
        raise ValueError(f"FCOS anchor sizes {sizes} px: each must be an even integer >= 2")
    # FCOS assigns a location to a box by the box's extent relative to the anchor size
    # (4x..8x per level) and samples centres within ``center_sampling_radius`` anchor sizes:
    # scaled so that the radius stays 1.5 strides.
    ag = AnchorGenerator(tuple((int(a),) for a in sizes), ((1.0,),) * len(sizes))
    head = FCOSHead(bb.out_channels, 1, n, num_convs=TINY_HEAD_CONVS)
    return FCOS(
        bb,
        n,
        min_size=h,
        max_size=w,
        anchor_generator=ag,
        head=head,
        center_sampling_radius=1.5 / anchor_scale,
        score_thresh=score_thresh,
        nms_thresh=0.5,
        detections_per_img=detections,
        topk_candidates=200,
    )


def box_stage(model: nn.Module) -> nn.Module:
    """The torchvision detector that proposes the boxes (the first stage of ``fcos_cls``)."""
    return model.detector if isinstance(model, TwoStageSignDetector) else model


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


def _to_target(
    sample: BoxSample,
    width: int,
    flip: bool,
    one_class: bool = False,
    sign_reasons: Sequence[str] = (),
) -> dict[str, torch.Tensor]:
    """torchvision targets: labels class_id + 1, or all 0 for a one-class (sigmoid) FCOS.

    A one-class target also counts as a sign each ignored box whose reason is in
    ``sign_reasons`` (and that has an area).
    """
    perm = flip_permutation()
    boxes, labels = [], []
    extra = [
        g.box
        for g in sample.ignored
        if one_class and g.reason in sign_reasons and g.box.x2 > g.box.x1 and g.box.y2 > g.box.y1
    ]
    for b in (*sample.boxes, *extra):
        if flip:
            boxes.append([width - b.x2, b.y1, width - b.x1, b.y2])
            labels.append(0 if one_class else perm[b.class_id] + 1)
        else:
            boxes.append([b.x1, b.y1, b.x2, b.y2])
            labels.append(0 if one_class else b.class_id + 1)
    return {
        "boxes": torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
        "labels": torch.tensor(labels, dtype=torch.int64),
    }


class Photometric:
    """Random lighting for a batch of float RGB images (B, 3, H, W) in [0, 1] (augmentation).

    Each effect is applied to each image with probability ``p`` (``noise_p`` for noise), with
    factors drawn uniformly from the ranges: ``gain`` (brightness), ``contrast``, ``saturation``,
    ``tint`` (red down and blue up by the factor: > 0 cool, < 0 warm), ``ramp`` (amplitude of a
    linear shading across the image, in a random direction), ``gamma`` and ``noise`` (Gaussian
    sigma, in [0, 1] units). The ranges are physical lighting changes wider than the training
    conditions: a detector must not depend on the exposure or white balance of the sessions it
    was trained on.

    The operations are those of ``torchvision.transforms.v2.functional`` (``adjust_brightness``,
    ``adjust_contrast``, ``adjust_saturation``, ``adjust_gamma``, ``gaussian_noise``), written
    as broadcasts so that one call serves a whole batch with a factor per image; per image
    they cost ~2 ms of a ~20 ms training step on one core.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        p: float = 0.8,
        gain: tuple[float, float] = (0.5, 1.5),
        contrast: tuple[float, float] = (0.7, 1.3),
        saturation: tuple[float, float] = (0.6, 1.4),
        tint: tuple[float, float] = (-0.25, 0.25),
        ramp: tuple[float, float] = (0.0, 0.6),
        gamma: tuple[float, float] = (0.7, 1.45),
        noise: tuple[float, float] = (0.0, 0.03),
        noise_p: float = 0.3,
    ):
        self.rng, self.p, self.noise_p = rng, p, noise_p
        self.gain, self.contrast, self.saturation = gain, contrast, saturation
        self.tint, self.ramp, self.gamma, self.noise = tint, ramp, gamma, noise

    def _factor(self, n: int, rng_: tuple[float, float], neutral: float, p: float) -> torch.Tensor:
        """(n, 1, 1, 1) factors: drawn from ``rng_`` with probability p, else ``neutral``."""
        f = np.where(self.rng.random(n) < p, self.rng.uniform(*rng_, size=n), neutral)
        return torch.from_numpy(f.astype(np.float32)).view(n, 1, 1, 1)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"Photometric: expected (B, 3, H, W), got {tuple(x.shape)}")
        n, _, h, w = x.shape
        x = x * self._factor(n, self.gain, 1.0, self.p)
        c = self._factor(n, self.contrast, 1.0, self.p)
        mean = TF.rgb_to_grayscale(x).mean(dim=(1, 2, 3), keepdim=True)
        x = (c * x + (1 - c) * mean).clamp_(0.0, 1.0)
        s = self._factor(n, self.saturation, 1.0, self.p)
        x = (s * x + (1 - s) * TF.rgb_to_grayscale(x)).clamp_(0.0, 1.0)
        k = self._factor(n, self.tint, 0.0, self.p)
        x = x * torch.cat([1.0 - k, torch.ones_like(k), 1.0 + k], dim=1)
        amp = self._factor(n, self.ramp, 0.0, self.p)
        ang = torch.from_numpy(self.rng.uniform(0, 2 * math.pi, n).astype(np.float32))
        xs = torch.linspace(-0.5, 0.5, w).view(1, 1, 1, w) * ang.cos().view(n, 1, 1, 1)
        ys = torch.linspace(-0.5, 0.5, h).view(1, 1, h, 1) * ang.sin().view(n, 1, 1, 1)
        x = (x * (1.0 + 2.0 * amp * (xs + ys))).clamp_(0.0, 1.0)
        # pow and randn are the costly ones: only on the images that draw them.
        g = self._factor(n, self.gamma, 1.0, self.p)
        on = (g != 1.0).view(n)
        x[on] = x[on].pow(g[on])
        sigma = self._factor(n, self.noise, 0.0, self.noise_p)
        on = (sigma > 0).view(n)
        if bool(on.any()):
            # Seeded from the numpy generator, so one seed reproduces the whole augmentation.
            g = torch.Generator().manual_seed(int(self.rng.integers(2**62)))
            z = torch.randn(x[on].shape, generator=g)
            x[on] = (x[on] + z * sigma[on]).clamp_(0.0, 1.0)
        return x


class _Augment:
    """Training augmentation: photometric, and flip-with-class-swap where that is correct."""

    def __init__(
        self,
        classes: Sequence[str],
        flip_prob: float,
        rng: np.random.Generator,
        photometric: bool = True,
        one_class: bool = False,
        sign_reasons: Sequence[str] = (),
    ):
        self.classes = classes
        self.flip_prob = flip_prob
        self.rng = rng
        self.photometric = Photometric(rng) if photometric else None
        self.one_class = one_class
        self.sign_reasons = tuple(sign_reasons)

    def batch(
        self, samples: Sequence[BoxSample], images: Sequence[np.ndarray | None]
    ) -> tuple[list[torch.Tensor], list[dict[str, torch.Tensor]]]:
        """Augmented images (float CHW in [0, 1]) and targets; same-size images are photometric-
        augmented together."""
        pairs = [self.one(s, im) for s, im in zip(samples, images, strict=True)]
        imgs, tgts = [p[0] for p in pairs], [p[1] for p in pairs]
        if self.photometric is not None:
            if len({tuple(t.shape) for t in imgs}) == 1:
                imgs = list(self.photometric(torch.stack(imgs)).unbind(0))
            else:
                imgs = [self.photometric(t[None])[0] for t in imgs]
        return imgs, tgts

    def one(
        self, sample: BoxSample, rgb: np.ndarray | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Flipped (or not) image and target, no photometric change; ``rgb``: the sample's
        decoded HxWx3 uint8 image when cached (not modified)."""
        if rgb is None:
            rgb = _load_rgb(sample.image)
        flip = self.rng.random() < self.flip_prob and _flippable(sample, self.classes)
        if flip:
            rgb = rgb[:, ::-1]
        target = _to_target(sample, rgb.shape[1], flip, self.one_class, self.sign_reasons)
        return _as_input(np.ascontiguousarray(rgb)), target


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


def _levels_from_state(state: dict[str, torch.Tensor]) -> tuple[int, ...]:
    """The FPN's backbone stages, from its lateral convs' input channels (checkpoints written
    before ``box_levels`` was stored)."""
    ins = []
    while (k := f"detector.backbone.fpn.inner_blocks.{len(ins)}.0.weight") in state:
        ins.append(int(state[k].shape[1]))
    first = TINY_WIDTHS.index(ins[0]) if ins and ins[0] in TINY_WIDTHS else None
    if first is None:
        raise ValueError(f"checkpoint: cannot tell the FPN levels from input channels {ins}")
    return tuple(range(first, first + len(ins)))


def load_detector_checkpoint(path: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """Load a checkpoint with ``weights_only=True``; returns (model in eval mode, meta)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: checkpoint not found")
    ckpt = torch.load(p, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{p}: format: expected {CHECKPOINT_FORMAT!r}")
    meta = ckpt["meta"]
    levels, scale, norm = None, None, DEFAULT_CLASSIFIER_NORM
    if meta["arch"] == "fcos_cls":
        levels = meta.get("box_levels") or _levels_from_state(ckpt["state_dict"])
        # Checkpoints written before these were stored used anchor = stride and fixed scaling.
        scale = float(meta.get("box_anchor_scale", 1.0))
        norm = meta.get("classifier_norm", "fixed")
    model = build_detector(
        meta["arch"], len(meta["classes"]), tuple(meta["input_size"]), levels, scale, norm
    )
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return model, meta


# ---------------------------------------------------------------- evaluation


def _xyxy(boxes: Sequence[SignBox]) -> np.ndarray:
    return np.array([[b.x1, b.y1, b.x2, b.y2] for b in boxes], dtype=np.float64).reshape(-1, 4)


def _ignored_xyxy(sample: BoxSample) -> np.ndarray:
    return _xyxy([g.box for g in sample.ignored])


def _gt_of(sample: BoxSample) -> ImageBoxes:
    return ImageBoxes.make(
        _xyxy(sample.boxes),
        [b.class_id for b in sample.boxes],
        ignore=_ignored_xyxy(sample),
    )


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
        imgs = [_as_input(_load_rgb(s.image)).to(dev) for s in samples[i : i + batch]]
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
    gts = [_gt_of(s) for s in samples]
    rep = evaluate_detections(gts, preds, classes, conf=conf)
    if png is not None:
        save_confusion_png(rep.confusion, classes, png)
    d = rep.to_dict()
    d["recall_by_height"] = recall_by_height(gts, preds, conf=conf)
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


@dataclass
class _Limit:
    """A stage's stopping rule: ``epochs`` or ``budget_s`` of wall time, whichever comes first."""

    epochs: int | None
    budget_s: float | None
    t0: float = field(default_factory=time.perf_counter)

    def progress(self, step: int, steps_per_epoch: int) -> float:
        """Fraction of the stage done, from the time budget when set, else from the steps."""
        if self.budget_s is not None:
            return (time.perf_counter() - self.t0) / self.budget_s
        assert self.epochs is not None
        return step / (self.epochs * steps_per_epoch)


def _fit_boxes(
    model: nn.Module,
    train: Sequence[BoxSample],
    cache: Sequence[np.ndarray] | None,
    aug: _Augment,
    dev: torch.device,
    limit: _Limit,
    *,
    batch_size: int,
    lr: float,
    weight_decay: float,
    log_every: int,
) -> dict[str, Any]:
    """Train a torchvision detector (AdamW, warm-up + cosine, clipping); returns its stats."""
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    rng = aug.rng
    steps_per_epoch = math.ceil(len(train) / batch_size)
    history: list[dict[str, float]] = []
    step = epoch = seen = 0
    stop = False
    model.train()
    while not stop:
        order = rng.permutation(len(train))
        for b in range(steps_per_epoch):
            progress = limit.progress(step, steps_per_epoch)
            if progress >= 1.0:
                stop = True
                break
            for g in opt.param_groups:
                g["lr"] = _lr_at(progress, lr)
            idx = order[b * batch_size : (b + 1) * batch_size]
            imgs, tgts = aug.batch(
                [train[i] for i in idx], [cache[i] if cache is not None else None for i in idx]
            )
            imgs = [x.to(dev) for x in imgs]
            tgts = [{k: v.to(dev) for k, v in t.items()} for t in tgts]
            losses = model(imgs, tgts)
            loss = sum(losses.values())
            if not torch.isfinite(loss):
                raise FloatingPointError(f"train_detector: loss is {loss.item()} at step {step}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            step += 1
            seen += len(imgs)
            if step % log_every == 0:
                history.append(
                    {
                        "step": step,
                        "t_s": round(time.perf_counter() - limit.t0, 1),
                        "loss": round(float(loss.item()), 4),
                        **{k: round(float(v.item()), 4) for k, v in losses.items()},
                    }
                )
                print(json.dumps(history[-1]), flush=True)
        else:
            epoch += 1
            if limit.epochs is not None and epoch >= limit.epochs:
                stop = True
    return {"steps": step, "epochs_completed": epoch, "images_seen": seen, "history": history}


def _jittered_rois(
    boxes: np.ndarray, rng: np.random.Generator, n: int, shift: float, scale: tuple[float, float]
) -> np.ndarray:
    """n copies of each xyxy box, centre moved by up to ``shift`` x its size, sides scaled."""
    b = np.repeat(boxes, n, axis=0)
    c = (b[:, :2] + b[:, 2:]) / 2
    wh = b[:, 2:] - b[:, :2]
    c = c + rng.uniform(-shift, shift, c.shape) * wh
    wh = wh * rng.uniform(*scale, wh.shape)
    return np.concatenate([c - wh / 2, c + wh / 2], axis=1)


def _negative_rois(
    boxes: np.ndarray, sides: np.ndarray, rng: np.random.Generator, n: int, w: int, h: int
) -> np.ndarray:
    """Up to n random boxes that cover at most 20% of any labelled box of the image."""
    out = []
    for _ in range(n * 4):
        if len(out) == n:
            break
        side = float(rng.choice(sides)) * rng.uniform(0.7, 1.4)
        x1, y1 = rng.uniform(-0.2 * side, w - 0.8 * side), rng.uniform(-0.2 * side, h - 0.8 * side)
        cand = np.array([x1, y1, x1 + side, y1 + side])
        if len(boxes):
            lt = np.maximum(boxes[:, :2], cand[:2])
            rb = np.minimum(boxes[:, 2:], cand[2:])
            inter = np.prod(np.clip(rb - lt, 0, None), axis=1)
            area = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
            if (inter > 0.2 * area).any():
                continue
        out.append(cand)
    return np.array(out, dtype=np.float64).reshape(-1, 4)


def _crop_set(
    samples: Sequence[BoxSample],
    cache: Sequence[np.ndarray] | None,
    rng: np.random.Generator,
    jitters: int,
    negatives_per_image: float,
    background: int,
) -> tuple[torch.Tensor, torch.Tensor, dict[str, int]]:
    """uint8 crops (N, 3, 32, 32) and labels of ``samples``' boxes and of background patches.

    Crops are cut with the same ``roi_align`` as at run time, around ``jitters`` perturbed
    copies of each box (what an imperfect first stage proposes); ``jitters=1`` with no
    perturbation is the clean set used for validation.
    """
    shift, scale = (0.12, (0.85, 1.2)) if jitters > 1 else (0.0, (1.0, 1.0))
    all_boxes = [_xyxy(s.boxes) for s in samples]
    sides = np.concatenate([b[:, 2:] - b[:, :2] for b in all_boxes]).max(axis=1)
    if len(sides) == 0:
        raise ValueError("train_detector: the training split has no boxes to classify")
    crops, labels = [], []
    n_neg = 0
    for i, s in enumerate(samples):
        rgb = cache[i] if cache is not None else _load_rgb(s.image)
        img = _as_input(rgb)[None]
        h, w = rgb.shape[:2]
        rois = _jittered_rois(all_boxes[i], rng, jitters, shift, scale)
        lab = np.repeat([b.class_id for b in s.boxes], jitters).astype(np.int64)
        k = int(negatives_per_image) + int(rng.random() < negatives_per_image % 1)
        # A background crop must not show a sign, labelled or not.
        avoid = np.concatenate([all_boxes[i], _ignored_xyxy(s)])
        neg = _negative_rois(avoid, sides, rng, k, w, h)
        n_neg += len(neg)
        rois = np.concatenate([rois, neg])
        lab = np.concatenate([lab, np.full(len(neg), background, np.int64)])
        if not len(rois):
            continue
        r = square_rois(torch.from_numpy(rois).float())
        c = crop(img, r, torch.zeros(len(r), dtype=torch.int64))
        crops.append((c * 255).round_().clamp_(0, 255).to(torch.uint8))
        labels.append(torch.from_numpy(lab))
    return (
        torch.cat(crops),
        torch.cat(labels),
        {"positives": int(len(sides) * jitters), "negatives": n_neg},
    )


def _fit_classifier(
    clf: SignClassifier,
    train: Sequence[BoxSample],
    val: Sequence[BoxSample],
    cache: Sequence[np.ndarray] | None,
    classes: Sequence[str],
    rng: np.random.Generator,
    dev: torch.device,
    limit: _Limit,
    *,
    batch_size: int = 128,
    lr: float = 3e-3,
    weight_decay: float = 1e-4,
    flip_prob: float = 0.5,
    photometric: bool = True,
    bf16: bool = False,
) -> dict[str, Any]:
    """Train the crop classifier on jittered box crops plus background crops.

    ``bf16``: run the forward pass under bfloat16 autocast, channels-last (weights, optimizer
    and BatchNorm statistics stay float32); see :func:`classifier_bf16_default`.
    """
    bg = len(classes)
    x, y, counts = _crop_set(train, cache, rng, jitters=6, negatives_per_image=1.5, background=bg)
    perm = torch.tensor([*flip_permutation(), bg])
    can_flip = torch.tensor(
        [perm[c] != c or classes[c] in MIRROR_SYMMETRIC for c in range(bg)] + [True]
    )
    photo = Photometric(rng) if photometric else None
    opt = torch.optim.AdamW(clf.parameters(), lr=lr, weight_decay=weight_decay)
    steps_per_epoch = math.ceil(len(y) / batch_size)
    fmt = torch.channels_last if bf16 else torch.contiguous_format
    clf.to(memory_format=fmt)
    clf.train()
    step = 0
    while True:
        progress = limit.progress(step, steps_per_epoch)
        if progress >= 1.0:
            break
        for g in opt.param_groups:
            g["lr"] = _lr_at(progress, lr)
        idx = torch.from_numpy(rng.integers(0, len(y), batch_size))
        xb, yb = x[idx].float().div_(255.0), y[idx].clone()
        flip = torch.from_numpy(rng.random(len(idx)) < flip_prob) & can_flip[yb]
        xb[flip] = xb[flip].flip(-1)
        yb[flip] = perm[yb[flip]]
        if photo is not None:
            xb = photo(xb)
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
            logits = clf(xb.to(dev).contiguous(memory_format=fmt))
        loss = nn.functional.cross_entropy(logits.float(), yb.to(dev))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
    clf.to(memory_format=torch.contiguous_format)
    clf.eval()
    out: dict[str, Any] = {
        "steps": step, "crops_seen": step * batch_size, "bf16": bf16, **counts
    }  # fmt: skip
    if val:
        xv, yv, _ = _crop_set(val, None, rng, jitters=1, negatives_per_image=0, background=bg)
        with torch.no_grad():
            pred = torch.cat(
                [
                    clf(xv[i : i + 256].float().div(255).to(dev)).argmax(1).cpu()
                    for i in range(0, len(yv), 256)
                ]
            )
        out["val_crop_accuracy"] = round(float((pred == yv).float().mean()), 4)
    return out


def classifier_bf16_default(dev: torch.device) -> bool:
    """Whether the crop classifier trains under bfloat16 autocast by default: on CPUs with AMX
    tiles (Intel Sapphire Rapids and later), where oneDNN runs its convolutions in bf16 at
    ~1.8x the float32 step rate (measured, docs/detector.md). Elsewhere (GPUs, older CPUs,
    which emulate bf16 slowly) it trains in float32."""
    # A private torch helper (x86 builds have it); absent means no AMX known.
    amx = getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    return dev.type == "cpu" and bool(amx())


@torch.no_grad()
def _calibrate(model: TwoStageSignDetector, val: Sequence[BoxSample]) -> dict[str, Any]:
    """Fit the confidence on ``val``: a detection is right if it has the class of an unmatched
    ground-truth box with IoU >= 0.5 (greedy, most confident first, as in the metrics).
    Detections on ignore regions are left out, as the metrics leave them out."""
    dets, probs, right = [], [], []
    n_ignored = 0
    for i in range(0, len(val), 16):
        chunk = val[i : i + 16]
        outs = model.stage_outputs([_as_input(_load_rgb(s.image)) for s in chunk])
        for s, (boxes, score, cls, p) in zip(chunk, outs, strict=True):
            gt = _gt_of(s)
            used = np.zeros(len(gt.boxes), dtype=bool)
            iou = box_iou(boxes.numpy(), gt.boxes)
            keep = ~ignored_predictions(gt, boxes.numpy())
            n_ignored += int((~keep).sum())
            for j in np.flatnonzero(keep):
                ok = False
                if len(gt.boxes):
                    cand = np.where(~used & (gt.classes == int(cls[j])), iou[j], -1.0)
                    best = int(np.argmax(cand))
                    if cand[best] >= 0.5:
                        used[best] = ok = True
                right.append(ok)
            dets.append(score.numpy()[keep])
            probs.append(p.numpy()[keep])
    d, p, r = np.concatenate(dets), np.concatenate(probs), np.array(right, dtype=bool)
    counts = {"detections": len(r), "right": int(r.sum()), "ignored": n_ignored}
    try:
        a, b, k = fit_calibration(d, p, r)
    except ValueError as e:
        # An untrained model has no right detections: keep the default, and say so.
        return {"fitted": False, "reason": str(e), **counts}
    model.calibration.copy_(torch.tensor([a, b, k]))
    return {"fitted": True, "a": round(a, 4), "b": round(b, 4), "k": round(k, 4), **counts}


def train_detector(
    data_dir: str | Path,
    out_dir: str | Path,
    *,
    epochs: int | None = None,
    time_budget_s: float | None = None,
    seed: int = 0,
    arch: Arch = DEFAULT_ARCH,
    batch_size: int = 16,
    lr: float = 3e-3,
    weight_decay: float = 1e-4,
    flip_prob: float = 0.5,
    photometric: bool = True,
    conf: float = 0.6,
    threads: int | None = None,
    device: str | None = None,
    log_every: int = 20,
    cache_images: bool = True,
    classifier_fraction: float = 0.3,
    box_sign_reasons: Sequence[str] = SIGN_IGNORE_REASONS,
    classifier_bf16: bool | None = None,
) -> dict[str, Any]:
    """Train on split ``train``, evaluate on ``val`` and ``test``; write the run to ``out_dir``.

    Stops after ``epochs`` or after ``time_budget_s`` seconds of training, whichever comes first
    (give at least one). The learning-rate schedule follows progress through whichever limit is
    set (the time budget when both are). For ``fcos_cls`` the box stage gets
    ``1 - classifier_fraction`` of the budget, the crop classifier the rest (with ``epochs``:
    that many epochs each), then the confidence is calibrated on ``val``
    (:mod:`edgedrive.learn.sign_classifier`); all of it counts as training time.
    Writes ``detector.pt`` (weights-only checkpoint), ``metrics.json`` and
    ``confusion_{val,test}.png``; returns the metrics dict. ``cache_images`` decodes the
    training JPEGs once (about 135 kB each in memory) instead of every epoch.
    ``box_sign_reasons``: ignored boxes (``provenance.ignored``) with these reasons are signs to
    the one-class box stage (a sign too small or too cut to read is still a sign; teaching the
    box stage that it is background would fight the labelled signs most like it); the
    classifier never trains on them, and the metrics ignore detections on them. The default,
    ``edgedrive.signs.SIGN_IGNORE_REASONS``, is every reason but ``hidden`` (under 20 % visible).
    ``classifier_bf16``: train the crop classifier under bfloat16 autocast (None: where it is
    faster, :func:`classifier_bf16_default`).
    """
    if epochs is None and time_budget_s is None:
        raise ValueError("train_detector: give epochs or time_budget_s")
    if not 0.0 < classifier_fraction < 1.0:
        raise ValueError(f"classifier_fraction: expected in (0, 1), got {classifier_fraction}")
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
    two_stage = isinstance(model, TwoStageSignDetector)
    boxer = box_stage(model)
    # channels_last: ~7% faster convolutions on this CPU (oneDNN), same numbers.
    boxer.to(memory_format=torch.channels_last)
    aug = _Augment(
        classes, flip_prob, rng, photometric=photometric, one_class=two_stage,
        sign_reasons=box_sign_reasons,
    )  # fmt: skip
    t0, cpu0 = time.perf_counter(), time.process_time()
    cache = [_load_rgb(s.image) for s in train] if cache_images else None
    box_share = (1.0 - classifier_fraction) if two_stage else 1.0
    box_budget = (
        None if time_budget_s is None else time_budget_s * box_share - (time.perf_counter() - t0)
    )
    stats = _fit_boxes(
        boxer, train, cache, aug, dev, _Limit(epochs, box_budget),
        batch_size=batch_size, lr=lr, weight_decay=weight_decay, log_every=log_every,
    )  # fmt: skip
    extra: dict[str, Any] = {}
    if two_stage:
        assert isinstance(model, TwoStageSignDetector)
        cls_budget = None if time_budget_s is None else time_budget_s - (time.perf_counter() - t0)
        extra["classifier"] = _fit_classifier(
            model.classifier, train, by_split["val"], cache, classes, rng, dev,
            _Limit(epochs, cls_budget), photometric=photometric, flip_prob=flip_prob,
            bf16=classifier_bf16_default(dev) if classifier_bf16 is None else classifier_bf16,
        )  # fmt: skip
        model.eval()
        if by_split["val"]:
            extra["calibration"] = _calibrate(model, by_split["val"])
        else:
            extra["calibration"] = {"fitted": False, "reason": "no val split"}
        print(json.dumps(extra), flush=True)
    train_s = time.perf_counter() - t0
    # CPU seconds used: on a shared machine, wall time alone does not say how fast it trains.
    train_cpu_s = time.process_time() - cpu0

    meta = {
        "arch": arch,
        "classes": list(classes),
        "input_size": list(INPUT_SIZES[arch]),
        "image_size": [IMAGE_WIDTH, IMAGE_HEIGHT],
        "label_offset": 1,
        "seed": seed,
    }
    if two_stage:
        meta["box_levels"] = list(boxer.backbone.levels)
        meta["box_anchor_scale"] = boxer.anchor_generator.sizes[0][0] / boxer.backbone.strides[0]
        meta["classifier_norm"] = model.classifier.norm
    save_detector_checkpoint(out / "detector.pt", model, meta)
    metrics: dict[str, Any] = {
        "arch": arch,
        "train_s": round(train_s, 1),
        "train_cpu_s": round(train_cpu_s, 1),
        "steps": stats["steps"],
        "epochs_completed": stats["epochs_completed"],
        "images_seen": stats["images_seen"],
        "train_images_per_s": round(stats["images_seen"] / max(train_s, 1e-9), 2),
        "threads": torch.get_num_threads(),
        "device": str(dev),
        "n_train": len(train),
        "box_sign_reasons": list(box_sign_reasons) if two_stage else [],
        **extra,
        "history": stats["history"],
    }
    model.eval()
    for split in ("val", "test"):
        if by_split[split]:
            counts: dict[str, int] = {}
            preds = predict_torch(model, by_split[split], counts=counts)
            metrics[split] = evaluate_split(
                preds, by_split[split], classes, conf, png=out / f"confusion_{split}.png"
            )
            metrics[split]["dropped_background_label"] = counts.get("background_label", 0)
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
    score_thresh: float | None = None,
    nms_iou: float | None = None,
    max_detections: int | None = None,
    topk_candidates: int | None = None,
) -> Path:
    """Export a checkpoint to ONNX (TorchScript exporter) with decoding and NMS in the graph.

    ``score_thresh`` (the box stage's in-graph floor; the runtime applies its own, higher,
    confidence), ``nms_iou`` (per-class NMS IoU), ``max_detections`` (for ``fcos_cls`` also the
    number of boxes classified) and ``topk_candidates`` (per FPN level) override the model's
    in-graph limits when given. Metadata (classes, sizes, label offset) is
    stored in the model's ``metadata_props``.
    """
    import onnx

    model, meta = load_detector_checkpoint(checkpoint)
    boxer = box_stage(model)
    if score_thresh is not None:
        boxer.score_thresh = score_thresh
    if nms_iou is not None:
        boxer.nms_thresh = nms_iou
    if max_detections is not None:
        boxer.detections_per_img = max_detections
        if isinstance(model, TwoStageSignDetector):
            model.max_crops = max_detections
    if topk_candidates is not None:
        boxer.topk_candidates = topk_candidates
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
