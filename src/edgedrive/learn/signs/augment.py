"""Training augmentation of the sign detector: lighting, and a flip that swaps direction classes.

:class:`Photometric` changes gain, contrast, saturation, colour tint, a directional shading ramp,
gamma and sensor noise (torchvision ``transforms.v2.functional`` where it has the operation).
The horizontal flip **swaps the class** of direction-bearing signs
(``edgedrive.signs.flip_permutation``). Faces with text (speed, stop) are not mirror images of
any class, so an image holding one is never flipped (the write-up's advice, "no left/right flip",
is kept for them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torchvision.transforms.v2 import functional as TF

from edgedrive.data.dataset.boxes import BoxSample
from edgedrive.learn.signs.samples import as_input, load_rgb
from edgedrive.signs import MIRROR_SYMMETRIC, flip_permutation


def flippable(sample: BoxSample, classes: Sequence[str]) -> bool:
    """An image may be flipped only if every sign in it has a correct mirror class."""
    perm = flip_permutation()
    return all(
        perm[b.class_id] != b.class_id or classes[b.class_id] in MIRROR_SYMMETRIC
        for b in sample.boxes
    )


def to_target(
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
    as broadcasts so that one call serves a whole batch with a factor per image (their cost:
    docs/detector.md).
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


class Augment:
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
            rgb = load_rgb(sample.image)
        flip = self.rng.random() < self.flip_prob and flippable(sample, self.classes)
        if flip:
            rgb = rgb[:, ::-1]
        target = to_target(sample, rgb.shape[1], flip, self.one_class, self.sign_reasons)
        return as_input(np.ascontiguousarray(rgb)), target
