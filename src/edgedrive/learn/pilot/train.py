"""Train a pilot (image -> normalised steering[, throttle]) on drive datasets.

* Samples come from ``learn.pilot.data`` (the datasets' per-session split; excluded ranges
  left out and counted). Validation is the ``val`` split: whole sessions never trained on.
* Augmentation, on the training batch (``learn.pilot.augment``): a horizontal flip with
  steering negated (``flip``, p = 0.5; off by default: on a real one-way track it kept pilots
  from learning, docs/pilot.md), photometric changes (``photometric``): brightness
  x0.25..1.6, contrast x0.6..1.4, a per-channel colour cast x0.85..1.15 and pixel noise (std
  0..6 of 255), and random soft-edged shadows drawn on the image (``shadows``, p = 0.5).
* Loss: MSE (the default; DonkeyCar's and the Donkey write-up's) or smooth L1 (beta 0.05) on the
  normalised outputs;
  ``donkey_categorical`` trains steering with cross-entropy over its bins instead.
* Adam with a cosine decay over ``epochs`` (or ``lr_schedule="constant"``); the epoch with
  the lowest val MSE (mean over the outputs) is kept as ``model.pt``; early stopping after
  ``patience`` epochs without an improvement of ``min_delta``. ``last.pt`` holds the latest
  epoch with the optimizer's and schedule's state for ``resume``.

Outputs in the run folder: ``model.pt``, ``last.pt``, ``metrics.json``, ``loss.png`` and
``config.yaml``. Under torchrun the run is a DDP group: each process trains on its share of
the global batch, rank 0 alone validates and writes, and a restarted group resumes from
``last.pt`` (:func:`train_pilot`; docs/scaling.md).
"""

from __future__ import annotations

import json
import random
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from edgedrive.compat import UTC
from edgedrive.errors import UserError
from edgedrive.learn.pilot.augment import flip_batch, photometric, shadows
from edgedrive.learn.pilot.config import PILOT_ARCHS, TrainPilotConfig
from edgedrive.learn.pilot.data import DriveData, decode_frames, read_drive_data, targets
from edgedrive.learn.pilot.export import load_pilot_checkpoint, save_pilot_checkpoint
from edgedrive.learn.pilot.models import ARCHS, arch_info, build_pilot, steering_bin
from edgedrive.learn.plots import loss_curve
from edgedrive.perception.pilot import PilotSpec

CHECKPOINT_NAME = "model.pt"
LAST_NAME = "last.pt"
METRICS_NAME = "metrics.json"
PLOT_NAME = "loss.png"
#: smooth L1's beta, normalised units: quadratic within 0.05 of the label (2.5 % of the range).
SMOOTH_L1_BETA = 0.05
#: Normalisation of the own architectures' inputs (``resnet18`` uses ImageNet's).
PLAIN_MEAN = (0.5, 0.5, 0.5)
PLAIN_STD = (0.25, 0.25, 0.25)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

assert tuple(ARCHS) == PILOT_ARCHS  # the config's names are the model table's keys


def camera_name_for(size: tuple[int, int]) -> str:
    """The camera profile whose frames are ``size`` (width, height) px, else "custom"."""
    from edgedrive.camera import CAMERA_PROFILES, load_camera

    for name in CAMERA_PROFILES:
        cam = load_camera(name)
        if (cam.width, cam.height) == tuple(size):
            return name
    return "custom"


