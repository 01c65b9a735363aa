"""Detector architectures kept for comparison only: never the default, not used by any pipeline.

``ssd_tiny`` (SSD on :class:`~edgedrive.learn.signs.model.TinyFPNBackbone`), ``ssdlite``
(SSDlite, MobileNetV3-Large) and ``fcos`` / ``retinanet`` (MobileNetV3-Large FPN) are the
architectures docs/detector.md measures the default against; they stay buildable (and
trainable through ``TrainDetectorConfig.arch``) so those measurements can be repeated.
All are built with random weights (nothing is downloaded).
"""

from __future__ import annotations

from typing import Final

from torch import nn
from torchvision.models.detection import FCOS, RetinaNet, ssdlite320_mobilenet_v3_large
from torchvision.models.detection.anchor_utils import AnchorGenerator, DefaultBoxGenerator
from torchvision.models.detection.backbone_utils import mobilenet_backbone
from torchvision.models.detection.ssd import SSD, SSDHead
from torchvision.models.detection.transform import GeneralizedRCNNTransform

from edgedrive.learn.signs.synth import IMAGE_HEIGHT, IMAGE_WIDTH

#: Network input (width, height) px of each alternative.
ALTERNATIVE_INPUT_SIZES: Final[dict[str, tuple[int, int]]] = {
    "ssd_tiny": (IMAGE_WIDTH, IMAGE_HEIGHT),
    "ssdlite": (320, 160),
    "fcos": (IMAGE_WIDTH, IMAGE_HEIGHT),
    "retinanet": (IMAGE_WIDTH, IMAGE_HEIGHT),
}
# ssd_tiny: square anchor sides per FPN level, px (a sqrt(2) progression: every sign 8..70 px
# overlaps one by IoU >= 0.5), and height/width ratios (yawed faces are taller than wide).
SSD_TINY_FPN_CHANNELS: Final = 64
SSD_TINY_SIZES: Final = ((10, 14), (20, 28), (40, 56))
SSD_TINY_RATIOS: Final = (1.0, 1.4)


def build_alternative(arch: str, n: int, w: int, h: int) -> nn.Module:
    """A randomly initialised ``arch`` detector for ``n`` network classes (background
    included) at (w, h) px input."""
    from edgedrive.learn.signs.model import TinyFPNBackbone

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
    if arch not in ("fcos", "retinanet"):
        raise ValueError(f"unknown alternative detector arch {arch!r}")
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
