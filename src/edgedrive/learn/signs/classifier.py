"""The second stage of the sign detector: a crop classifier, and the two-stage model.

Measured on simulator data (docs/detector.md): a one-class FCOS finds signs far more reliably
than a ten-class one trained for the same time, and a small CNN on 32x32 crops of the boxes
names the class far more reliably than FCOS's class logits (the speed signs' digits are a few
pixels in the full frame; in a crop they fill it). So the default detector is

1. ``detector``: torchvision FCOS with one class, "a sign", and its in-graph NMS;
2. ``classifier``: :class:`SignClassifier` on square crops around the top
   ``max_crops`` boxes, cut by ``torchvision.ops.roi_align`` (the same op in training and in
   the ONNX graph, so train and runtime crops are identical);
3. the confidence: ``sigmoid(a * logit(s_det) + b * logit(p_class) + k)``, with (a, b, k)
   fitted on the validation split (:func:`fit_calibration`) so that it estimates the
   probability that the detection is right (class and IoU >= 0.5). The controller's
   threshold (:data:`~edgedrive.signs.CONTROLLER_CONFIDENCE`) then means "right that often
   or more", whatever the detector's own score scale.

The classifier has one extra output, *background*, trained on crops that hold no labelled sign;
it only lowers ``p_class`` (the class is the argmax over the ten sign classes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final, Literal, get_args

import numpy as np
import torch
from torch import nn
from torchvision.ops import roi_align

from edgedrive.errors import UserError

CROP_PX: Final = 32  # classifier input, px (square)
CROP_MARGIN: Final = 1.25  # crop side = CROP_MARGIN x the box's longer side
CROP_STD_FLOOR: Final = 0.02  # added to a crop's std (in [0, 1] units) before dividing by it
# How a crop is scaled for the network: "crop" standardizes each crop by its own mean and std
# over all pixels and channels (brightness and contrast drop out, colour ratios stay; measured
# against "fixed", (x - 0.5) / 0.25, in docs/detector.md), "fixed" is the earlier models'.
ClassifierNorm = Literal["crop", "fixed"]
DEFAULT_CLASSIFIER_NORM: Final = "crop"
MAX_CROPS: Final = 10  # boxes classified per image (the detector's most confident ones)
_EPS: Final = 1e-4


def conv_bn_relu(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    """3x3 conv (padding 1, no bias), BatchNorm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class SignClassifier(nn.Module):
    """(N, 3, 32, 32) RGB crops in [0, 1] -> (N, num_classes + 1) logits (last: background).

    Input scaling ``norm`` (see ``ClassifierNorm``), then six conv-BN-ReLU layers (three with
    stride 2), global average pooling, a linear layer: about 9 M multiply-adds per crop.
    """

    def __init__(
        self,
        num_classes: int,
        widths: Sequence[int] = (16, 32, 64, 128),
        norm: ClassifierNorm = DEFAULT_CLASSIFIER_NORM,
    ):
        super().__init__()
        if norm not in get_args(ClassifierNorm):
            raise UserError(f"classifier norm {norm!r}: expected one of {get_args(ClassifierNorm)}")
        self.norm = norm
        w0, w1, w2, w3 = widths
        self.features = nn.Sequential(
            conv_bn_relu(3, w0),
            conv_bn_relu(w0, w1, 2),
            conv_bn_relu(w1, w1),
            conv_bn_relu(w1, w2, 2),
            conv_bn_relu(w2, w2),
            conv_bn_relu(w2, w3, 2),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
        )
        self.fc = nn.Linear(w3, num_classes + 1)
        self.num_classes = num_classes

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.norm == "fixed":
            return self.fc(self.features((x - 0.5) / 0.25))
        # Written with mean and sqrt (not std) so that an empty batch and the ONNX export
        # need nothing special.
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        std = ((x - mean) ** 2).mean(dim=(1, 2, 3), keepdim=True).sqrt()
        return self.fc(self.features((x - mean) / (std + CROP_STD_FLOOR)))


def square_rois(boxes: torch.Tensor, margin: float = CROP_MARGIN) -> torch.Tensor:
    """(N, 4) xyxy boxes -> (N, 4) xyxy squares of side ``margin`` x the longer side, same centre."""
    c = (boxes[:, :2] + boxes[:, 2:]) * 0.5
    half = (boxes[:, 2:] - boxes[:, :2]).amax(dim=1, keepdim=True) * (0.5 * margin)
    return torch.cat([c - half, c + half], dim=1)


def crop(images: torch.Tensor, rois: torch.Tensor, batch_index: torch.Tensor) -> torch.Tensor:
    """(N, 3, CROP_PX, CROP_PX) crops of ``images`` (B, 3, H, W) at xyxy ``rois`` (N, 4) px.

    ``batch_index`` (N,) says which image each roi is in. Bilinear, 2x2 samples per output
    pixel, pixel centres at +0.5 (``aligned``); outside the image reads as 0.
    """
    r = torch.cat([batch_index.to(rois.dtype)[:, None], rois], dim=1)
    return roi_align(images, r, (CROP_PX, CROP_PX), 1.0, 2, aligned=True)