def make_spec(cfg: TrainPilotConfig, data: DriveData) -> PilotSpec:
    """The run's PilotSpec: the frames' size, the config's (or the arch's) crop and input,
    the throttle range of the training labels unless the config gives one."""
    info = arch_info(cfg.arch)
    w, h = data.frame_size
    top = cfg.crop_top if cfg.crop_top is not None else round(info.crop_top_fraction * h)
    bottom = cfg.crop_bottom if cfg.crop_bottom is not None else h
    if not 0 <= top < bottom <= h:
        raise UserError(
            f"crop rows {top}..{bottom} do not fit the datasets' {w}x{h} px frames "
            "(crop_top < crop_bottom <= height)"
        )
    iw, ih = cfg.input_size or info.input_size
    if cfg.throttle_range is not None:
        t_lo, t_hi = cfg.throttle_range
    else:
        thr = [s.throttle for s in data.split("train")] or [0.0]
        t_lo, t_hi = float(min(thr)), float(max(thr))
    return PilotSpec(
        camera_width=w,
        camera_height=h,
        camera=cfg.camera or camera_name_for((w, h)),
        crop_top=top,
        crop_bottom=bottom,
        input_width=iw,
        input_height=ih,
        outputs=tuple(cfg.outputs),
        color="rgb",
        mean=IMAGENET_MEAN if info.imagenet_norm else PLAIN_MEAN,
        std=IMAGENET_STD if info.imagenet_norm else PLAIN_STD,
        throttle_min=max(-1.0, t_lo),
        throttle_max=min(1.0, t_hi),
        arch=cfg.arch,
        created_at=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        extra={"flip_trained": str(cfg.flip).lower(), "shadows_trained": str(cfg.shadows).lower()},
    )


def _seed_everything(seed: int) -> torch.Generator:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - seeds any legacy global-RNG use
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def _step_seed(seed: int, epoch: int, step: int, rank: int) -> int:
    """The augmentation seed of one rank's share of one step under torchrun: distinct for
    every (seed, epoch, step, rank), so that a restarted group draws what it drew before."""
    return ((seed * 1_000_003 + epoch) * 1_000_003 + step) * 10_007 + rank


def to_input(batch_u8: torch.Tensor, spec: PilotSpec) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> float32 (N, 3, H, W), ``(v / 255 - mean) / std`` as the runtime."""
    x = batch_u8.permute(0, 3, 1, 2).to(torch.float32) / 255.0
    mean = torch.tensor(spec.mean, dtype=torch.float32, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(spec.std, dtype=torch.float32, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


class TrainForward(torch.nn.Module):
    """The pilot's training-time forward: a categorical pilot's logits, another's outputs.
    DDP synchronizes gradients only through a module's ``forward``, so this is what it wraps."""

    def __init__(self, pilot: torch.nn.Module) -> None:
        super().__init__()
        self.pilot = pilot

    def forward(self, x: torch.Tensor) -> Any:
        if getattr(self.pilot, "categorical", False):
            return self.pilot.logits(x)
        return self.pilot(x)


def _loss(out: Any, y: torch.Tensor, loss: str, bins: int, categorical: bool) -> torch.Tensor:
    """The mean training loss of a :class:`TrainForward` output ``out`` against ``y``."""
    if categorical:
        steer_logits, thr = out
        total = F.cross_entropy(steer_logits.float(), steering_bin(y[:, 0], bins))
        if thr is not None:
            total = total + F.smooth_l1_loss(thr.float(), y[:, 1:2], beta=SMOOTH_L1_BETA)
        return total
    pred = out.float()
    if loss == "mse":
        return F.mse_loss(pred, y)
    return F.smooth_l1_loss(pred, y, beta=SMOOTH_L1_BETA)


@torch.no_grad()
def predict_u8(
    model: torch.nn.Module, images: np.ndarray, spec: PilotSpec, dev: torch.device, bs: int = 256
) -> np.ndarray:
    """Model outputs (N, K) for uint8 network inputs (N, H, W, 3)."""
    model.eval()
    out = [
        model(to_input(torch.from_numpy(images[i : i + bs]).to(dev), spec)).float().cpu()
        for i in range(0, len(images), bs)
    ]
    return torch.cat(out).numpy() if out else np.empty((0, len(spec.outputs)), np.float32)


def errors(pred: np.ndarray, y: np.ndarray, outputs: tuple[str, ...]) -> dict[str, float]:
    """Per output: MAE, RMSE and P95 |error| (normalised units); ``mse``: mean over outputs;
    ``steering_sign_agreement``: share of frames with |label| > 0.05 steered the same way."""
    out: dict[str, float] = {"mse": float(np.mean((pred - y) ** 2))}
    for j, name in enumerate(outputs):
        e = np.abs(pred[:, j] - y[:, j])
        out[f"{name}_mae"] = float(e.mean())
        out[f"{name}_rmse"] = float(np.sqrt(np.mean(e**2)))
        out[f"{name}_p95"] = float(np.percentile(e, 95))
    turning = np.abs(y[:, 0]) > 0.05
    if turning.any():
        same = np.sign(pred[turning, 0]) == np.sign(y[turning, 0])
        out["steering_sign_agreement"] = float(same.mean())
    return out


