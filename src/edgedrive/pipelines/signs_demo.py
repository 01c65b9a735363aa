"""``edgedrive demo signs``: the TurtleBot 4 sign course end to end in the simulator.

1. build the sign-detection data from simulator scenes (:mod:`edgedrive.sim.sign_data`):
   train/val scenes under training conditions, test scenes under held-out conditions; export it
   to YOLO format too;
2. train the detector (:func:`edgedrive.learn.signs.train.train_detector`) for a fixed
   number of steps (``TrainDetectorConfig``'s defaults, about 15 minutes on 2 idle cores;
   ``quick``: :data:`QUICK_STEPS`, under a minute), so that a seed gives the same model however
   busy the machine is, and export it to ONNX;
3. evaluate the ONNX model through the robot-side runtime on the held-out test split (mAP50,
   mAP50-95, per-class precision/recall at the sign controller's confidence
   :data:`~edgedrive.signs.CONTROLLER_CONFIDENCE`, confusion matrix);
4. drive the closed-loop scenarios and the sign course (:mod:`edgedrive.eval.sign_scenarios`)
   with the trained ONNX detector, and with the oracle for reference;

and write ``report.md`` (tables and pictures) and ``results.json``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.outputs import relocated, replaced_output
from edgedrive.pipelines.steps import StepTimer
from edgedrive.signs import CONTROLLER_CONFIDENCE

#: ``quick``'s training, in steps (box stage, crop classifier): about 30 s on 2 idle cores.
QUICK_STEPS = (100, 200)
#: Wall-clock safety caps on the training (s), about 8x what it takes on 2 idle cores of an
#: AMD EPYC (a shared 2-core machine at load 7 trains about 4x slower): reaching one warns
#: and is recorded in the report, it is not the budget.
QUICK_MAX_TRAIN_S = 480.0
FULL_MAX_TRAIN_S = 7200.0
DETECT_EVERY = 3  # the detector runs at 10 Hz on the 30 Hz camera (the write-up's YOLO: ~2-5 Hz)


class _TimedDetector:
    """Wraps a detector and keeps its per-frame latency (ms)."""

    def __init__(self, inner):
        self.inner = inner
        self.ms: list[float] = []

    def detect(self, bgr):
        t = time.perf_counter()
        out = self.inner.detect(bgr)
        self.ms.append(1000 * (time.perf_counter() - t))
        return out


def _scenarios(quick: bool):
    from edgedrive.eval import sign_scenarios as ss

    if quick:
        return [
            ss.sign_scenario("left_turn"),
            ss.sign_scenario("stop"),
            ss.obstacle_scenario(),
            ss.course_scenario(),
        ]
    return ss.all_scenarios()


def run_signs_demo(
    out: str | Path,
    quick: bool = False,
    jobs: int = 2,
    seed: int = 0,
    *,
    model: str | Path | None = None,
    data: str | Path | None = None,
) -> dict[str, Any]:
    """Run the sign-course pipeline into ``out``; returns the summary written to results.json.

    ``model`` and ``data`` (an ONNX detector, edgedrive's or an Ultralytics export, and a sign
    dataset, e.g. the one it was trained on) skip
    steps 1-2 and reuse them, e.g. to re-drive the scenarios after a long training run; they
    must lie outside ``out``, which is replaced. The run writes into a hidden temporary sibling
    of ``out`` and replaces ``out`` only when it has finished
    (:func:`edgedrive.outputs.replaced_output`); ``out`` is refused before anything runs when
    it holds anything that an earlier signs demo did not write.
    """
    final = Path(out)
    sources = [p for p in (model, data) if p is not None]
    with replaced_output(
        final, "edgedrive demo signs", sources=sources, overwrite=True, relocate=True
    ) as work:
        summary = _run_signs_demo(work, final, quick, jobs, seed, model, data)
    return relocated(summary, work, final)


def _run_signs_demo(
    out: Path,
    final: Path,
    quick: bool,
    jobs: int,
    seed: int,
    model: str | Path | None,
    data: str | Path | None,
) -> dict[str, Any]:
    """The pipeline, writing into ``out`` (the temporary folder); ``final`` is where its
    results will be."""
    from edgedrive.eval import sign_scenarios as ss
    from edgedrive.learn.configs import TrainDetectorConfig
    from edgedrive.learn.runtime import configure_threads
    from edgedrive.sim.sign_data import SignDataConfig, build_sign_dataset

    configure_threads()  # before the training step imports torch
    from edgedrive.learn.export_steps import export_sign_model
    from edgedrive.learn.signs.evaluate import evaluate_onnx
    from edgedrive.learn.signs.train import train_detector
    from edgedrive.perception.yolo_onnx import open_sign_detector

    timer = StepTimer()
    timings = timer.seconds
    cfg = SignDataConfig.quick() if quick else SignDataConfig()
    metrics: dict[str, Any] = {}

    if model is None:
        n_ep = cfg.train_episodes + cfg.val_episodes + cfg.test_episodes
        with timer.step(
            "data_s",
            f"[1/4] rendering {n_ep} sign scenes x {cfg.frames_per_episode} frames "
            f"(train/val: {', '.join(cfg.train_conditions)}; test: "
            f"{', '.join(cfg.test_conditions)})",
        ):
            data_dir = out / "data"
            stats = build_sign_dataset(data_dir, cfg, seed=seed, jobs=jobs, yolo_dir=out / "yolo")
        skipped = {k: v for k, v in stats["counts"].items() if k.startswith("frame_dropped_")}
        print(
            f"      {stats['samples']} samples, {stats['counts'].get('boxes', 0)} boxes; frames "
            f"dropped {skipped}; poses in collision "
            f"{stats['counts'].get('pose_in_collision', 0)} ({timings['data_s']:.0f} s)",
            flush=True,
        )

        # Quick: its own steps; the full demo: TrainDetectorConfig's defaults.
        given = dict(zip(("box_steps", "classifier_steps"), QUICK_STEPS, strict=True))
        train_cfg = TrainDetectorConfig(
            **(given if quick else {}),
            max_train_s=QUICK_MAX_TRAIN_S if quick else FULL_MAX_TRAIN_S,
            seed=seed,
            threads=max(jobs, 1),
            log_every=10 if quick else 50,
        )
        with timer.step(
            "train_s",
            f"[2/4] training the detector: {train_cfg.box_steps} box steps, "
            f"{train_cfg.classifier_steps} classifier steps (cap {train_cfg.max_train_s:.0f} s)",
        ):
            metrics = train_detector(data_dir, out / "train", train_cfg)
            onnx_path = export_sign_model(
                out / "train" / "detector.pt", out / "detector.onnx", data=data_dir, latency_runs=0
            ).fp32
        print(
            f"      {metrics['steps']} box steps, {metrics['images_seen']} images "
            f"({metrics['train_images_per_s']} images/s), "
            f"{(metrics.get('classifier') or {}).get('steps', 0)} classifier steps; exported "
            f"{onnx_path.name} ({timings['train_s']:.0f} s)",
            flush=True,
        )
    else:
        if data is None:
            raise ValueError("run_signs_demo: give data (the dataset directory) with model")
        data_dir, onnx_path = Path(data), Path(model)
        stats_p = data_dir / "sign_data_stats.json"
        stats = json.loads(stats_p.read_text()) if stats_p.is_file() else {}
        # A model from an earlier demo run has its training metrics beside it.
        metrics_p = onnx_path.parent / "train" / "metrics.json"
        if metrics_p.is_file():
            metrics = json.loads(metrics_p.read_text())
        print(f"[1-2/4] reusing {onnx_path} and {data_dir}", flush=True)

    with timer.step("evaluate_s"):
        test = evaluate_onnx(
            onnx_path,
            data_dir,
            split="test",
            conf=CONTROLLER_CONFIDENCE,
            threads=1,
            png=out / "confusion_test.png",
        )
    recalls = {k: v["recall"] for k, v in test["per_class"].items()}
    print(
        f"[3/4] held-out test ({test['n_images']} images): mAP50 {test['map50']}, mAP50-95 "
        f"{test['map50_95']}, lowest class recall {test.get('min_class_recall')} "
        f"({timings['evaluate_s']:.0f} s)",
        flush=True,
    )

    scenarios = _scenarios(quick)
    with timer.step(
        "scenarios_s",
        f"[4/4] driving {len(scenarios)} scenarios with the ONNX detector and with the oracle",
    ):
        # A given model may be an Ultralytics export; the demo's own opens as OnnxSignDetector.
        det = _TimedDetector(open_sign_detector(onnx_path, conf=CONTROLLER_CONFIDENCE, threads=1))
        onnx_results = [
            ss.run_scenario(sc, det, detect_every=DETECT_EVERY, seed=seed) for sc in scenarios
        ]
        oracle_results = [ss.run_scenario(sc, None, seed=seed) for sc in scenarios]
    for r, o in zip(onnx_results, oracle_results, strict=True):
        print(
            f"      {r.name:18s} onnx {'PASS' if r.passed else 'FAIL'}  oracle "
            f"{'PASS' if o.passed else 'FAIL'}  (signs {r.actions_correct} right, "
            f"{r.actions_wrong} wrong, {r.actions_missed} missed; collisions {r.collisions})",
            flush=True,
        )
    pictures = _pictures(out, scenarios, onnx_results, oracle_results)
    timer.total()

    summary: dict[str, Any] = {
        "quick": quick,
        "summary": {
            "onnx": ss.summarize(onnx_results),
            "oracle": ss.summarize(oracle_results),
        },
        "detection_test": test,
        "detection_targets": {
            "map50": 0.95,
            "min_class_recall": 0.95,
            "map50_met": bool(test["map50"] is not None and test["map50"] >= 0.95),
            "recall_met": bool(
                all(v is not None and v >= 0.95 for v in recalls.values()) and recalls
            ),
        },
        "training": {k: v for k, v in metrics.items() if k not in ("history", "val", "test")},
        "training_val": metrics.get("val"),
        "data": stats,
        "scenarios": {
            "onnx": [r.to_dict() for r in onnx_results],
            "oracle": [r.to_dict() for r in oracle_results],
        },
        "detector_latency_ms": {
            "mean": round(float(np.mean(det.ms)), 2) if det.ms else None,
            "p95": round(float(np.percentile(det.ms, 95)), 2) if det.ms else None,
            "frames": len(det.ms),
            "threads": 1,
        },
        "detect_every": DETECT_EVERY,
        "pictures": pictures,
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
        "machine": {"python": platform.python_version(), "cpu_count": os.cpu_count()},
    }
    (out / "results.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    write_signs_report(out, summary)
    print(
        f"      report: {final / 'report.md'}; the whole demo took {timings['total_s']:.0f} s",
        flush=True,
    )
    return summary


def _pictures(out: Path, scenarios, onnx_results, oracle_results) -> dict[str, str]:
    import cv2

    from edgedrive.media import contact_sheet, write_png
    from edgedrive.sim.topdown import draw_topdown

    pics: dict[str, str] = {}
    # A strip on top keeps the class names of boxes at the top edge clear of the captions.
    snaps = [
        (f"{r.name} (ONNX)", cv2.copyMakeBorder(r.snapshot, 18, 0, 0, 0, cv2.BORDER_CONSTANT))
        for r in onnx_results
        if r.snapshot is not None
    ]
    if snaps:
        write_png(out / "detections.png", contact_sheet(snaps[:6], columns=2, width=450))
        pics["detections"] = "detections.png"
    for sc, r, o in zip(scenarios, onnx_results, oracle_results, strict=True):
        if sc.name != "sign_course":
            continue
        tracks = [
            ("oracle detector", np.column_stack([o.trace["x"], o.trace["y"]]), (0, 160, 0)),
            ("ONNX detector", np.column_stack([r.trace["x"], r.trace["y"]]), (0, 0, 230)),
        ]
        from edgedrive.sim.objects import WorldObjects

        posts = [(np.array([s.x, s.y]), (200, 0, 0)) for s in WorldObjects(sc.world).signs]
        cps = [(np.array(c), (0, 140, 255)) for c in sc.checkpoints]
        img = draw_topdown(
            sc.world, tracks, px_per_m=90.0, title="sign course (blue: signs, orange: checkpoints)",
            markers=posts + cps,
        )  # fmt: skip
        write_png(out / "course.png", img)
        pics["course"] = "course.png"
    if (out / "confusion_test.png").is_file():
        pics["confusion"] = "confusion_test.png"
    return pics


def _f(x: float | None, nd: int = 3) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _height_range(lo: float, hi: float | None) -> str:
    return f">= {lo:.0f}" if hi is None else f"{lo:.0f}-{hi:.0f}"


def _budget_line(tr: dict[str, Any]) -> str:
    """The training budget in words, and loudly when the wall-clock cap cut it short."""
    b = tr.get("budget") or {}
    cls = (tr.get("classifier") or {}).get("steps")
    text = f"{tr.get('steps', '-')} box steps" + (f", {cls} classifier steps" if cls else "")
    if b.get("box_steps") is not None:
        text += f" of a budget of {b['box_steps']} / {b.get('classifier_steps') or '-'} steps"
    if b.get("time_budget_s") is not None:
        text += f", time budget {b['time_budget_s']:.0f} s (the model depends on the load)"
    if b.get("capped_stages"):
        text += (
            f", **STOPPED BY THE WALL-CLOCK CAP ({b['max_train_s']:.0f} s) in the "
            f"{' and '.join(b['capped_stages'])} stage: not the seed's model**"
        )
    return text


def write_signs_report(out: Path, s: dict[str, Any]) -> Path:
    """report.md: detection on held-out scenes, the closed-loop scenarios, pictures, timings."""
    test = s["detection_test"]
    tgt = s["detection_targets"]
    cls_rows = [
        f"| {name} | {v['n_gt']} | {_f(v['ap50'])} | {_f(v['ap50_95'])} | {_f(v['precision'])} "
        f"| {_f(v['recall'])} |"
        for name, v in test["per_class"].items()
    ]
    height_rows = [
        f"| {_height_range(r['min_px'], r['max_px'])} | {r['boxes']} | {_f(r['recall'])} |"
        for r in test.get("recall_by_height", [])
    ]
    sc_rows = []
    for r, o in zip(s["scenarios"]["onnx"], s["scenarios"]["oracle"], strict=True):
        bad = "; ".join(f"{c['name']}: {c['measured']}" for c in r["checks"] if not c["ok"])
        sc_rows.append(
            f"| {r['name']} | {'PASS' if r['passed'] else 'FAIL'} | "
            f"{'PASS' if o['passed'] else 'FAIL'} | {r['checkpoints_passed']}/"
            f"{r['checkpoints_total']} | {r['collisions']} | {_f(r['min_clearance_m'], 2)} | "
            f"{r['actions_correct']} / {r['actions_wrong']} / {r['actions_missed']} | "
            f"{r['time_s']:.0f} | {bad or '-'} |"
        )
    course = next((r for r in s["scenarios"]["onnx"] if r["name"] == "sign_course"), None)
    ev = ""
    if course:
        ev = "\n".join(
            f"| {e['time']:.1f} | {e['sign']} | {e['detail']} |" for e in course["events"]
        )
    so, sr = s["summary"]["onnx"], s["summary"]["oracle"]
    d = s.get("data") or {}
    t = s["timings_s"]
    tr = s.get("training") or {}
    pics = s["pictures"]
    lat = s["detector_latency_ms"]
    arch = tr.get("arch", "-")
    cal = tr.get("calibration") or {}
    if arch == "fcos_cls":
        how = (
            "`fcos_cls`: a one-class FCOS proposes sign boxes and a crop classifier names them "
            f"(crop accuracy on val {_f((tr.get('classifier') or {}).get('val_crop_accuracy'))}); "
        )
        how += (
            f"the confidence is calibrated on {cal['detections']} validation detections "
            f"(a {cal['a']}, b {cal['b']}, k {cal['k']}), so a confidence of "
            f"{CONTROLLER_CONFIDENCE} estimates a {CONTROLLER_CONFIDENCE:.0%} chance that the "
            "detection is right."
            if cal.get("fitted")
            else f"the confidence is NOT calibrated ({cal.get('reason', 'no calibration')})."
        )
    else:
        how = f"`{arch}` (docs/detector.md)."
    quick = " (quick)" if s["quick"] else ""
    text = f"""# edgedrive demo signs: the TurtleBot 4 sign course in the simulator{quick}

