"""Train the sign detector on a boxes dataset's train split; validate on its val split.

:func:`train_detector` trains the box stage (AdamW, warm-up and cosine, gradient clipping),
then for ``fcos_cls`` the crop classifier (:mod:`.train_classifier`), calibrates the
confidence on val (:mod:`edgedrive.learn.signs.classifier`), and writes the checkpoint, the
metrics on val and test, the confusion matrices and the config.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from edgedrive.data.dataset.boxes import BoxSample
from edgedrive.detection_metrics import box_iou, ignored_predictions
from edgedrive.errors import UserError
from edgedrive.learn import distributed as ddp
from edgedrive.learn.configs import TrainDetectorConfig
from edgedrive.learn.distributed import DistContext
from edgedrive.learn.signs.augment import Augment
from edgedrive.learn.signs.classifier import TwoStageSignDetector, fit_calibration
from edgedrive.learn.signs.evaluate import evaluate_split, predict_torch
from edgedrive.learn.signs.model import (
    box_stage,
    build_detector,
    checkpoint_meta,
    load_detector_checkpoint,
    save_detector_checkpoint,
)
from edgedrive.learn.signs.samples import as_input, gt_of, load_rgb, read_training_samples
from edgedrive.learn.signs.schedule import Limit, lr_at, now
from edgedrive.learn.signs.train_classifier import (
    ClassifierRecipe,
    classifier_bf16_default,
    fit_classifier,
    rng_state,
    set_rng_state,
)

CHECKPOINT_NAME = "detector.pt"
METRICS_NAME = "metrics.json"


def _fit_boxes(
    model: nn.Module,
    train: Sequence[BoxSample],
    cache: Sequence[np.ndarray] | None,
    aug: Augment,
    dev: torch.device,
    limit: Limit,
    *,
    batch_size: int,
    lr: float,
    weight_decay: float,
    log_every: int,
    ctx: DistContext | None = None,
    seed: int = 0,
    resume: dict[str, Any] | None = None,
    on_epoch: Callable[[dict[str, Any], torch.optim.Optimizer], None] | None = None,
) -> dict[str, Any]:
    """Train a torchvision detector (AdamW, warm-up + cosine, clipping); returns its stats.

    Under torchrun (``ctx.distributed``; ``model`` wrapped in DDP) ``batch_size`` is the
    global batch: each process takes its ``batch_size / N`` images of the epoch's
    DistributedSampler share (seed ``seed``, ``set_epoch``), and the processes agree on the
    time budget's progress every step (rank 0's clock may run ahead of the others').

    Elastic resume: after every epoch ``on_epoch`` gets ``{"epoch", "step", "seen",
    "history", "elapsed_s"}`` and the optimizer; ``resume`` (those plus ``"optimizer"``) goes
    on with the next epoch (``aug.rng`` and ``limit.t0`` already put back by the caller)."""
    ctx = ctx or DistContext(0, 1, 0, dev, None)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    rng = aug.rng
    share = ddp.per_process_batch(batch_size, ctx)
    n_share = -(-len(train) // ctx.world_size)  # DistributedSampler pads to a multiple of N
    steps_per_epoch = math.ceil(n_share / share)
    history: list[dict[str, float]] = []
    step = epoch = seen = 0
    if resume is not None:
        opt.load_state_dict(resume["optimizer"])
        step, epoch, seen = int(resume["step"]), int(resume["epoch"]), int(resume["seen"])
        history = list(resume["history"])
    # A state written after the last epoch: nothing left to train in this stage.
    stop = limit.epochs is not None and epoch >= limit.epochs
    model.train()
    while not stop:
        if ctx.distributed:
            order = np.asarray(ddp.epoch_share(len(train), epoch, ctx, seed))
        else:
            order = rng.permutation(len(train))
        for b in range(steps_per_epoch):
            progress, over = ddp.agree_max(
                [limit.progress(step, steps_per_epoch), float(limit.past_deadline())], ctx
            )
            if progress >= 1.0:
                stop = True
                break
            if over:
                limit.capped = stop = True
                break
            for g in opt.param_groups:
                g["lr"] = lr_at(progress, lr)
            idx = order[b * share : (b + 1) * share]
            imgs, tgts = aug.batch(
                [train[i] for i in idx], [cache[i] if cache is not None else None for i in idx]
            )
            imgs = [x.to(dev) for x in imgs]
            tgts = [{k: v.to(dev) for k, v in t.items()} for t in tgts]
            losses = model(imgs, tgts)
            loss = sum(losses.values())
            # Every rank stops alike, or the others would wait for it in the next all-reduce.
            (bad,) = ddp.agree_max([0.0 if torch.isfinite(loss) else 1.0], ctx)
            if bad:
                mine = loss.item()
                where = (
                    f"loss is {mine}" if not torch.isfinite(loss) else
                    f"the loss is not finite on another of the {ctx.world_size} processes"
                )  # fmt: skip
                raise FloatingPointError(f"train_detector: {where} at step {step}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            step += 1
            seen += len(imgs)
            if step % log_every == 0 and ctx.is_main:
                # Rank 0's own share of the batch: a sample of the loss, as one process's is.
                history.append(
                    {
                        "step": step,
                        "t_s": round(now() - limit.t0, 1),
                        "loss": round(float(loss.item()), 4),
                        **{k: round(float(v.item()), 4) for k, v in losses.items()},
                    }
                )
                print(json.dumps(history[-1]), flush=True)
        else:
            epoch += 1
            if on_epoch is not None:
                done = {"epoch": epoch, "step": step, "seen": seen, "history": history}
                on_epoch({**done, "elapsed_s": now() - limit.t0}, opt)
            if limit.epochs is not None and epoch >= limit.epochs:
                stop = True
    seen = int(ddp.mean_over_processes(0.0, seen, ctx)[1])  # images over every process
    return {
        "steps": step, "epochs_completed": epoch, "images_seen": seen, "capped": limit.capped,
        "history": history,
    }  # fmt: skip


@torch.no_grad()
def _calibrate(model: TwoStageSignDetector, val: Sequence[BoxSample]) -> dict[str, Any]:
    """Fit the confidence on ``val``: a detection is right if it has the class of an unmatched
    ground-truth box with IoU >= 0.5 (greedy, most confident first, as in the metrics).
    Detections on ignore regions are left out, as the metrics leave them out."""
    dets, probs, right = [], [], []
    n_ignored = 0
    for i in range(0, len(val), 16):
        chunk = val[i : i + 16]
        outs = model.stage_outputs([as_input(load_rgb(s.image)) for s in chunk])
        for s, (boxes, score, cls, p) in zip(chunk, outs, strict=True):
            gt = gt_of(s)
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


def _start_from(model: nn.Module, checkpoint: Path, arch: str) -> dict[str, Any]:
    """Load ``checkpoint``'s weights into ``model`` (same arch and classes); what it was."""
    old, meta = load_detector_checkpoint(checkpoint)
    if meta["arch"] != arch:
        raise UserError(
            f"{checkpoint}: cannot resume: its arch is {meta['arch']!r}, the config's {arch!r}"
        )
    model.load_state_dict(old.state_dict())
    return {"checkpoint": str(checkpoint), "arch": meta["arch"], "seed": meta.get("seed")}


