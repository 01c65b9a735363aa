"""The main job, ``edgedrive demo``: the OriginBot line follower's claim tested end to end.

1. record simulator bags under the training conditions (the wandering expert, labels from ground
   truth);
2. build the line dataset from the bags (sessions split, never frames);
3. train the fast default model;
4. export ONNX (opset 11, the OriginBot write-up's) and the INT8 model, through the accuracy gate;
5. drive the built-in test track in closed loop under conditions the model never saw;
6. compare the INT8 CNN with the threshold baseline (tuned once on nominal light),
and write ``report.md`` with the plots and ``results.json`` (the ``edgedrive eval`` schema).
"""

from __future__ import annotations

import json
import os
import platform
from dataclasses import asdict, dataclass
from pathlib import Path

from edgedrive.episodes import Placement
from edgedrive.outputs import relocated, replaced_output
from edgedrive.parallel import process_pool
from edgedrive.pipelines.steps import StepTimer

TRAIN_WORLDS = ("oval", "figure8", "test_track")
TRAIN_CONDITIONS = ("nominal", "warm", "cool", "textured", "noisy")
HELD_OUT_CONDITIONS = ("dim", "bright", "shadows", "spotlight")
EVAL_WORLD = "test_track"
VAL_SESSIONS = ("oval_cool", "figure8_textured", "test_track_noisy")


@dataclass(frozen=True)
class DemoPlan:
    """How much of everything; ``quick`` is the small version the end-to-end test runs."""

    record_seconds: float = 24.0
    every: int = 2
    epochs: int = 15
    laps: int = 10
    eval_conditions: tuple[str, ...] = HELD_OUT_CONDITIONS
    train_worlds: tuple[str, ...] = TRAIN_WORLDS
    train_conditions: tuple[str, ...] = TRAIN_CONDITIONS
    eval_world: str = EVAL_WORLD
    model: str = "fast"
    # "originbot": the OriginBot write-up's ColorJitter(0.3, 0.3, 0.3, 0.3); line.train.JITTERS
    augment: str = "wide"
    # The write-up's MSE is pulled by the few ambiguous frames where the line leaves the image at
    # its edge; smooth L1 is quadratic only within 4.8 px (docs/models.md). "mse" is the write-up's.
    loss: str = "smooth_l1"
    # A smoke run checks that every stage runs; its data are too small for its figures to test
    # the claim, and its report says so at the top.
    smoke: bool = False


QUICK = DemoPlan(
    smoke=True,
    record_seconds=4.0,
    every=2,
    epochs=2,
    laps=1,
    eval_conditions=("dim",),
    train_worlds=("oval",),
    train_conditions=("nominal", "warm"),
    eval_world="oval",
)


def _record_one(kw: dict) -> dict:
    from edgedrive.sim.record import RecordConfig, record_sim

    summary, facts = record_sim(kw.pop("out"), RecordConfig(**kw), progress=False)
    return {
        **facts,
        "dropped": summary.dropped,
        "messages": summary.messages,
        "bag": str(summary.path),
    }


def _stamp_metadata(path: Path, train_conditions: tuple[str, ...], dataset: Path) -> None:
    import onnx

    from edgedrive.eval.line_eval import TRAIN_CONDITIONS_KEY

    proto = onnx.load(str(path))
    props = {p.key: p.value for p in proto.metadata_props}
    props[TRAIN_CONDITIONS_KEY] = ",".join(train_conditions)
    props["edgedrive.dataset"] = str(dataset)
    onnx.helper.set_model_props(proto, props)
    onnx.save(proto, str(path))


def run_demo(out: str | Path, plan: DemoPlan = DemoPlan(), jobs: int = 2, seed: int = 0) -> dict:
    """Run the whole pipeline into ``out``; returns the summary written to results.json.

    The run writes into a hidden temporary sibling of ``out`` and replaces ``out`` only when it
    has finished (:func:`edgedrive.outputs.replaced_output`): a failed or killed run leaves the
    previous demo in place. ``out`` is refused before anything runs when it holds anything
    that an earlier demo did not write, or is the home folder or a repository root.
    """
    final = Path(out)
    with replaced_output(final, "edgedrive demo", overwrite=True, relocate=True) as work:
        summary = _run_demo(work, final, plan, jobs, seed)
    return relocated(summary, work, final)