def _logit(p: torch.Tensor) -> torch.Tensor:
    p = p.clamp(_EPS, 1.0 - _EPS)
    return torch.log(p) - torch.log1p(-p)


class TwoStageSignDetector(nn.Module):
    """One-class FCOS + crop classifier, with torchvision's detection interface in eval mode.

    ``forward(images)`` (a list of (3, H, W) RGB tensors in [0, 1]) returns one dict per image
    with ``boxes`` (N, 4) xyxy px, ``scores`` (N,) calibrated confidence and ``labels`` (N,)
    = class id + 1 (torchvision's convention), N <= ``max_crops``. Training of the two parts is
    separate (``edgedrive.learn.signs.train_detector``).
    """

    def __init__(self, detector: nn.Module, classifier: SignClassifier, max_crops: int = MAX_CROPS):
        super().__init__()
        self.detector = detector
        self.classifier = classifier
        self.max_crops = max_crops
        # (a, b, k) of the confidence; replaced by fit_calibration.
        self.register_buffer("calibration", torch.tensor([1.0, 1.0, 0.0]))

    def combine(self, det_score: torch.Tensor, class_prob: torch.Tensor) -> torch.Tensor:
        a, b, k = self.calibration.unbind(0)
        return torch.sigmoid(a * _logit(det_score) + b * _logit(class_prob) + k)

    def stage_outputs(
        self, images: list[torch.Tensor]
    ) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]]:
        """Per image: boxes, detector scores, class ids (0-based), class probabilities."""
        dets = self.detector(images)
        out = []
        for img, d in zip(images, dets, strict=True):
            boxes = d["boxes"][: self.max_crops]
            score = d["scores"][: self.max_crops]
            idx = torch.zeros(boxes.shape[0], dtype=torch.int64, device=boxes.device)
            probs = self.classifier(crop(img[None], square_rois(boxes), idx)).softmax(dim=1)
            p, cls = probs[:, : self.classifier.num_classes].max(dim=1)
            out.append((boxes, score, cls, p))
        return out

    def forward(self, images: list[torch.Tensor]) -> list[dict[str, torch.Tensor]]:
        return [
            {"boxes": b, "scores": self.combine(s, p), "labels": c + 1}
            for b, s, c, p in self.stage_outputs(images)
        ]


def fit_calibration(
    det_scores: np.ndarray, class_probs: np.ndarray, correct: np.ndarray, l2: float = 1e-3
) -> tuple[float, float, float]:
    """Logistic regression of ``correct`` on (logit det score, logit class prob): (a, b, k).

    Damped Newton's method on the log-likelihood with an L2 penalty ``l2`` x n on (a, b), so
    that nearly separable data keeps finite, moderate coefficients. Coefficients are clamped at
    >= 0.05 so the confidence stays increasing in both scores.
    """
    s = np.clip(np.asarray(det_scores, np.float64), _EPS, 1 - _EPS)
    p = np.clip(np.asarray(class_probs, np.float64), _EPS, 1 - _EPS)
    y = np.asarray(correct, np.float64)
    if len(y) < 10 or y.min() == y.max():
        raise ValueError(
            f"fit_calibration: need >= 10 detections with both right and wrong ones, got "
            f"{len(y)} ({int(y.sum())} right)"
        )
    x = np.stack([np.log(s / (1 - s)), np.log(p / (1 - p)), np.ones_like(s)], axis=1)
    reg = np.array([l2, l2, 0.0]) * len(y)

    def loss(w: np.ndarray) -> float:
        z = x @ w
        # -log-likelihood, written with logaddexp so that large |z| does not overflow.
        return float(np.sum(np.logaddexp(0.0, z) - y * z) + 0.5 * np.sum(reg * w * w))

    w = np.array([1.0, 1.0, 0.0])
    f = loss(w)
    for _ in range(100):
        q = 0.5 * (1.0 + np.tanh(0.5 * (x @ w)))  # sigmoid, overflow-free
        grad = x.T @ (q - y) + reg * w
        hess = (x * (q * (1 - q))[:, None]).T @ x + np.diag(reg) + 1e-9 * np.eye(3)
        step = np.linalg.solve(hess, grad)
        # Damped Newton: halve the step until the loss goes down (plain Newton overshoots
        # on nearly separable data).
        t = 1.0
        while t > 1e-6 and loss(w - t * step) > f:
            t *= 0.5
        w_new = w - t * step
        f_new = loss(w_new)
        converged = abs(f - f_new) < 1e-9 * max(1.0, abs(f))
        w, f = w_new, f_new
        if converged:
            break
    a, b, k = (float(v) for v in w)
    if not all(math.isfinite(v) for v in (a, b, k)):
        raise FloatingPointError(f"fit_calibration: diverged ({a}, {b}, {k})")
    return max(a, 0.05), max(b, 0.05), k