def _load_elastic(
    out: Path, model: nn.Module, ctx: DistContext, rng: np.random.Generator
) -> dict[str, Any] | None:
    """After a torchrun restart: load rank 0's ``last.pt`` into ``model`` and this rank's
    random state into ``rng``; what the stages need to go on, or None when no epoch had
    finished (the run starts over)."""
    state = ddp.load_last(out, unwrap_net=model, opt=None, sched=None)
    if state is None:
        return None
    x = state["extra"]
    if len(x["ranks"]) != ctx.world_size:
        raise UserError(
            f"{out / ddp.LAST_NAME}: written by a group of {len(x['ranks'])} processes, this one "
            f"has {ctx.world_size}: restart with {len(x['ranks'])} (each draws its own images)"
        )
    mine = x["ranks"][ctx.rank]
    set_rng_state(rng, mine["rng"])
    last = {
        **x, "epoch": state["epoch"], "history": state["history"],
        "optimizer": state["optimizer"], "seen": mine["seen"], "rng_state": mine["rng"],
    }  # fmt: skip
    if x["stage"] == "classifier":
        last["cls_start_rng"] = x["cls_start_rng"][ctx.rank]
    if ctx.is_main:
        note = {"elastic_resume": x["resumed_after"], "restart": ddp.restart_count()}
        print(json.dumps(note), flush=True)
    return last


