"""The crop classifier's training: crops of jittered boxes and of background, and its loop.

The crops are cut with the same ``roi_align`` as at run time
(:func:`edgedrive.learn.signs.classifier.crop`), around perturbed copies of each labelled box
(what an imperfect box stage proposes) and around random background patches.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from edgedrive.data.dataset.boxes import BoxSample
from edgedrive.errors import UserError
from edgedrive.learn import distributed as ddp
from edgedrive.learn.distributed import DistContext
from edgedrive.learn.signs.augment import Photometric
from edgedrive.learn.signs.classifier import SignClassifier, crop, square_rois
from edgedrive.learn.signs.samples import as_input, ignored_xyxy, load_rgb, xyxy
from edgedrive.learn.signs.schedule import Limit, lr_at, now
from edgedrive.signs import MIRROR_SYMMETRIC, flip_permutation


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
    all_boxes = [xyxy(s.boxes) for s in samples]
    sides = np.concatenate([b[:, 2:] - b[:, :2] for b in all_boxes]).max(axis=1)
    if len(sides) == 0:
        raise UserError("train_detector: the training split has no boxes to classify")
    crops, labels = [], []
    n_neg = 0
    for i, s in enumerate(samples):
        rgb = cache[i] if cache is not None else load_rgb(s.image)
        img = as_input(rgb)[None]
        h, w = rgb.shape[:2]
        rois = _jittered_rois(all_boxes[i], rng, jitters, shift, scale)
        lab = np.repeat([b.class_id for b in s.boxes], jitters).astype(np.int64)
        k = int(negatives_per_image) + int(rng.random() < negatives_per_image % 1)
        # A background crop must not show a sign, labelled or not.
        avoid = np.concatenate([all_boxes[i], ignored_xyxy(s)])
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


@dataclass(frozen=True)
class ClassifierRecipe:
    """The crop classifier's training settings. ``batch_size``: crops a step (the global batch
    under torchrun). ``lr`` / ``weight_decay``: AdamW's. ``flip_prob``: the share of crops
    mirrored. ``photometric``: colour jitter on the crops. ``bf16``: the forward pass under
    bfloat16 autocast, channels-last (weights, optimizer and BatchNorm statistics stay
    float32); see :func:`classifier_bf16_default`."""

    batch_size: int = 128
    lr: float = 3e-3
    weight_decay: float = 1e-4
    flip_prob: float = 0.5
    photometric: bool = True
    bf16: bool = False


def fit_classifier(
    clf: SignClassifier,
    train: Sequence[BoxSample],
    val: Sequence[BoxSample],
    cache: Sequence[np.ndarray] | None,
    classes: Sequence[str],
    rng: np.random.Generator,
    dev: torch.device,
    limit: Limit,
    recipe: ClassifierRecipe = ClassifierRecipe(),
    *,
    ctx: DistContext | None = None,
    resume: dict[str, Any] | None = None,
    on_epoch: Callable[[dict[str, Any], torch.optim.Optimizer], None] | None = None,
) -> dict[str, Any]:
    """Train the crop classifier on jittered box crops plus background crops.

    Under torchrun (``ctx.distributed``) the recipe's ``batch_size`` is the global batch: each
    process cuts its own crop set with its own ``rng`` and draws its ``batch_size // N`` crops a
    step from it (with replacement, as one process does), and the processes agree on the
    budget's progress every step. The validation accuracy is rank 0's alone.

    Elastic resume: ``on_epoch`` is called every ``len(crops) / batch_size`` steps (an epoch's
    worth) with ``{"step", "elapsed_s"}`` and the optimizer. ``resume`` (``{"step",
    "optimizer", "rng_state"}``) goes on from such a point: ``rng`` must then be in the state it
    had when the stage began (the crop set is cut again from it, alike), and it is set to
    ``rng_state`` (:func:`rng_state`) once the crops are cut.
    """
    ctx = ctx or DistContext(0, 1, 0, dev, None)
    batch_size, lr, bf16 = recipe.batch_size, recipe.lr, recipe.bf16
    # Not a user setting, so not refused when N does not divide it: rounded down to N's multiple.
    share = max(1, batch_size // ctx.world_size)
    bg = len(classes)
    x, y, counts = _crop_set(train, cache, rng, jitters=6, negatives_per_image=1.5, background=bg)
    perm = torch.tensor([*flip_permutation(), bg])
    can_flip = torch.tensor(
        [perm[c] != c or classes[c] in MIRROR_SYMMETRIC for c in range(bg)] + [True]
    )
    photo = Photometric(rng) if recipe.photometric else None
    opt = torch.optim.AdamW(clf.parameters(), lr=lr, weight_decay=recipe.weight_decay)
    step = 0
    if resume is not None:
        opt.load_state_dict(resume["optimizer"])
        step = int(resume["step"])
        set_rng_state(rng, resume["rng_state"])
    steps_per_epoch = math.ceil(len(y) / batch_size)
    fmt = torch.channels_last if bf16 else torch.contiguous_format
    clf.to(memory_format=fmt)
    net = ddp.wrap_model(clf, ctx)
    net.train()
    while True:
        # The nearest of the steps, the epochs (of the crop set) and the time budget.
        progress, over = ddp.agree_max(
            [limit.progress(step, steps_per_epoch), float(limit.past_deadline())], ctx
        )
        if progress >= 1.0:
            break
        if over:
            limit.capped = True
            break
        for g in opt.param_groups:
            g["lr"] = lr_at(progress, lr)
        idx = torch.from_numpy(rng.integers(0, len(y), share))
        xb, yb = x[idx].float().div_(255.0), y[idx].clone()
        flip = torch.from_numpy(rng.random(len(idx)) < recipe.flip_prob) & can_flip[yb]
        xb[flip] = xb[flip].flip(-1)
        yb[flip] = perm[yb[flip]]
        if photo is not None:
            xb = photo(xb)
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
            logits = net(xb.to(dev).contiguous(memory_format=fmt))
        loss = nn.functional.cross_entropy(logits.float(), yb.to(dev))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        if on_epoch is not None and step % steps_per_epoch == 0:
            on_epoch({"step": step, "elapsed_s": now() - limit.t0}, opt)
    clf.to(memory_format=torch.contiguous_format)
    clf.eval()
    out: dict[str, Any] = {
        "steps": step, "crops_seen": step * share * ctx.world_size, "bf16": bf16,
        "capped": limit.capped, **counts,
    }  # fmt: skip
    if val and ctx.is_main:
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
    tiles (Intel Sapphire Rapids and later), where oneDNN runs its convolutions in bf16 faster
    than float32 (docs/detector.md). Elsewhere (GPUs, older CPUs, which emulate bf16 slowly)
    it trains in float32."""
    # A private torch helper (x86 builds have it); absent means no AMX known.
    amx = getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    return dev.type == "cpu" and bool(amx())


def rng_state(rng: np.random.Generator) -> str:
    """``rng``'s bit-generator state as JSON (its 128-bit integers kept exactly), for a
    resumable checkpoint that ``torch.load(weights_only=True)`` reads."""
    return json.dumps(rng.bit_generator.state)


def set_rng_state(rng: np.random.Generator, state: str) -> None:
    """Put ``rng`` (in place: whoever holds it draws on from there) in :func:`rng_state`'s
    ``state``."""
    rng.bit_generator.state = json.loads(state)
