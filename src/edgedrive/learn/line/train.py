"""Train a line-point model on an edgedrive ``line`` dataset (docs/dataset-format.md).

What it does, following the OriginBot line follower's write-up where it says something:

* targets are its normalized point ``contract.crop_to_norm(x, y)`` (crop px -> [-1, 1]);
* augmentation on the resized uint8 RGB image: ``augment="originbot"`` (older name ``"seed"``)
  is the write-up's ``ColorJitter(0.3, 0.3, 0.3, 0.3)``; ``augment="wide"`` widens the
  brightness range to 0.25..1.9 and contrast to 0.5..1.5 (exposure changes of a real room go
  far beyond +-30%); an optional horizontal flip with ``xn -> -xn``; then the same
  normalization as the runtime (``edgedrive.perception.preprocess``);
* Adam, batch 24, a loss on the normalized point (:data:`LOSSES`: the write-up's MSE, L1 or
  smooth L1); the best-on-validation checkpoint is kept, chosen on the figure that is
  reported and gated on: the val P95 line-point error in frame px (:data:`BEST_ON`; ties by
  the mean).

Every choice is a field of :class:`edgedrive.learn.configs.TrainLineConfig`, whose defaults
(cosine schedule, ``wide`` augmentation, smooth L1) are the only ones; the write-up's own
(constant schedule, ``originbot`` augmentation, MSE) are values of the same fields.

Unlike the write-up, validation uses the dataset's own ``val`` split (assigned per session, so
near-duplicate frames of one session never sit on both sides), never a random 10% of frames.

Outputs in ``out_dir``: ``model.pt`` (best checkpoint, ``torch.load(weights_only=True)``),
``metrics.json``, ``loss.png`` and ``config.yaml``. Pixel errors are in 960x544 frame pixels.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import random
import re
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from edgedrive.contract import CROP_HEIGHT, CROP_MID_ROW, CROP_WIDTH, crop_to_norm, norm_to_frame
from edgedrive.errors import UserError
from edgedrive.learn.configs import (
    LINE_AUGMENT_ALIASES,
    LINE_AUGMENTS,
    LINE_LOSSES,
    TrainLineConfig,
)
from edgedrive.learn.models import build_model, model_info, save_checkpoint, spec_to_dict
from edgedrive.learn.plots import loss_curve
from edgedrive.perception.preprocess import InputSpec, crop, resize_rgb

log = logging.getLogger(__name__)

#: Decode the whole dataset into one uint8 array when it needs at most this many bytes.
CACHE_LIMIT_BYTES = 2 * 1024**3

CHECKPOINT_NAME = "model.pt"
METRICS_NAME = "metrics.json"
PLOT_NAME = "loss.png"

_XY_NAME = re.compile(r"^xy_(\d+)_(\d+)_.+\.(jpg|jpeg|png)$", re.IGNORECASE)


def xy_name_to_crop(name: str) -> tuple[float, float]:
    """The label in an OriginBot/JetBot file name ``xy_XXX_YYY_<uuid>.jpg`` -> (x, y) in crop px."""
    m = _XY_NAME.match(Path(name).name)
    if not m:
        raise UserError(f"{name}: not an xy_ label file name (expected xy_XXX_YYY_<uuid>.jpg)")
    return float(m.group(1)), float(m.group(2))


@dataclass(frozen=True)
class LineSample:
    """One line sample: image path, label (x, y) in crop px, split and session."""

    id: str
    image: Path
    x: float
    y: float
    split: str
    session: str


def read_line_samples(data_dir: str | Path) -> list[LineSample]:
    """The samples of a ``line`` dataset, via ``edgedrive.data.dataset.Dataset``.

    A malformed index raises :class:`edgedrive.data.dataset.DatasetError` naming the file, the
    line and the field; a dataset of another task raises ValueError. Every image's header is
    read (no decoding): a link, a path outside the dataset or a size other than the index
    states raises :class:`edgedrive.data.dataset.ImageFileError` naming the file. A missing
    or unreadable image is left to the training loop, which counts and skips it.
    """
    from edgedrive.data.dataset import Dataset, ImageFileError, Task

    ds = Dataset.open(data_dir)
    if ds.task is not Task.LINE:
        raise UserError(f"{ds.root}: task: expected 'line', got {ds.task.value!r}")
    if ds.excluded:
        log.warning(
            "%s: %d frames excluded with `dataset exclude` are left out", ds.root, len(ds.excluded)
        )
    for s in ds:
        try:
            ds.header_size(s)
        except ImageFileError as err:
            if err.reason not in ("missing_image", "corrupt_image", "unreadable"):
                raise
    return [
        LineSample(
            id=s.id,
            image=ds.image_path(s),
            x=s.point()[0],
            y=s.point()[1],
            split=s.split,
            session=s.session,
        )
        for s in ds
    ]


def load_rgb(path: Path, spec: InputSpec) -> np.ndarray | None:
    """Read an image file, crop and resize it as the runtime does: HxWx3 uint8 RGB, or None
    when it cannot be read (or declares more than the pixel limit)."""
    from edgedrive.data.dataset import ImageFileError, read_image_bgr

    try:
        bgr = read_image_bgr(path)
    except ImageFileError:
        return None
    return resize_rgb(crop(bgr), spec)


def targets_of(samples: list[LineSample]) -> np.ndarray:
    """Normalized (xn, yn) targets, float32 (N, 2)."""
    return np.asarray([crop_to_norm(s.x, s.y) for s in samples], dtype=np.float32).reshape(-1, 2)


def normalize_torch(chw_u8: torch.Tensor, spec: InputSpec) -> torch.Tensor:
    """uint8 (..., 3, H, W) RGB -> float32 ``(v / 255 - mean) / std``, as preprocess.normalize."""
    mean = torch.tensor(spec.mean, dtype=torch.float32).view(3, 1, 1)
    std = torch.tensor(spec.std, dtype=torch.float32).view(3, 1, 1)
    return (chw_u8.to(torch.float32) / 255.0 - mean) / std


class LineTorchDataset(Dataset):
    """(image, target) pairs: normalized float32 (3, H, W) and (xn, yn).

    ``images`` is an (N, H, W, 3) uint8 RGB cache; when None, files are decoded per item.
    """

    def __init__(
        self,
        samples: list[LineSample],
        spec: InputSpec,
        images: np.ndarray | None = None,
        augment: bool = False,
        hflip: bool = False,
        jitter: str = "originbot",
    ) -> None:
        from torchvision.transforms import ColorJitter

        self.samples = samples
        self.spec = spec
        self.images = images
        self.targets = torch.from_numpy(targets_of(samples))
        self.augment = augment
        self.hflip = hflip
        jitter = LINE_AUGMENT_ALIASES.get(jitter, jitter)
        if jitter not in JITTERS:
            raise ValueError(f"augment: expected one of {', '.join(JITTERS)}, got {jitter!r}")
        self.jitter = ColorJitter(**JITTERS[jitter])

    def __len__(self) -> int:
        return len(self.samples)

    def rgb(self, i: int) -> np.ndarray:
        if self.images is not None:
            return self.images[i]
        rgb = load_rgb(self.samples[i].image, self.spec)
        if rgb is None:  # checked up front; a file vanishing mid-training is an error
            raise OSError(f"{self.samples[i].image}: cannot be read")
        return rgb

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        img = torch.from_numpy(np.ascontiguousarray(self.rgb(i))).permute(2, 0, 1)
        target = self.targets[i].clone()
        if self.augment:
            # Flip first: ColorJitter is per-pixel, so the order does not change the result.
            if self.hflip and torch.rand(()) < 0.5:
                img = img.flip(-1)
                target[0] = -target[0]
            img = self.jitter(img)
        return normalize_torch(img, self.spec), target


def _decode_all(
    samples: list[LineSample], spec: InputSpec, progress: bool
) -> tuple[list[LineSample], np.ndarray | None, Counter]:
    """Check every image is readable; decode into one uint8 cache if it fits CACHE_LIMIT_BYTES."""
    from edgedrive.progress import progress_bar

    skipped: Counter = Counter()
    fits = len(samples) * spec.width * spec.height * 3 <= CACHE_LIMIT_BYTES
    kept: list[LineSample] = []
    cache: list[np.ndarray] = []
    for s in progress_bar(samples, desc="decode", disable=not progress, leave=False):
        if not s.image.is_file():
            skipped["missing image file"] += 1
            log.warning("%s: image file missing; sample %s skipped", s.image, s.id)
            continue
        if fits:
            rgb = load_rgb(s.image, spec)
        else:
            # Too big to cache: still check the header decodes so no sample drops mid-run.
            rgb = cv2.imread(str(s.image), cv2.IMREAD_REDUCED_COLOR_8)
        if rgb is None:
            skipped["unreadable image"] += 1
            log.warning("%s: image cannot be decoded; sample %s skipped", s.image, s.id)
            continue
        kept.append(s)
        if fits:
            cache.append(rgb)
    images = np.stack(cache) if fits and cache else None
    return kept, images, skipped


def _seed_everything(seed: int) -> torch.Generator:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - seeds any legacy global-RNG use in user code
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def _worker_init(worker_id: int) -> None:
    # Each worker's torch seed is derived from the loader generator; make numpy/random follow it.
    s = torch.initial_seed() % 2**32
    np.random.seed(s)  # noqa: NPY002 - as above, per worker
    random.seed(s)


def pixel_errors(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """Errors between normalized points, in 960x544 frame px: Euclidean and x-only mean/P95."""
    px, py = norm_to_frame(pred[:, 0].astype(np.float64), pred[:, 1].astype(np.float64))
    tx, ty = norm_to_frame(target[:, 0].astype(np.float64), target[:, 1].astype(np.float64))
    err = np.hypot(px - tx, py - ty)
    ex = np.abs(px - tx)
    return {
        "px_mean": float(err.mean()),
        "px_p95": float(np.percentile(err, 95)),
        "x_px_mean": float(ex.mean()),
        "x_px_p95": float(np.percentile(ex, 95)),
    }


@torch.no_grad()
def predict(model: torch.nn.Module, loader: DataLoader, device: torch.device) -> np.ndarray:
    """Normalized predictions (N, 2) for a loader, in loader order."""
    model.eval()
    out = [model(x.to(device)).float().cpu() for x, _ in loader]
    return torch.cat(out).numpy() if out else np.empty((0, 2), np.float32)


def _plot(history: list[dict[str, Any]], path: Path, title: str, loss: str = "mse") -> None:
    loss_curve(
        history,
        path,
        title,
        train_label=f"train {loss}",
        val_key="val_loss",
        ylabel="loss on normalized (x, y)",
    )


#: Photometric augmentations by name (torchvision ColorJitter arguments).
JITTERS: dict[str, dict[str, Any]] = {
    "originbot": {"brightness": 0.3, "contrast": 0.3, "saturation": 0.3, "hue": 0.3},
    # No hue: it is most of the jitter's time per image (docs/models.md), and colour casts come
    # from the simulated light (warm, cool) instead.
    "wide": {"brightness": (0.25, 1.9), "contrast": (0.5, 1.5), "saturation": 0.4, "hue": 0.0},
}


#: Training losses by name, on normalized (xn, yn); 1 normalized x unit is 480 frame px.
LOSSES: dict[str, Callable[[], torch.nn.Module]] = {
    "mse": torch.nn.MSELoss,
    "l1": torch.nn.L1Loss,
    # beta 0.01 normalized = 4.8 frame px: quadratic only within the accuracy target.
    "smooth_l1": lambda: torch.nn.SmoothL1Loss(beta=0.01),
}


# The best epoch is the one with the lowest val P95 line-point error (frame px): the figure the
# demo reports and the target is set on. Val MSE, the OriginBot write-up's choice, weighs the few
# frames with the largest errors most, and picked an epoch of far worse P95 (docs/models.md).
BEST_ON = "val_px_p95"

# The config's names are these tables' keys.
assert tuple(LOSSES) == LINE_LOSSES and tuple(JITTERS) == LINE_AUGMENTS


def is_better(row: dict[str, Any], best: dict[str, Any] | None) -> bool:
    """Whether epoch ``row`` beats ``best``: lower val P95 px, ties broken by the lower mean."""
    if best is None:
        return True
    return (row[BEST_ON], row["val_px_mean"]) < (best[BEST_ON], best["val_px_mean"])


def train_line(
    data_dir: str | Path,
    out_dir: str | Path,
    cfg: TrainLineConfig | None = None,
    *,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``cfg.model`` on the dataset's train split; return the metrics dict.

    ``cfg`` holds every choice (default: ``TrainLineConfig()``; its fields say what each
    does). The best-on-validation checkpoint (lowest val P95 px, :func:`is_better`) goes to
    ``out_dir/model.pt``; ``metrics.json``, ``loss.png`` and ``config.yaml`` beside it. The
    validation loss is always the MSE, whatever the training loss. ``progress``: show
    progress bars and a line per epoch.
    """
    from edgedrive.learn import distributed as ddp

    cfg = cfg or TrainLineConfig()
    # Under torchrun: one process of a DDP group (learn.distributed has the rules).
    with ddp.process_group(cfg.device) as ctx:
        return _train_line(data_dir, out_dir, cfg, ctx, progress and ctx.is_main)