def epoch_order(n: int, draw_p: torch.Tensor | None, gen: torch.Generator) -> torch.Tensor:
    """The frame indices of one epoch: every frame once (a permutation) without weights, else
    ``n`` draws with replacement, frame i with probability proportional to ``draw_p[i]``."""
    if draw_p is None:
        return torch.randperm(n, generator=gen)
    return torch.multinomial(draw_p, n, replacement=True, generator=gen)


def _by_source(
    pred: np.ndarray, y: np.ndarray, src: np.ndarray, names: list[str], outputs: tuple[str, ...]
) -> dict[str, Any]:
    """``val_by_source``: each dataset's own val errors (``errors``), when there are several;
    a dataset with no val frames is left out of it (its count in ``n_val_by_source`` is 0)."""
    if len(names) < 2:
        return {}
    out = {}
    for k, name in enumerate(names):
        m = src == k
        if m.any():
            out[name] = {"frames": int(m.sum()), **errors(pred[m], y[m], outputs)}
    return {"val_by_source": out}


class EarlyStopping:
    """Stop after ``patience`` epochs whose val loss is not ``min_delta`` below the best
    (``patience`` 0: never). :meth:`step` returns whether this epoch is a new best."""

    def __init__(self, patience: int, min_delta: float) -> None:
        self.patience, self.min_delta = patience, min_delta
        self.best = float("inf")
        self.bad_epochs = 0

    def step(self, value: float) -> bool:
        if value < self.best - self.min_delta:
            self.best, self.bad_epochs = value, 0
            return True
        self.bad_epochs += 1
        return False

    @property
    def should_stop(self) -> bool:
        return self.patience > 0 and self.bad_epochs >= self.patience

    def state(self) -> dict[str, float]:
        return {"best": self.best, "bad_epochs": self.bad_epochs}

    def load(self, state: dict[str, Any]) -> None:
        self.best, self.bad_epochs = float(state["best"]), int(state["bad_epochs"])


def _plot(history: list[dict[str, Any]], path: Path, title: str, loss: str) -> None:
    loss_curve(
        history,
        path,
        title,
        train_label=f"train {loss}",
        val_key="val_mse",
        ylabel="loss (normalised units)",
    )


def train_pilot(
    cfg: TrainPilotConfig, out_dir: str | Path, *, resume: bool = False, progress: bool = True
) -> dict[str, Any]:
    """Train ``cfg`` on ``cfg.data`` into ``out_dir``; returns the metrics dict (also in
    ``metrics.json``). ``resume``: continue from ``out_dir/last.pt`` (same config).

    ``cfg.data`` may name s3:// or gs:// datasets (read through the local cache; the URLs stay
    in config.yaml). Under torchrun it is one process of a DDP group, and returns {} on every
    rank but 0 (learn.distributed and docs/scaling.md have the rules): every rank draws the
    same global batch (one process's order), then augments and trains on its contiguous share
    of it, with an augmentation stream per (step, rank).
    """
    from edgedrive.learn import distributed as ddp

    with ddp.process_group(cfg.device) as ctx:
        return _train_pilot(cfg, Path(out_dir), ctx, resume, progress and ctx.is_main)