The TurtleBot 4 sign course: a TurtleBot 4 detects ten road signs with a camera (300x150 px),
acts on them (bump: slow; turns of 90 and 180 deg; speed signs 0.1/0.2/0.35 m/s; stop;
straight) and stops for obstacles seen by its lidar (+-45 deg, 0.4 m). Here the detector is
trained on simulator scenes and evaluated on **held-out scenes under held-out lighting** ({", ".join(d.get("conditions", {}).get("test", []))}),
then drives the scenarios and the sign course in closed loop.

## Detection on the held-out test split

Detector: {how}

{test["n_images"]} images; conf {test["conf"]}. **mAP50 {_f(test["map50"])}** (target 0.95:
{"met" if tgt["map50_met"] else "NOT met"}), mAP50-95 {_f(test["map50_95"])}, lowest class recall
{_f(test.get("min_class_recall"))} (target 0.95 for every class: {"met" if tgt["recall_met"] else "NOT met"}).
Labels are the signs at least {_f((d.get("config") or {}).get("min_height_px"), 0)} px tall (the box rule, docs/signs.md);
{test.get("ignored_predictions", 0)} detections of smaller or mostly hidden signs fell on their
ignore regions and count neither as hits nor as false alarms.

| class | boxes | AP50 | AP50-95 | precision | recall |
|---|---|---|---|---|---|
{chr(10).join(cls_rows)}