def _train_line(
    data_dir: str | Path,
    out_dir: str | Path,
    cfg: TrainLineConfig,
    ctx: Any,
    progress: bool,
) -> dict[str, Any]:
    from edgedrive.learn import distributed as ddp
    from edgedrive.progress import progress_bar
    from edgedrive.runconfig import save_config

    data_dir, out_dir = Path(data_dir), Path(out_dir)
    info = model_info(cfg.model)
    seed, epochs, lr = cfg.seed, cfg.epochs, cfg.lr
    gen = _seed_everything(seed)
    dev = ctx.device
    main = ctx.is_main  # rank 0 alone writes files

    samples = read_line_samples(data_dir)
    split_counts = Counter(s.split for s in samples)
    if split_counts["val"] == 0:
        raise UserError(
            f"{data_dir}: the dataset has no val split (splits: {dict(split_counts)}): "
            "validation needs frames of a session it was not trained on. Record a second "
            "session (`edgedrive record ... --out runs/bags/NAME2`), then rebuild with both "
            "bags, naming one for val: `edgedrive dataset build BAG1 BAG2 --out DATASET "
            "--val-session NAME2 --overwrite`. With one bag, `dataset build` at "
            "--val-fraction above 0 splits it by time"
        )
    if split_counts["train"] == 0:
        raise UserError(
            f"{data_dir}: the dataset has no train split (splits: {dict(split_counts)})"
        )
    spec = info.spec
    if cfg.input_size is not None:
        spec = dataclasses.replace(spec, width=cfg.input_size[0], height=cfg.input_size[1])
    used = [s for s in samples if s.split in ("train", "val")]
    kept, images, skipped = _decode_all(used, spec, progress)
    train_idx = [i for i, s in enumerate(kept) if s.split == "train"]
    val_idx = [i for i, s in enumerate(kept) if s.split == "val"]
    if not train_idx or not val_idx:
        raise UserError(
            f"{data_dir}: no readable train or val images left (skipped: {dict(skipped)})"
        )

    jitter, hflip = cfg.augment, cfg.hflip

    def subset(idx: list[int], augment: bool) -> LineTorchDataset:
        sub_images = images[idx] if images is not None else None
        return LineTorchDataset([kept[i] for i in idx], spec, sub_images, augment, hflip, jitter)

    train_ds, val_ds = subset(train_idx, True), subset(val_idx, False)
    loader_kw: dict[str, Any] = {
        "batch_size": cfg.batch_size,
        "num_workers": cfg.workers,
        "worker_init_fn": _worker_init if cfg.workers else None,
        "pin_memory": dev.type == "cuda",
    }
    val_loader = DataLoader(val_ds, shuffle=False, **loader_kw)
    sampler = None
    if ctx.distributed:
        # Global batch split over the processes, the LR unchanged (learn.distributed).
        train_src = ddp.SeededPerSample(train_ds, seed)
        sampler = ddp.sampler_for(train_src, ctx, seed)
        loader_kw["batch_size"] = ddp.per_process_batch(cfg.batch_size, ctx)
        train_loader = DataLoader(train_src, sampler=sampler, **loader_kw)
    else:
        train_loader = DataLoader(train_ds, shuffle=True, generator=gen, **loader_kw)

    bare, _ = build_model(info.name, spec, cfg.weights, **cfg.model_options)
    bare.to(dev)
    net = ddp.wrap_model(bare, ctx)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = (
        torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs * len(train_loader))
        if cfg.lr_schedule == "cosine"
        else None
    )
    loss_fn = LOSSES[cfg.loss]()
    val_targets = val_ds.targets.numpy()

    if main:
        out_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out_dir)
    ckpt_path = out_dir / CHECKPOINT_NAME
    history: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    first_epoch = 1
    amp = ddp.mixed_precision(ctx)
    if ddp.resuming_after_restart(ctx):
        # torchrun restarted the workers: go on from the last finished epoch.
        state = ddp.load_last(out_dir, unwrap_net=ddp.unwrap(net), opt=opt, sched=sched)
        if state is not None:
            history, best = state["history"], state["best"]
            first_epoch = int(state["epoch"]) + 1

    def _write_metrics(
        history: list[dict[str, Any]], best: dict[str, Any], complete: bool
    ) -> dict[str, Any]:
        # Written after every epoch too, so a long run can be watched and a crash leaves a record.
        metrics: dict[str, Any] = {
            "model": info.name,
            "input": spec_to_dict(spec),
            "data_dir": str(data_dir),
            "n_train": len(train_idx),
            "n_val": len(val_idx),
            "n_test_unused": split_counts["test"],
            "skipped": dict(skipped),
            "cached": images is not None,
            "complete": complete,
            "epochs": history,
            "best_epoch": best["epoch"],
            "best_on": BEST_ON,
            "best": best,
            "batch_size": cfg.batch_size,
            "lr": lr,
            "lr_schedule": cfg.lr_schedule,
            "seed": seed,
            "hflip": hflip,
            "augment": jitter,
            "loss": cfg.loss,
            "arch": dict(getattr(bare, "arch", {})),
            "device": str(dev),
            "frame_px": "960x544 frame pixels",
            "processes": ctx.world_size,
            "backend": ctx.backend,
            "restarts": ddp.restart_count(),
            "checkpoint": str(ckpt_path),
            "metrics_path": str(out_dir / METRICS_NAME),
            "plot_path": str(out_dir / PLOT_NAME),
        }
        (out_dir / METRICS_NAME).write_text(json.dumps(metrics, indent=2), encoding="utf-8")
        return metrics

    for epoch in range(first_epoch, epochs + 1):
        net.train()
        if sampler is not None:
            sampler.set_epoch(epoch)
            train_loader.dataset.set_epoch(epoch)
        t0 = time.perf_counter()
        total, n_seen = 0.0, 0
        bar = progress_bar(
            train_loader, desc=f"epoch {epoch}/{epochs}", disable=not progress, leave=False
        )
        for x, y in bar:
            x, y = x.to(dev, non_blocking=True), y.to(dev, non_blocking=True)
            opt.zero_grad(set_to_none=True)
            # bf16 autocast on GPUs under torchrun (mixed precision); fp32 everywhere else.
            with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=amp):
                batch_loss = loss_fn(net(x).float(), y)
            batch_loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
            total += batch_loss.item() * len(x)
            n_seen += len(x)
            bar.set_postfix(loss=f"{total / n_seen:.4f}")
        total, n_seen = ddp.mean_over_processes(total, n_seen, ctx)
        train_s = time.perf_counter() - t0
        if not main:
            continue  # validation, checkpoints and metrics are rank 0's
        pred = predict(ddp.unwrap(net), val_loader, dev)
        val_loss = float(np.mean((pred - val_targets) ** 2))
        errs = pixel_errors(pred, val_targets)
        row = {
            "epoch": epoch,
            "train_loss": total / n_seen,
            "val_loss": val_loss,
            "val_px_mean": errs["px_mean"],
            "val_px_p95": errs["px_p95"],
            "val_x_px_mean": errs["x_px_mean"],
            "val_x_px_p95": errs["x_px_p95"],
            "train_images_per_s": n_seen / train_s,
            "seconds": time.perf_counter() - t0,
        }
        history.append(row)
        improved = is_better(row, best)
        if improved:
            best = dict(row)
            save_checkpoint(ckpt_path, ddp.unwrap(net), info.name, spec, metrics=best)
        _write_metrics(history, best, complete=epoch == epochs)
        if ctx.distributed:
            ddp.save_last(out_dir, epoch, ddp.unwrap(net), opt, sched, history, best)
        if progress:
            # The epoch's bar is closed (and cleared on a terminal): a plain print is safe.
            print(
                f"epoch {epoch}: train {row['train_loss']:.5f} val {val_loss:.5f} "
                f"val px mean {errs['px_mean']:.1f} p95 {errs['px_p95']:.1f} "
                f"({row['train_images_per_s']:.0f} img/s)"
                f"{' * (best val P95 so far)' if improved else ''}"
            )

    if not main:
        ddp.barrier(ctx)  # rank 0 writes the last files before the group goes
        return {}
    assert best is not None
    metrics = _write_metrics(history, best, complete=True)
    _plot(history, out_dir / PLOT_NAME, f"{info.name} {spec.width}x{spec.height}", cfg.loss)
    ddp.barrier(ctx)
    return metrics