def _train_pilot(
    cfg: TrainPilotConfig, out_dir: Path, ctx: Any, resume: bool, progress: bool
) -> dict[str, Any]:
    from edgedrive.learn import distributed as ddp
    from edgedrive.progress import progress_bar
    from edgedrive.runconfig import save_config
    from edgedrive.storage.files import shared_input_dataset
    from edgedrive.storage.urls import is_remote

    # Absolute paths (or URLs) in the saved config: export reads the frames again from
    # wherever it runs.
    cfg = cfg.model_copy(
        update={"data": [d if is_remote(d) else str(Path(d).resolve()) for d in cfg.data]}
    )
    if cfg.batch_size < ctx.world_size:
        raise UserError(
            f"batch_size {cfg.batch_size} is the global batch, split over {ctx.world_size} "
            f"processes: give --batch-size {ctx.world_size} or more"
        )
    gen = _seed_everything(cfg.seed)
    aug_gen = torch.Generator().manual_seed(cfg.seed + 1)
    dev = ctx.device
    main = ctx.is_main  # rank 0 alone validates and writes files
    # torchrun restarted the group (--max-restarts): go on from the last finished epoch.
    resume = resume or (ddp.resuming_after_restart(ctx) and (out_dir / LAST_NAME).is_file())
    data = read_drive_data([str(shared_input_dataset(d)) for d in cfg.data])
    counts = data.summary()
    if counts["val"]["frames"] == 0 or counts["train"]["frames"] == 0:
        raise UserError(
            f"{', '.join(data.datasets)}: pilots validate on whole sessions they never trained "
            f"on, and there are {counts['train']['sessions']} train and "
            f"{counts['val']['sessions']} val sessions. Record another session and rebuild "
            "with `edgedrive dataset build BAG1 BAG2 --task drive --val-session NAME2`"
        )
    spec = make_spec(cfg, data)
    notes: list[str] = []
    if resume:
        last = out_dir / LAST_NAME
        if not last.is_file():
            raise UserError(f"{last}: nothing to resume (no last checkpoint in {out_dir})")
        _, spec, last_ckpt = load_pilot_checkpoint(last)
        notes.append(f"resumed from {last} after epoch {int(last_ckpt['epoch'])}")
    train_s, train_x, skip_t = decode_frames(data.split("train"), spec, progress=progress)
    val_s, val_x, skip_v = decode_frames(data.split("val"), spec, progress=progress)
    skipped = skip_t + skip_v + data.skipped
    if not len(train_s) or not len(val_s):
        raise UserError(f"no readable train or val frames left (skipped: {dict(skipped)})")
    train_y = torch.from_numpy(targets(train_s, spec.outputs))
    val_y = targets(val_s, spec.outputs)
    sources = data.source_names()
    train_src = np.array([s.source for s in train_s], dtype=np.int64)
    val_src = np.array([s.source for s in val_s], dtype=np.int64)
    # Per-frame sampling weights (cfg.data_weights, one per dataset), else every frame once.
    draw_p = None
    if cfg.data_weights is not None:
        draw_p = torch.tensor(np.asarray(cfg.data_weights, dtype=np.float64)[train_src])

    options: dict[str, Any] = {}
    if cfg.arch == "donkey_categorical":
        options["bins"] = cfg.bins
    if cfg.arch == "resnet18" and cfg.weights:
        options["weights"] = cfg.weights
    model = build_pilot(cfg.arch, (spec.input_width, spec.input_height), len(spec.outputs),
                        **options)  # fmt: skip
    if cfg.arch == "resnet18" and not getattr(model, "pretrained", False):
        notes.append(
            "resnet18: no ImageNet weights on this machine (none given with weights:), so the "
            "frozen ResNet18 backbone is random and only fc trains"
        )
    model.to(dev)
    categorical = bool(getattr(model, "categorical", False))
    # Under torchrun: DDP (SyncBatchNorm on CUDA, converted in place inside ``model``).
    net = ddp.wrap_model(TrainForward(model), ctx)
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = -(-len(train_s) // cfg.batch_size)
    sched = (
        torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs * steps_per_epoch)
        if cfg.lr_schedule == "cosine"
        else None
    )
    stopper = EarlyStopping(cfg.patience, cfg.min_delta)
    history: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    start_epoch = 1
    if resume:
        model.load_state_dict(last_ckpt["state_dict"])
        opt.load_state_dict(last_ckpt["optimizer"])
        if sched is not None and last_ckpt.get("scheduler"):
            sched.load_state_dict(last_ckpt["scheduler"])
            sched.T_max = cfg.epochs * steps_per_epoch  # the resumed run may have more epochs
        history = list(last_ckpt["history"])
        best = dict(last_ckpt["best"]) if last_ckpt.get("best") else None
        stopper.load(last_ckpt["stopper"])
        start_epoch = int(last_ckpt["epoch"]) + 1
        gen.manual_seed(cfg.seed + start_epoch)
        aug_gen.manual_seed(cfg.seed + 1 + start_epoch)

    if main:
        out_dir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out_dir)
    n_train = len(train_s)
    stopped_early = False
    amp = ddp.mixed_precision(ctx)

    def write_metrics(complete: bool) -> dict[str, Any]:
        m: dict[str, Any] = {
            "arch": cfg.arch,
            "outputs": list(spec.outputs),
            "spec": spec.to_metadata(),
            "data": data.datasets,
            "data_weights": cfg.data_weights,
            "sources": sources,
            "n_train_by_source": {n: int((train_src == k).sum()) for k, n in enumerate(sources)},
            "n_val_by_source": {n: int((val_src == k).sum()) for k, n in enumerate(sources)},
            "split": "per session (the datasets' split field)",
            "train_sessions": counts["train"]["sessions"],
            "val_sessions": counts["val"]["sessions"],
            "n_train": n_train,
            "n_val": len(val_s),
            "n_test_unused": counts["test"]["frames"],
            "excluded": data.excluded,
            "skipped": dict(skipped),
            "loss": cfg.loss if cfg.arch != "donkey_categorical" else "cross_entropy+smooth_l1",
            "lr": cfg.lr,
            "lr_schedule": cfg.lr_schedule,
            "flip": cfg.flip,
            "photometric": cfg.photometric,
            "shadows": cfg.shadows,
            "device": str(dev),
            "batch_size": cfg.batch_size,
            "processes": ctx.world_size,
            "backend": ctx.backend,
            "restarts": ddp.restart_count(),
            "trainable_params": sum(p.numel() for p in params),
            "epochs": history,
            "best_epoch": best["epoch"] if best else None,
            "best_on": "val_mse",
            "best": best,
            "stopped_early": stopped_early,
            "complete": complete,
            "notes": notes,
            "units": spec.units,
        }
        (out_dir / METRICS_NAME).write_text(json.dumps(m, indent=2), encoding="utf-8")
        return m

    for epoch in range(start_epoch, cfg.epochs + 1):
        if ddp.broadcast(stopper.should_stop, ctx):  # rank 0's stopper: it alone validates
            stopped_early = True
            break
        net.train()
        t0 = time.perf_counter()
        order = epoch_order(n_train, draw_p, gen)
        total, seen = 0.0, 0
        bar = progress_bar(
            range(0, n_train, cfg.batch_size),
            desc=f"epoch {epoch}/{cfg.epochs}",
            disable=not progress,
            leave=False,
        )
        for step, i in enumerate(bar):
            idx = order[i : i + cfg.batch_size]
            # Under torchrun, this rank's part of the global batch (all of it for one process),
            # augmented by this rank alone, from a stream of its own for this step.
            share, n_mine, factor = ddp.global_batch_share(len(idx), ctx)
            idx = idx[share]
            if ctx.distributed:
                aug_gen.manual_seed(_step_seed(cfg.seed, epoch, step, ctx.rank))
            xb = torch.from_numpy(train_x[idx.numpy()])
            yb = train_y[idx]
            if cfg.flip:
                xb, yb = flip_batch(xb, yb, torch.rand(len(idx), generator=aug_gen) < 0.5)
            if cfg.shadows:
                xb = shadows(xb, aug_gen)
            if cfg.photometric:
                xb = photometric(xb, aug_gen)
            x, y = to_input(xb.to(dev), spec), yb.to(dev)
            opt.zero_grad(set_to_none=True)
            # bf16 autocast on GPUs under torchrun (mixed precision); fp32 everywhere else.
            with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=amp):
                out = net(x)
            batch_loss = _loss(out, y, cfg.loss, cfg.bins, categorical)
            # factor: DDP's mean of the gradients becomes the global batch's (1.0 alone).
            (batch_loss * factor if factor != 1.0 else batch_loss).backward()
            opt.step()
            if sched is not None:
                sched.step()
            total += batch_loss.item() * n_mine
            seen += n_mine
            if seen and step % cfg.log_every == 0:  # an empty last share holds 0 frames
                bar.set_postfix(loss=f"{total / seen:.4f}")
        total, seen = ddp.mean_over_processes(total, seen, ctx)
        secs = time.perf_counter() - t0
        if not main:
            continue  # validation, checkpoints and metrics are rank 0's
        pred = predict_u8(model, val_x, spec, dev)
        errs = errors(pred, val_y, spec.outputs)
        row = {
            "epoch": epoch,
            "train_loss": total / seen,
            "val_mse": errs["mse"],
            **{f"val_{k}": v for k, v in errs.items() if k != "mse"},
            **_by_source(pred, val_y, val_src, sources, spec.outputs),
            "train_frames_per_s": seen / secs,
            "seconds": time.perf_counter() - t0,
        }
        history.append(row)
        improved = stopper.step(row["val_mse"])
        if improved:
            best = dict(row)
            save_pilot_checkpoint(out_dir / CHECKPOINT_NAME, model, cfg.arch, spec, options, best)
        save_pilot_checkpoint(
            out_dir / LAST_NAME, model, cfg.arch, spec, options, row,
            extra={"optimizer": opt.state_dict(), "epoch": epoch,
                   "scheduler": sched.state_dict() if sched is not None else {}, "history": history,
                   "best": best, "stopper": stopper.state()},
        )  # fmt: skip
        write_metrics(complete=False)
        if progress:
            print(
                f"epoch {epoch}: train {row['train_loss']:.5f} val MSE {row['val_mse']:.5f} "
                f"steering MAE {row['val_steering_mae']:.3f} "
                f"({row['train_frames_per_s']:.0f} frames/s){' *' if improved else ''}"
            )
    if not main:
        return {}
    if best is None:
        raise UserError(f"{out_dir}: no epoch trained (epochs {cfg.epochs}, resumed past it?)")
    metrics = write_metrics(complete=True)
    _plot(history, out_dir / PLOT_NAME, f"{cfg.arch} {spec.input_width}x{spec.input_height}",
          metrics["loss"])  # fmt: skip
    return metrics


