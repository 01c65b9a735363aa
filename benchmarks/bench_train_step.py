"""Training step time of the sign detector's two stages, float32 against bfloat16 autocast.

Usage::

    .venv/bin/python benchmarks/bench_train_step.py [--steps 60] [--repeats 5]

``train_detector`` trains the crop classifier under bfloat16 autocast, channels-last, where
``classifier_bf16_default`` says so (CPUs with AMX tiles), and the FCOS box stage always in
float32. This measures both choices on random data of the real shapes: the one-class FCOS box
stage (batch 16, 300x150 px, channels-last) and the crop classifier (batch 128, 32x32 px), with
as many torch threads as cores. Prints the median ms per step (forward, backward, AdamW) over
the repeats and the bf16/float32 speed-up measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable

import torch

from edgedrive.learn.signs.model import box_stage, build_detector
from edgedrive.learn.signs.train_classifier import classifier_bf16_default


def training_steps() -> tuple[Callable[[bool], None], Callable[[bool], None]]:
    """``(box_step, classifier_step)``: one AdamW training step each of a fresh ``fcos_cls``
    model's two stages on fixed random data of the real shapes (16 images of 300x150 px with
    two 12-42 px one-class boxes each; 128 crops of 32x32 px), both channels-last. Each takes
    ``bf16``: run the forward pass under bfloat16 autocast."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    model = build_detector("fcos_cls")
    boxer = box_stage(model).train().to(memory_format=torch.channels_last)
    clf = model.classifier.train().to(memory_format=torch.channels_last)
    opt_b = torch.optim.AdamW(boxer.parameters(), lr=1e-3)
    opt_c = torch.optim.AdamW(clf.parameters(), lr=1e-3)
    imgs = [torch.rand(3, 150, 300, generator=g) for _ in range(16)]
    tgts = []
    for _ in imgs:
        xy = torch.rand(2, 2, generator=g) * torch.tensor([250.0, 110.0])
        wh = 12 + torch.rand(2, 1, generator=g) * 30
        tgts.append(
            {"boxes": torch.cat([xy, xy + wh], 1), "labels": torch.zeros(2, dtype=torch.int64)}
        )
    crops = torch.rand(128, 3, 32, 32, generator=g).contiguous(memory_format=torch.channels_last)
    labels = torch.randint(0, 11, (128,), generator=g)

    def box_step(bf16: bool) -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            losses = boxer(imgs, tgts)
        loss = sum(v.float() for v in losses.values())
        opt_b.zero_grad()
        loss.backward()
        opt_b.step()

    def clf_step(bf16: bool) -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits = clf(crops)
        loss = torch.nn.functional.cross_entropy(logits.float(), labels)
        opt_c.zero_grad()
        loss.backward()
        opt_c.step()

    return box_step, clf_step


def _median_ms(step: Callable[[], None], steps: int, repeats: int) -> float:
    for _ in range(3):  # warm-up: oneDNN picks its kernels on the first calls
        step()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        runs.append((time.perf_counter() - t0) / steps * 1000)
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60, help="classifier steps per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    torch.set_num_threads(os.cpu_count() or 1)
    box_step, clf_step = training_steps()
    res: dict[str, float] = {}
    for name, fn, n in (
        ("box stage", box_step, max(a.steps // 6, 5)),
        ("classifier", clf_step, a.steps),
    ):
        for bf16 in (False, True):
            res[f"{name}, {'bf16' if bf16 else 'float32'}"] = _median_ms(
                lambda fn=fn, bf16=bf16: fn(bf16), n, a.repeats
            )
    print(f"{'ms per training step (median)':34s} {'float32':>9s} {'bf16':>9s} {'speed-up':>9s}")
    for name in ("box stage", "classifier"):
        f32, bf = res[f"{name}, float32"], res[f"{name}, bf16"]
        print(f"{name:34s} {f32:9.1f} {bf:9.1f} {f32 / bf:8.2f}x")
    default = classifier_bf16_default(torch.device("cpu"))
    print(
        json.dumps({"threads": torch.get_num_threads(), "classifier_bf16_default": default, **res})
    )


if __name__ == "__main__":
    main()