Recall by box height (a sign 0.10 m tall is 19 px at 1 m and 45 px at 0.42 m, where the
controller acts):

| box height (px) | boxes | recall |
|---|---|---|
{chr(10).join(height_rows)}

{"![confusion matrix](" + pics["confusion"] + ")" if "confusion" in pics else ""}

## Closed loop

The robot drives straight and reacts to signs (the write-up's behaviour, `signs_camera.yaml`
profile), the write-up's collision profile stops it for obstacles; the ONNX detector runs on every
{s["detect_every"]}rd camera frame ({lat["mean"]} ms mean, {lat["p95"]} ms P95 per frame, 1 thread). The
oracle turns the simulator's sign labels into detections: the same scenarios with a perfect
detector. Sign actions: right / wrong / missed.

| scenario | ONNX | oracle | checkpoints | collisions | min clearance (m) | sign actions | time (s) | failed checks (ONNX) |
|---|---|---|---|---|---|---|---|---|
{chr(10).join(sc_rows)}

ONNX: {so["passed"]}/{so["scenarios"]} scenarios passed, courses completed {so["courses_completed"]},
collisions {so["collisions"]}, sign actions {so["actions_correct"]} right, {so["actions_wrong"]} wrong,
{so["actions_missed"]} missed. Oracle: {sr["passed"]}/{sr["scenarios"]} passed, {sr["actions_wrong"]} wrong,
{sr["actions_missed"]} missed.

{"![course](" + pics["course"] + ")" if "course" in pics else ""}

Sign events on the course (ONNX detector):

| t (s) | sign | action |
|---|---|---|
{ev}

{"Camera frames with the ONNX detections:" if "detections" in pics else ""}

{"![detections](" + pics["detections"] + ")" if "detections" in pics else ""}

## Data

{d.get("samples")} samples; counts by reason: {d.get("counts")}. Box rule: `edgedrive.sim.sign_data`
(docs/signs.md).

## Time

data {t.get("data_s", 0):.0f} s, training and export {t.get("train_s", 0):.0f} s
({_budget_line(tr)}; {tr.get("images_seen", "-")} images, {tr.get("train_images_per_s", "-")} images/s, {tr.get("threads", "-")}
threads), evaluation {t["evaluate_s"]:.0f} s, scenarios {t["scenarios_s"]:.0f} s: **{t["total_s"]:.0f} s in
all** on {s["machine"]["cpu_count"]} CPU cores (shared).
"""
    p = out / "report.md"
    p.write_text(text)
    return p