def spec_of_run(run_dir: str | Path) -> PilotSpec:
    """The PilotSpec of a run's best checkpoint."""
    return load_pilot_checkpoint(Path(run_dir) / CHECKPOINT_NAME)[1]


def write_synthetic_drive_dataset(
    out_dir: str | Path, n: int = 48, seed: int = 0, n_sessions: int = 4
) -> Path:
    """A tiny drive dataset for tests and benchmarks: 160x120 px frames of a dark band on a
    light noisy floor whose column sets the label (steering = -(column - 80) / 80, left > 0;
    throttle 0.2..0.5 from the band's width). Session ``d0`` is ``val``, the others ``train``."""
    import cv2

    from edgedrive.data.dataset import DatasetWriter

    out_dir = Path(out_dir)
    rng = np.random.default_rng(seed)
    w, h = 160, 120
    splits = {f"d{i}": ("val" if i == 0 else "train") for i in range(n_sessions)}
    with DatasetWriter(
        out_dir, "drive", split_overrides=splits, overwrite=True, jpeg_quality=90,
        created_by="edgedrive.learn.pilot.train.write_synthetic_drive_dataset", notes="synthetic",
    ) as writer:  # fmt: skip
        for i in range(n):
            col = float(rng.uniform(16, w - 16))
            width = int(rng.integers(6, 20))
            img = np.clip(rng.integers(150, 230) + rng.normal(0, 6, (h, w, 3)), 0, 255)
            img = img.astype(np.uint8)
            cv2.line(img, (round(col), h // 4), (round(col), h - 1), (30, 30, 30), width)
            session = f"d{i % n_sessions}"
            label = {
                "steering": round(float(np.clip(-(col - w / 2) / (w / 2), -1, 1)), 4),
                "throttle": round(0.2 + 0.3 * (width - 6) / 14, 4),
            }
            writer.add(img, label, session=session, sample_id=f"{session}-{i:05d}")
    return out_dir