class _ElasticSaver:
    """Under torchrun, rank 0 writes ``last.pt`` after every epoch of either stage and when the
    crop classifier begins, with every rank's random state; a single process writes none."""

    def __init__(
        self,
        out: Path,
        model: nn.Module,
        ctx: DistContext,
        rng: np.random.Generator,
        t0: float,
        cpu0: float,
        last: dict[str, Any] | None,
    ) -> None:
        self.out, self.model, self.ctx, self.rng = out, model, ctx, rng
        self.t0, self.cpu0, self.last = t0, cpu0, last

    def _save(self, epoch: int, opt: Any, history: list, seen: int, **extra: Any) -> None:
        # A collective: every rank hands rank 0 its state at the same step.
        ranks = ddp.gather({"rng": rng_state(self.rng), "seen": int(seen)}, self.ctx)
        if not self.ctx.is_main:
            return
        extra.update(
            ranks=ranks,
            train_elapsed_s=now() - self.t0,
            train_cpu_s=time.process_time() - self.cpu0,
        )
        ddp.save_last(self.out, epoch, self.model, opt, None, history, None, extra=extra)

    def box_epoch(self, budget_s: float | None) -> Callable[..., None] | None:
        if not self.ctx.distributed:
            return None

        def save(p: dict[str, Any], opt: torch.optim.Optimizer) -> None:
            if self.ctx.is_main:
                print(json.dumps({"box_epoch": p["epoch"], "step": p["step"]}), flush=True)
            self._save(
                p["epoch"], opt, p["history"], p["seen"], stage="boxes", step=p["step"],
                elapsed_s=p["elapsed_s"], box_budget_s=budget_s,
                resumed_after=f"box epoch {p['epoch']}",
            )  # fmt: skip

        return save

    def classifier_stage(
        self, box_stats: dict[str, Any], budget_s: float | None
    ) -> Callable[..., None] | None:
        """Write the stage boundary (unless resuming inside the stage) and return the
        classifier's per-epoch saver."""
        if not self.ctx.distributed:
            return None
        start = ddp.gather(rng_state(self.rng), self.ctx)  # before the crop set is cut
        common = {
            "stage": "classifier", "cls_start_rng": start, "cls_budget_s": budget_s,
            "box_stats": box_stats,
        }  # fmt: skip
        epoch, history = box_stats["epochs_completed"], box_stats["history"]
        if self.last is None or self.last["stage"] != "classifier":
            self._save(
                epoch, None, history, 0, step=0, elapsed_s=0.0,
                resumed_after="the box stage", **common,
            )  # fmt: skip

        def save(p: dict[str, Any], opt: torch.optim.Optimizer) -> None:
            self._save(
                epoch, opt, history, 0, step=p["step"], elapsed_s=p["elapsed_s"],
                resumed_after=f"classifier step {p['step']}", **common,
            )  # fmt: skip

        return save


def _budget_record(
    cfg: TrainDetectorConfig,
    box: dict[str, Any],
    classifier: dict[str, Any] | None,
    two_stage: bool,
    train_s: float,
) -> dict[str, Any]:
    """What the run was asked to train and what stopped it, for metrics.json; warns on stderr
    when the wall-clock cap (``max_train_s``) cut a stage short, since that model is then not
    the one its steps give on an idle machine."""
    capped = [
        name for name, st in (("boxes", box), ("classifier", classifier)) if st and st.get("capped")
    ]
    rec: dict[str, Any] = {
        "box_steps": cfg.box_steps,
        "classifier_steps": cfg.classifier_steps if two_stage else None,
        "epochs": cfg.epochs,
        "time_budget_s": cfg.time_budget_s,
        # Steps or epochs alone: the same seed gives the same model however busy the machine.
        "load_independent": cfg.time_budget_s is None and not capped,
        "max_train_s": cfg.max_train_s,
        "capped_stages": capped,
    }
    if capped:
        msg = (
            f"train_detector: WARNING: the wall-clock cap max_train_s={cfg.max_train_s} s "
            f"stopped the {' and '.join(capped)} stage(s) after {train_s:.0f} s, before their "
            f"budget (box stage at step {box['steps']} of {cfg.box_steps}"
            + (
                f", classifier at step {classifier['steps']} of {cfg.classifier_steps}"
                if classifier
                else ""
            )
            + "): this model is not the one the seed gives on an idle machine"
        )
        print(msg, file=sys.stderr, flush=True)
        rec["warning"] = msg
    return rec