def _run_demo(out: Path, final: Path, plan: DemoPlan, jobs: int, seed: int) -> dict:
    """The pipeline, writing into ``out`` (the temporary folder); ``final`` is where its
    results will be, for the paths the run records."""
    from edgedrive.data.build import BuildOptions, build_from_bags
    from edgedrive.eval.line_eval import THRESHOLD, evaluate
    from edgedrive.learn.configs import TrainLineConfig
    from edgedrive.learn.export_steps import export_line_model
    from edgedrive.learn.latency import format_latency_table
    from edgedrive.learn.runtime import configure_threads

    configure_threads()  # before the training step imports torch
    from edgedrive.learn.line.train import train_line

    timer = StepTimer()
    timings = timer.seconds

    # 1. Record.
    with timer.step(
        "record_s",
        f"[1/6] recording {len(plan.train_worlds) * len(plan.train_conditions)} sessions "
        f"of {plan.record_seconds:.0f} s (training conditions: {', '.join(plan.train_conditions)})",
    ):
        kws = []
        for i, w in enumerate(plan.train_worlds):
            for j, c in enumerate(plan.train_conditions):
                kws.append(
                    dict(
                        # A world file's stem: a path as w would put the bag beside the file.
                        out=out / "bags" / f"{Path(w).stem}_{c}",
                        world=w,
                        driver="wander",
                        duration_s=plan.record_seconds,
                        condition=c,
                        seed=seed + 100 * i + j,
                    )
                )
        with process_pool(jobs) as pool:
            recordings = list(pool.map(_record_one, kws))
        dropped = sum(r["dropped"] for r in recordings)
    print(
        f"      {sum(sum(r['messages'].values()) for r in recordings)} messages, {dropped} dropped "
        f"({timings['record_s']:.0f} s)",
        flush=True,
    )

    # 2. Dataset.
    with timer.step("dataset_s"):
        bags = [Path(r["bag"]) for r in recordings]
        names = {b.name for b in bags}
        val = {s: "val" for s in VAL_SESSIONS if s in names} or {bags[-1].name: "val"}
        report = build_from_bags(
            bags,
            out / "dataset",
            options=BuildOptions(every=plan.every, split_overrides=val, val_fraction=0.0),
            task="line",
        )
    print(
        f"[2/6] dataset: {report.imported} samples, {report.num_skipped} skipped "
        f"({dict(report.skipped)}), val sessions {sorted(val)} ({timings['dataset_s']:.0f} s)",
        flush=True,
    )

    # 3. Train.
    with timer.step("train_s", f"[3/6] training the {plan.model!r} model for {plan.epochs} epochs"):
        train_cfg = TrainLineConfig(
            model=plan.model,
            epochs=plan.epochs,
            seed=seed,
            hflip=True,
            lr_schedule="cosine",
            augment=plan.augment,
            loss=plan.loss,
        )
        metrics = train_line(out / "dataset", out / "model", train_cfg, progress=True)

    # 4. Export and INT8.
    with timer.step("export_s"):
        exported = export_line_model(
            out / "model" / "model.pt",
            out / "model" / "model.onnx",
            data=out / "dataset",
            int8=True,
        )
        fp32, int8, int8_report = exported.fp32, exported.int8, exported.int8_report
        if exported.int8_rejected:
            print(f"      {exported.int8_rejected}", flush=True)
        for p in (fp32, int8):
            if p is not None:
                _stamp_metadata(p, plan.train_conditions, final / "dataset")
        latency = exported.latency
    print(
        f"[4/6] exported {fp32.name} (opset 11)"
        + (f" and {int8.name}" if int8 else " (INT8 REJECTED)")
        + f"; INT8 drift mean {int8_report.mean_px:.2f} px, P95 {int8_report.p95_px:.2f} px",
        flush=True,
    )

    # 5-6. Closed loop: the INT8 CNN (or FP32 if INT8 was rejected) against the threshold baseline.
    cnn = int8 or fp32
    with timer.step(
        "eval_s",
        f"[5/6] closed loop on {plan.eval_world}, {plan.laps} laps under held-out "
        f"{', '.join(plan.eval_conditions)}: {cnn.name} vs the threshold baseline",
    ):
        results = evaluate(
            [plan.eval_world],
            [str(cnn), THRESHOLD],
            list(plan.eval_conditions),
            ["pursuit"],
            out / "eval",
            laps=plan.laps,
            seed=seed,
            placement=Placement(jobs=jobs),
        )
    timer.total()

    summary = {
        "runs": [r.to_dict() for r in results],
        "offline": {
            "val_mean_px": metrics["best"]["val_px_mean"],
            "val_p95_px": metrics["best"]["val_px_p95"],
            "val_x_p95_px": metrics["best"]["val_x_px_p95"],
            "best_epoch": metrics["best_epoch"],
            "train_images_per_s": metrics["best"]["train_images_per_s"],
            "loss": metrics["loss"],
            "metrics_file": "model/metrics.json",
        },
        "int8": int8_report.to_dict(),
        "latency_ms": latency,
        "dataset": {
            "samples": report.imported,
            "skipped": dict(report.skipped),
            "excluded": dict(report.excluded),
            "val_sessions": sorted(val),
        },
        "recordings": recordings,
        "timings_s": timings,
        "plan": asdict(plan),
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count()},
    }
    (out / "results.json").write_text(json.dumps(summary, indent=2, default=str))
    write_report(out, summary, metrics, format_latency_table(latency))
    print(
        f"[6/6] report: {final / 'report.md'}; the whole demo took {timings['total_s']:.0f} s"
        + (" (a smoke run: its figures do not test the claim)" if plan.smoke else ""),
        flush=True,
    )
    return summary


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def write_report(out: Path, s: dict, metrics: dict, latency_md: str) -> Path:
    """report.md: the claim, the closed-loop table, offline accuracy, INT8 and timings."""
    rows = []
    for r in s["runs"]:
        lap = f"{r['mean_lap_time_s']:.1f}" if r["mean_lap_time_s"] else "-"
        rows.append(
            f"| {r['condition']} | {r['model']} | {'yes' if r['held_out'] else 'no' if r['held_out'] is False else '?'} "
            f"| {r['laps_completed']}/{r['laps_attempted']} | {_pct(r['mean_cross_track_error_m'])} "
            f"| {_pct(r['max_cross_track_error_m'])} | {lap} | {r['off_track_events']} | {r['stop_events']} "
            f"| {r['perception_fps']:.0f} |"
        )
    i8 = s["int8"]
    t = s["timings_s"]
    off = s["offline"]
    gifs = sorted(p.name for p in (out / "eval").glob("camera_*.gif"))
    plan = s["plan"]
    smoke = (
        f"""> **Smoke run (`edgedrive demo --quick`)**: every stage ran, on {plan["record_seconds"]:g} s
> recordings, {plan["epochs"]} epochs and {plan["laps"]} lap(s) a run. That checks the pipeline, not
> the claim: the model is barely trained, so its figures below (and "NOT met") say nothing
> about it. `edgedrive demo` without `--quick` is the measured run.

"""
        if plan.get("smoke")
        else ""
    )
    text = f"""# edgedrive demo: does a CNN follow the line where a tuned threshold fails?

{smoke}The OriginBot write-up claims that a CNN that regresses the line's position follows the
line under lighting
changes that break a threshold. Here both drive the same track in closed loop, in the simulator,
under lighting conditions the CNN never saw in training ({", ".join(s["plan"]["eval_conditions"])}).
The baseline's threshold was tuned once on nominal light, as a user would. Both use the same
controller (`pursuit`). A lap fails beyond 0.15 m from the line or after 5 s without progress.

## Closed loop on `{s["plan"]["eval_world"]}`

| condition | model | held out | laps | mean cte (cm) | max cte (cm) | lap time (s) | off-track | stops | perception fps |
|---|---|---|---|---|---|---|---|---|---|
{chr(10).join(rows)}

![trajectories](eval/trajectories.png)

Camera view (red cross: prediction, green circle: ground truth):
{chr(10).join(f"![{g}](eval/{g})" for g in gifs)}

## Offline accuracy (validation sessions {", ".join(s["dataset"]["val_sessions"])})

Line point error in 960-px frame pixels at the best epoch ({off["best_epoch"]}): mean
{off["val_mean_px"]:.1f} px, P95 {off["val_p95_px"]:.1f} px (x alone: P95 {off["val_x_p95_px"]:.1f} px);
the target is P95 <= 19.2 px, 2% of the frame width: {"met" if off["val_p95_px"] <= 19.2 else "NOT met"}.
Trained with the {off.get("loss", "mse")} loss at {off["train_images_per_s"]:.0f} images/s.

![loss](model/loss.png)

## INT8

{"Accepted" if i8["passed"] else "REJECTED"}: FP32-to-INT8 drift over {i8["n_gate"]} validation images,
mean {i8["mean_px"]:.2f} px (gate 2), P95 {i8["p95_px"]:.2f} px (gate 5); calibrated on
{i8["n_calibration"]} training images.

ONNX Runtime latency, median per frame (inference only):

{latency_md}

## Data

{s["dataset"]["samples"]} samples from {len(s["recordings"])} recorded sessions; skipped: {s["dataset"]["skipped"]};
excluded: {s["dataset"]["excluded"]}. Training conditions: {", ".join(s["plan"]["train_conditions"])}.

## Time

record {t["record_s"]:.0f} s, dataset {t["dataset_s"]:.0f} s, train {t["train_s"]:.0f} s, export and INT8
{t["export_s"]:.0f} s, closed loop {t["eval_s"]:.0f} s: **{t["total_s"]:.0f} s in all** on
{s["machine"]["cpu_count"]} CPU cores.
"""
    p = out / "report.md"
    p.write_text(text)
    return p