def write_synthetic_line_dataset(
    out_dir: str | Path,
    n: int = 48,
    seed: int = 0,
    val_fraction: float = 0.25,
) -> Path:
    """A tiny line dataset for tests and smoke runs: a dark line on a light, noisy floor.

    Each 960x224 crop-px image shows a straight dark band through a known point on the middle
    row at a random tilt; the label is that point. Sessions of about 4 frames; the first
    ``val_fraction`` of the sessions are ``val`` (fixed, not hashed, so tiny sets always have one).
    """
    from edgedrive.data.dataset import DatasetWriter

    out_dir = Path(out_dir)
    rng = np.random.default_rng(seed)
    w, h = CROP_WIDTH, CROP_HEIGHT
    n_sessions = max(2, n // 4)
    n_val = min(n_sessions - 1, max(1, round(n_sessions * val_fraction)))
    splits = {f"s{i}": ("val" if i < n_val else "train") for i in range(n_sessions)}
    with DatasetWriter(
        out_dir,
        "line",
        split_overrides=splits,
        overwrite=True,
        jpeg_quality=90,
        created_by="edgedrive.learn.line.train.write_synthetic_line_dataset",
        notes="synthetic",
    ) as writer:
        for i in range(n):
            x = float(rng.uniform(0.1 * w, 0.9 * w))
            y = float(CROP_MID_ROW)
            tilt = float(rng.uniform(-0.6, 0.6))  # px of x per px of y
            bg = int(rng.integers(150, 230))
            img = np.clip(bg + rng.normal(0, 6, (h, w, 3)), 0, 255).astype(np.uint8)
            p0 = (round(x - tilt * y), 0)
            p1 = (round(x + tilt * (h - 1 - y)), h - 1)
            dark = int(rng.integers(10, 60))
            cv2.line(img, p0, p1, (dark, dark, dark), thickness=int(rng.integers(18, 30)))
            writer.add(
                img,
                {"x": round(x, 1), "y": y},
                session=f"s{i % n_sessions}",
                provenance={"world": "synthetic"},
                sample_id=f"s{i % n_sessions}-{i:05d}",
            )
    return out_dir