def train_detector(
    data: str | Path | Sequence[str | Path],
    out_dir: str | Path,
    cfg: TrainDetectorConfig | None = None,
    *,
    resume_from: str | Path | None = None,
) -> dict[str, Any]:
    """Train on split ``train`` of ``data`` (one boxes dataset or several, mixed), evaluate on
    ``val`` and ``test``; write the run to ``out_dir``; returns the metrics dict.

    ``cfg`` holds every choice (default: ``TrainDetectorConfig()``). For ``fcos_cls`` the box
    stage trains ``box_steps`` steps and the crop classifier ``classifier_steps`` (with
    ``epochs``: at most that many epochs each; with ``time_budget_s``: the box stage within
    ``1 - classifier_fraction`` of it, the classifier the rest), then the confidence is
    calibrated on ``val``; all of it counts as training time. ``max_train_s`` only caps it:
    metrics.json's ``budget`` records the limits and any stage the cap cut short (with a
    warning on stderr). ``resume_from``: a checkpoint of the same arch whose weights
    training starts from (instead of random ones), with a fresh schedule over the new budget.
    Writes ``detector.pt`` (weights-only checkpoint), ``metrics.json``, ``config.yaml`` and
    ``confusion_{val,test}.png``. Images of another size than the model's are resized to it
    (:mod:`.samples`). ``data`` and ``resume_from`` may be s3:// or gs:// URLs.

    Under torchrun it is one process of a DDP group (learn.distributed, docs/scaling.md):
    ``cfg.batch_size`` is the global batch of both stages, and every rank but 0 returns {}
    once trained (rank 0 alone calibrates, evaluates and writes).
    """
    cfg = cfg or TrainDetectorConfig()
    # Under torchrun: one process of a DDP group (learn.distributed has the rules).
    with ddp.process_group(cfg.device) as ctx:
        return _train_detector(data, out_dir, cfg, ctx, resume_from)


