"""Closed-loop evaluation of line following: perception + controller driving the simulator.

One *run* is one (world, condition, controller, model) combination driven for a number of laps.
The code that runs here is the robot's: the detector sees the rendered camera frame and the
controller turns its estimate into a Twist; the ground truth is only read to score.

When a lap fails
----------------
A lap attempt fails when the robot strays more than ``off_track_m`` (default 0.15 m, about where
the line leaves the OriginBot camera's view at the bottom of the crop) from the line — an
*off-track event* — or when it makes less than 1 cm of progress along the line for
``stall_timeout_s`` (default 5 s) — a *stop event*. The robot is then put back on the line at the
start pose (a fresh appearance sample of the same condition), and the next lap begins.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import cv2
import numpy as np

from edgedrive.control.line import load_line_controller
from edgedrive.episodes import LOCAL, Placement, iter_episodes
from edgedrive.media import contact_sheet, write_gif, write_png
from edgedrive.perception.line import (
    LineEstimate,
    OnnxLineDetector,
    ThresholdLineDetector,
    tune_threshold,
)
from edgedrive.perception.onnx import check_model_file as check_onnx_file
from edgedrive.perception.onnx import open_session
from edgedrive.progress import progress_bar
from edgedrive.sim.conditions import get_condition
from edgedrive.sim.simulator import Simulator
from edgedrive.sim.topdown import draw_topdown
from edgedrive.sim.world import WorldSpec, load_world

THRESHOLD = "threshold"
TRAIN_CONDITIONS_KEY = "edgedrive.train_conditions"  # ONNX metadata: comma-separated names


@dataclass
class RunResult:
    """One run's figures. Lengths in m, times in s."""

    world: str
    condition: str
    controller: str
    model: str
    held_out: bool | None  # None: the model does not say which conditions it was trained on
    laps_attempted: int
    laps_completed: int
    mean_cross_track_error_m: float
    max_cross_track_error_m: float
    mean_lap_time_s: float | None
    off_track_events: int
    stop_events: int
    perception_fps: float
    frames: int
    lost_frames: int
    sim_time_s: float
    wall_time_s: float
    threshold: float | None = None
    trajectory: list = field(default_factory=list, repr=False)  # [x, y] per 10th frame
    # The world that was driven, kept so the plots need not look it up again: ``world`` is only
    # its name, and a user's world file is not findable by name.
    world_spec: WorldSpec | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        """The results.json entry: every figure, without the trajectory and the world."""
        skip = ("trajectory", "world_spec")
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}


def train_conditions(model: str) -> list[str] | None:
    """The conditions a model was trained under, from its ONNX metadata (None if not recorded)."""
    if model == THRESHOLD:
        return ["nominal"]  # tuned once on nominal light
    meta = open_session(model).get_modelmeta()
    value = meta.custom_metadata_map.get(TRAIN_CONDITIONS_KEY)
    return [c for c in value.split(",") if c] if value else None


def check_model_file(model: str, flag: str = "--model") -> None:
    """Refuse what is not an ONNX line model before any driving starts (``threshold`` passes).

    A missing file, a PyTorch checkpoint (with the export command to run), a file that ONNX
    Runtime cannot load and a model of another kind are each an error naming ``flag`` and the
    file (:func:`edgedrive.perception.onnx.check_model_file`).
    """
    if model == THRESHOLD:
        return
    if not Path(model).is_file():
        raise FileNotFoundError(f"{flag} {model}: no such ONNX file (or use 'threshold')")
    onnx_path = Path(model).with_suffix(".onnx")
    export = (
        f"`edgedrive export line --checkpoint {model} --out {onnx_path}` (add "
        "`--int8 --data DATASET` for the INT8 model)"
    )
    check_onnx_file(model, flag, expect="line", export=export)


