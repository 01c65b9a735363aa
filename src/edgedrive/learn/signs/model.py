"""The sign detector's architectures and its checkpoint format.

The default (``arch="fcos_cls"``) is two stages: a one-class torchvision FCOS (anchor-free;
its own head with GroupNorm, focal/GIoU/centerness losses, target assignment and NMS) on
:class:`TinyFPNBackbone` proposes sign boxes, and a crop classifier
(:mod:`edgedrive.learn.signs.classifier`) names them. ``"fcos_tiny"`` is the same FCOS with
ten classes and no classifier. Both take the sign course's 300x150 px images at their native size
and are built with random weights (nothing is downloaded). The architectures kept only for
comparison are in :mod:`edgedrive.learn.signs.alternatives`; docs/detector.md has the
measurements behind every choice.

The checkpoint is a plain dict of tensors and primitives (``torch.load(weights_only=True)``):
``format``, ``version``, ``meta`` (arch, classes, input and image size in px, label offset,
and for ``fcos_cls`` the box stage's FPN levels, anchor scale and classifier input scaling)
and ``state_dict``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final, get_args

import torch
from torch import nn
from torchvision.models.detection import FCOS
from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.fcos import FCOSHead
from torchvision.ops import FeaturePyramidNetwork

from edgedrive.errors import UserError
from edgedrive.learn.configs import DetectorArch
from edgedrive.learn.signs.alternatives import ALTERNATIVE_INPUT_SIZES, build_alternative
from edgedrive.learn.signs.classifier import (
    DEFAULT_CLASSIFIER_NORM,
    MAX_CROPS,
    ClassifierNorm,
    SignClassifier,
    TwoStageSignDetector,
    conv_bn_relu,
)
from edgedrive.learn.signs.synth import IMAGE_HEIGHT, IMAGE_WIDTH
from edgedrive.signs import SIGN_CLASSES

Arch = DetectorArch
ARCHS: Final[tuple[str, ...]] = get_args(Arch)
DEFAULT_ARCH: Final = "fcos_cls"
# Network input (width, height) px per arch; images of any size are resized to it in the model.
INPUT_SIZES: Final[dict[str, tuple[int, int]]] = {
    "fcos_cls": (IMAGE_WIDTH, IMAGE_HEIGHT),
    "fcos_tiny": (IMAGE_WIDTH, IMAGE_HEIGHT),
    **ALTERNATIVE_INPUT_SIZES,
}
DEFAULT_INPUT_SIZE: Final = INPUT_SIZES[DEFAULT_ARCH]
CHECKPOINT_FORMAT: Final = "edgedrive-sign-detector"
CHECKPOINT_VERSION: Final = 1

# fcos_tiny: channels and extra 3x3 convs per stage (each stage starts with a stride-2 conv),
# the stages that feed the FPN (strides 8, 16, 32 px) and the FPN/head width.
TINY_WIDTHS: Final = (16, 32, 64, 128, 128)
TINY_DEPTHS: Final = (0, 0, 1, 1, 1)
TINY_LEVELS: Final = (2, 3, 4)
TINY_FPN_CHANNELS: Final = 32
BOX_SCORE_FLOOR: Final = 0.15  # fcos_cls: first-stage boxes below this are not classified
# fcos_cls: backbone stages that feed the FPN, strides 4, 8, 16 px. A stride-4 level gives a
# 10 px sign ~4 FCOS locations instead of ~1 (docs/detector.md).
BOX_LEVELS: tuple[int, ...] = (1, 2, 3)
# fcos_cls: FCOS anchor size / stride. FCOS trains a location on the boxes whose largest
# centre-to-side distance lies in 4x..8x its anchor size. With anchor = stride, signs up to
# ~48 px tall fell to the stride-4 level, whose features see little more than 20 px; at 0.5
# that level takes signs up to ~24 px, stride 8 ~24-40 px and stride 16 the larger ones
# (docs/detector.md). torchvision rounds anchor corners to whole px: stride x scale must be
# an even integer.
BOX_ANCHOR_SCALE: float = 0.5
TINY_HEAD_CONVS: Final = 2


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
        raise UserError(f"unknown detector arch {arch!r}; expected one of {', '.join(ARCHS)}")
    w, h = input_size or INPUT_SIZES[arch]
    n = num_classes + 1
    if arch == "fcos_cls":
        # FCOS's sigmoid classification needs no background logit: one class, label 0.
        # Boxes under BOX_SCORE_FLOOR end far below any useful confidence once calibrated
        # (docs/detector.md), and each kept box costs a classifier run.
        box = fcos_tiny(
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
        return fcos_tiny(n, w, h)
    return build_alternative(arch, n, w, h)


def fcos_tiny(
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


def checkpoint_meta(model: nn.Module, arch: str, classes: Sequence[str], seed: int) -> dict:
    """The ``meta`` of a checkpoint of ``model``: what :func:`load_detector_checkpoint` needs to
    rebuild it, and the seed it was trained with."""
    meta: dict[str, Any] = {
        "arch": arch,
        "classes": list(classes),
        "input_size": list(INPUT_SIZES[arch]),
        "image_size": [IMAGE_WIDTH, IMAGE_HEIGHT],
        "label_offset": 1,
        "seed": seed,
    }
    if isinstance(model, TwoStageSignDetector):
        boxer = model.detector
        meta["box_levels"] = list(boxer.backbone.levels)
        meta["box_anchor_scale"] = boxer.anchor_generator.sizes[0][0] / boxer.backbone.strides[0]
        meta["classifier_norm"] = model.classifier.norm
    return meta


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
        raise UserError(f"checkpoint: cannot tell the FPN levels from input channels {ins}")
    return tuple(range(first, first + len(ins)))


def load_detector_checkpoint(path: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """Load a checkpoint with ``weights_only=True``; returns (model in eval mode, meta)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: checkpoint not found")
    ckpt = torch.load(p, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"{p}: format: expected {CHECKPOINT_FORMAT!r}")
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