def _train_detector(
    data: str | Path | Sequence[str | Path],
    out_dir: str | Path,
    cfg: TrainDetectorConfig,
    ctx: DistContext,
    resume_from: str | Path | None,
) -> dict[str, Any]:
    from edgedrive.runconfig import save_config
    from edgedrive.storage.files import shared_input_dataset, shared_input_file

    # URLs fetched into this machine's cache, once for all its processes.
    if isinstance(data, (str, Path)):
        data = shared_input_dataset(str(data))
    else:
        data = [shared_input_dataset(str(d)) for d in data]
    if resume_from is not None:
        resume_from = shared_input_file(str(resume_from))
    ddp.per_process_batch(cfg.batch_size, ctx)  # refused before any work when N does not divide
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)  # the same initial weights on every rank
    # One process: one stream for order and augmentation (the measured runs). Under torchrun
    # the order comes from DistributedSampler and each rank augments with its own stream.
    rng = np.random.default_rng([cfg.seed, ctx.rank] if ctx.distributed else cfg.seed)
    dev = ctx.device
    main = ctx.is_main  # rank 0 alone writes files
    classes, by_split = read_training_samples(data)
    train = by_split["train"]
    if not train:
        raise UserError(f"{data}: no samples with split 'train'")
    out = Path(out_dir)
    if main:
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out)

    model = build_detector(cfg.arch, len(classes))
    resumed = _start_from(model, Path(resume_from), cfg.arch) if resume_from else None
    model.to(dev)
    two_stage = isinstance(model, TwoStageSignDetector)
    boxer = box_stage(model)
    # channels_last: faster oneDNN convolutions, same numbers (docs/detector.md).
    boxer.to(memory_format=torch.channels_last)
    aug = Augment(
        classes, cfg.flip_prob, rng, photometric=cfg.photometric, one_class=two_stage,
        sign_reasons=cfg.box_sign_reasons,
    )  # fmt: skip
    t0, cpu0 = now(), time.process_time()
    # torchrun restarted the group (--max-restarts): every rank goes on from rank 0's last.pt.
    last = _load_elastic(out, model, ctx, rng) if ddp.resuming_after_restart(ctx) else None
    if last is not None:
        # Time spent before the restart counts against the budget and in train_s.
        t0 -= last["train_elapsed_s"]
        cpu0 -= last["train_cpu_s"]
    elastic = _ElasticSaver(out, model, ctx, rng, t0, cpu0, last)
    cache = [load_rgb(s.image) for s in train] if cfg.cache_images else None
    budget = cfg.time_budget_s
    # The safety cap counts from the start of training, time before a restart included.
    deadline = None if cfg.max_train_s is None else t0 + cfg.max_train_s
    box_share = (1.0 - cfg.classifier_fraction) if two_stage else 1.0
    if last is not None and last["stage"] == "classifier":
        stats = last["box_stats"]  # the box stage finished before the restart
    else:
        box_budget = None if budget is None else budget * box_share - (now() - t0)
        box_limit = Limit(cfg.epochs, box_budget, steps=cfg.box_steps, deadline=deadline)
        if last is not None:
            box_limit = Limit(
                cfg.epochs, last["box_budget_s"], box_limit.t0 - last["elapsed_s"],
                steps=cfg.box_steps, deadline=deadline,
            )  # fmt: skip
        stats = _fit_boxes(
            ddp.wrap_model(boxer, ctx, find_unused=True), train, cache, aug, dev, box_limit,
            batch_size=cfg.batch_size, lr=cfg.lr, weight_decay=cfg.weight_decay,
            log_every=cfg.log_every, ctx=ctx, seed=cfg.seed,
            resume=last, on_epoch=elastic.box_epoch(box_limit.budget_s),
        )  # fmt: skip
    extra: dict[str, Any] = {}
    if two_stage:
        assert isinstance(model, TwoStageSignDetector)
        cls_budget = None if budget is None else budget - (now() - t0)
        cls_limit = Limit(cfg.epochs, cls_budget, steps=cfg.classifier_steps, deadline=deadline)
        cls_resume = None
        if last is not None and last["stage"] == "classifier":
            set_rng_state(rng, last["cls_start_rng"])  # the crop set is cut again, alike
            cls_limit = Limit(
                cfg.epochs, last["cls_budget_s"], cls_limit.t0 - last["elapsed_s"],
                steps=cfg.classifier_steps, deadline=deadline,
            )  # fmt: skip
            if last["optimizer"] is not None:  # None: written when the stage began
                cls_resume = {k: last[k] for k in ("step", "optimizer", "rng_state")}
        bf16 = classifier_bf16_default(dev) if cfg.classifier_bf16 is None else cfg.classifier_bf16
        on_cls_epoch = elastic.classifier_stage(stats, cls_limit.budget_s)
        extra["classifier"] = fit_classifier(
            model.classifier, train, by_split["val"], cache, classes, rng, dev, cls_limit,
            ClassifierRecipe(photometric=cfg.photometric, flip_prob=cfg.flip_prob, bf16=bf16),
            ctx=ctx, resume=cls_resume, on_epoch=on_cls_epoch,
        )  # fmt: skip
        if not main:
            return {}  # calibration, the checkpoint and the metrics are rank 0's
        model.eval()
        if by_split["val"]:
            extra["calibration"] = _calibrate(model, by_split["val"])
        else:
            extra["calibration"] = {"fitted": False, "reason": "no val split"}
        print(json.dumps(extra), flush=True)
    if not main:
        return {}
    train_s = now() - t0
    budget_record = _budget_record(cfg, stats, extra.get("classifier"), two_stage, train_s)
    # CPU seconds used: on a shared machine, wall time alone does not say how fast it trains.
    train_cpu_s = time.process_time() - cpu0

    save_detector_checkpoint(
        out / CHECKPOINT_NAME, model, checkpoint_meta(model, cfg.arch, classes, cfg.seed)
    )
    metrics: dict[str, Any] = {
        "arch": cfg.arch,
        "train_s": round(train_s, 1),
        "train_cpu_s": round(train_cpu_s, 1),
        "steps": stats["steps"],
        "epochs_completed": stats["epochs_completed"],
        "images_seen": stats["images_seen"],
        "train_images_per_s": round(stats["images_seen"] / max(train_s, 1e-9), 2),
        "threads": torch.get_num_threads(),
        "device": str(dev),
        "processes": ctx.world_size,
        "backend": ctx.backend,
        "n_train": len(train),
        "n_val": len(by_split["val"]),
        "box_sign_reasons": list(cfg.box_sign_reasons) if two_stage else [],
        "budget": budget_record,
        **({"resumed_from": resumed} if resumed else {}),
        "restarts": ddp.restart_count(),
        **({"elastic_resume": last["resumed_after"]} if last is not None else {}),
        **extra,
        "history": stats["history"],
    }
    model.eval()
    for split in ("val", "test"):
        if by_split[split]:
            counts: dict[str, int] = {}
            preds = predict_torch(model, by_split[split], counts=counts)
            metrics[split] = evaluate_split(
                preds, by_split[split], classes, cfg.conf, png=out / f"confusion_{split}.png"
            )
            metrics[split]["dropped_background_label"] = counts.get("background_label", 0)
    (out / METRICS_NAME).write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    # The run is complete: its resumable state has served (detector.pt is what --resume reads).
    (out / ddp.LAST_NAME).unlink(missing_ok=True)
    return metrics