def tuned_threshold(world: WorldSpec | str | Path, seed: int = 0, frames: int = 60) -> float:
    """The baseline's threshold, tuned once on nominal-light frames of ``world`` with labels."""
    from edgedrive.sim.expert import PurePursuitExpert

    sim = Simulator(world, condition="nominal", seed=seed + 101)
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    imgs, xs = [], []
    step = max(int(sim.path.length / 0.25 / frames / sim.dt), 1)  # spread over the lap
    while len(imgs) < frames:
        for _ in range(step):
            obs = sim.step(expert.step(obs, obs.stamp))
        if obs.truth.line_visible:
            imgs.append(obs.image.data)
            xs.append(obs.truth.line_x_px)
    return float(tune_threshold(imgs, xs))


def _detector(model: str, threshold: float | None):
    if model == THRESHOLD:
        return ThresholdLineDetector(threshold=threshold)
    return OnnxLineDetector(model, threads=1)


def _draw(frame: np.ndarray, est: LineEstimate, truth, crop_rows: tuple[int, int]) -> np.ndarray:
    top, bottom = crop_rows
    img = frame[top:bottom].copy()
    if truth.line_visible:
        c = (int(round(truth.line_x_px)), int(round(truth.line_y_px)))
        cv2.circle(img, c, 10, (0, 255, 0), 2, cv2.LINE_AA)
    if not est.lost:
        c = (int(round(est.x_px)), int(round(est.y_px - top)))
        cv2.drawMarker(img, c, (0, 0, 255), cv2.MARKER_CROSS, 22, 3)
    else:
        cv2.putText(img, "LOST", (10, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (0, 0, 255), 3)
    return img


def run_line_eval(
    world: WorldSpec | str | Path,
    model: str,
    condition: str,
    controller: str = "pd",
    laps: int = 10,
    seed: int = 0,
    off_track_m: float = 0.15,
    stall_timeout_s: float = 5.0,
    threshold: float | None = None,
    gif_path: str | None = None,
    gif_seconds: float = 6.0,
) -> RunResult:
    """Drive ``laps`` lap attempts of ``world`` under ``condition``; score against ground truth."""
    cv2.setNumThreads(1)
    if model == THRESHOLD and threshold is None:
        threshold = tuned_threshold(world, seed)
    sim = Simulator(world, condition=condition, seed=seed)
    sim.render_rows = sim.crop_rows  # the detector reads only the crop: render only that
    det = _detector(model, threshold)
    ctrl = load_line_controller(controller)
    trained = train_conditions(model)
    length = sim.path.length
    obs = sim.reset()
    cte: list[float] = []
    lap_times: list[float] = []
    traj: list[list[float]] = []
    gif: list[np.ndarray] = []
    off_track = stops = completed = frames = lost = 0
    t_perception = 0.0
    max_steps = int(3 * length / 0.05 / sim.dt)  # a lap at 5 cm/s, three times over
    t_wall = time.perf_counter()
    sim_time = 0.0
    failed_last = False
    for _lap in range(laps):
        if failed_last:  # back on the line at the start pose, with a fresh appearance sample
            obs = sim.reset()
            ctrl.reset()
            traj.append([math.nan, math.nan])  # a break in the drawn path, not a drive
        failed_last = False
        p0, t0 = obs.truth.progress_m, obs.stamp
        best_p, best_t = p0, obs.stamp
        for _ in range(max_steps):
            t1 = time.perf_counter()
            est = det.detect(obs.image.data)
            t_perception += time.perf_counter() - t1
            cmd = ctrl.step(est, obs.stamp)
            frames += 1
            lost += est.lost
            if gif_path and sim_time == 0.0 and obs.stamp <= gif_seconds and frames % 3 == 0:
                gif.append(_draw(obs.image.data, est, obs.truth, sim.crop_rows))
            obs = sim.step(cmd)
            t = obs.truth
            cte.append(abs(t.cross_track_error_m))
            if frames % 10 == 0:
                traj.append([round(t.pose.x, 4), round(t.pose.y, 4)])
            if t.progress_m > best_p + 0.01:
                best_p, best_t = t.progress_m, obs.stamp
            if t.progress_m - p0 >= length:
                completed += 1
                lap_times.append(obs.stamp - t0)
                break
            if abs(t.cross_track_error_m) > off_track_m:
                off_track += 1
                failed_last = True
                break
            if obs.stamp - best_t > stall_timeout_s:
                stops += 1
                failed_last = True
                break
        else:
            stops += 1
            failed_last = True
        sim_time += obs.stamp - t0
    wall = time.perf_counter() - t_wall
    if gif_path and gif:
        write_gif(gif_path, gif, fps=10, width=400)
    return RunResult(
        world=sim.world.name,
        condition=condition,
        controller=controller,
        model=Path(model).name if model != THRESHOLD else THRESHOLD,
        held_out=None if trained is None else condition not in trained,
        laps_attempted=laps,
        laps_completed=completed,
        mean_cross_track_error_m=float(np.mean(cte)) if cte else math.nan,
        max_cross_track_error_m=float(np.max(cte)) if cte else math.nan,
        mean_lap_time_s=float(np.mean(lap_times)) if lap_times else None,
        off_track_events=off_track,
        stop_events=stops,
        perception_fps=frames / t_perception if t_perception > 0 else math.nan,
        frames=frames,
        lost_frames=lost,
        sim_time_s=sim_time,
        wall_time_s=wall,
        threshold=threshold,
        trajectory=traj,
        world_spec=sim.world,
    )


def run_task(kw: dict) -> tuple[RunResult, bytes | None]:
    """One run as a task (a pool worker or a Ray task, maybe on another machine): the
    result and the camera GIF's bytes, which the caller writes into its own --out. A model
    given as a URL (``model_source``) is fetched here when this machine lacks the file."""
    import tempfile

    from edgedrive.storage.paths import local_copy

    kw = dict(kw)
    kw["model"] = local_copy(kw["model"], kw.pop("model_source", None))
    gif_name = kw.pop("gif_path", None)
    if not gif_name:
        return run_line_eval(**kw), None
    with tempfile.TemporaryDirectory(prefix="edgedrive-eval-") as tmp:
        gif = Path(tmp) / Path(gif_name).name
        r = run_line_eval(**kw, gif_path=str(gif))
        return r, gif.read_bytes() if gif.is_file() else None


def _world_label(source: WorldSpec | str | Path, spec: WorldSpec) -> str:
    """A short name for file names: a YAML file's stem, else the world's name."""
    return spec.name if isinstance(source, WorldSpec) else Path(source).stem


def evaluate(
    worlds: Sequence[WorldSpec | str | Path],
    models: Sequence[str],
    conditions: Sequence[str],
    controllers: Sequence[str],
    out: str | Path,
    laps: int = 10,
    seed: int = 0,
    gif: bool = True,
    progress: bool = True,
    *,
    placement: Placement = LOCAL,
    model_sources: dict[str, str] | None = None,
) -> list[RunResult]:
    """Every combination; writes ``results.json``, ``trajectories.png`` and one camera GIF per
    (world, model) under ``out``.

    Runs go where ``placement`` says: one after another (``jobs`` 1), on ``jobs`` processes, or
    as Ray tasks (``engine="ray"``): :func:`edgedrive.episodes.iter_episodes`.
    A run is a pure function of its (world, model, condition, controller, seed), so every
    engine gives the same figures. ``model_sources`` maps a model's local path to the URL it
    came from, for tasks on machines that lack the file.

    ``worlds`` are built-in names, YAML paths or loaded specs. Every world, model, condition and
    controller is loaded here, before anything is driven, so a typo fails in a second rather
    than after the other runs; the loaded worlds are what the runs drive and the plots draw.
    """
    if laps < 1:
        raise ValueError(f"laps must be >= 1 (got {laps})")
    specs = [w if isinstance(w, WorldSpec) else load_world(w) for w in worlds]
    for m in models:
        check_model_file(m)
    for c in conditions:
        get_condition(c)
    for ctrl in controllers:
        load_line_controller(ctrl)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    thresholds = [tuned_threshold(w, seed) if THRESHOLD in models else None for w in specs]
    jobs_kw = []
    for w, spec, thr in zip(worlds, specs, thresholds, strict=True):
        for m in models:
            for i, c in enumerate(conditions):
                for k, ctrl in enumerate(controllers):
                    name = f"camera_{_world_label(w, spec)}_{Path(m).stem}_{c}.gif"
                    jobs_kw.append(
                        dict(
                            world=spec,
                            model=m,
                            condition=c,
                            controller=ctrl,
                            laps=laps,
                            seed=seed,
                            threshold=thr,
                            gif_path=str(out / name) if gif and k == 0 and i == 0 else None,
                        )
                    )
                    if model_sources and m in model_sources:
                        jobs_kw[-1]["model_source"] = model_sources[m]
    results: list[RunResult] = []
    t0 = time.perf_counter()
    # Runs finish one by one (minutes each at 10 laps): the bar shows how many are left, and
    # each run's figures are printed as it ends.
    bar = progress_bar(
        total=len(jobs_kw),
        desc=f"eval ({laps} lap{'s' if laps != 1 else ''} a run)",
        unit="run",
        disable=not progress,
    )
    try:
        runs = iter_episodes(run_task, jobs_kw, placement)
        for kw, (r, gif_bytes) in zip(jobs_kw, runs, strict=True):
            if gif_bytes is not None:
                Path(kw["gif_path"]).write_bytes(gif_bytes)
            results.append(r)
            if progress:
                bar.write(_line(r), file=sys.stdout)
                sys.stdout.flush()
            bar.update(1)
    finally:
        bar.close()
    meta = {"laps": laps, "seed": seed, "wall_time_s": time.perf_counter() - t0}
    if placement.engine != "local":
        meta["engine"] = placement.engine
    write_results(out, results, meta=meta)
    write_trajectories(out / "trajectories.png", results)
    return results


def _line(r: RunResult) -> str:
    held = {True: "held-out", False: "trained", None: "?"}[r.held_out]
    lap_t = f"{r.mean_lap_time_s:.1f} s" if r.mean_lap_time_s else "-"
    return (
        f"{r.world:11s} {r.model:22s} {r.controller:5s} {r.condition:10s} {held:8s} laps "
        f"{r.laps_completed}/{r.laps_attempted}  cte mean {100 * r.mean_cross_track_error_m:5.1f} cm "
        f"max {100 * r.max_cross_track_error_m:5.1f} cm  lap {lap_t:>8s}  off-track {r.off_track_events} "
        f"stops {r.stop_events}  perception {r.perception_fps:6.0f} fps"
    )


def write_results(out: Path, results: Sequence[RunResult], meta: dict) -> Path:
    runs = [r.to_dict() for r in results]
    p = out / "results.json"
    p.write_text(json.dumps({"runs": runs, "meta": meta}, indent=2))
    return p


def write_trajectories(path: Path, results: Sequence[RunResult]) -> None:
    """A contact sheet of every run's driven path on its world's top-down map."""
    tiles = []
    for r in results:
        # The world the run drove, not a look-up of r.world: that is only a name.
        w = r.world_spec
        if w is None:
            raise ValueError(f"run {r.world}/{r.model}/{r.condition}: no world_spec to draw")
        color = (0, 160, 0) if r.laps_completed == r.laps_attempted else (0, 0, 255)
        img = draw_topdown(
            w,
            [
                (
                    f"{r.model} / {r.controller}: {r.laps_completed}/{r.laps_attempted} laps",
                    np.array(r.trajectory).reshape(-1, 2),
                    color,
                )
            ],
            px_per_m=80,
        )
        tiles.append((f"{r.condition} - {r.model} - {r.controller}", img))
    if tiles:
        write_png(path, contact_sheet(tiles, columns=min(len(tiles), 4), width=400))
