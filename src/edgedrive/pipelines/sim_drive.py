"""The simulator demo: the expert drives a world for a few laps and the run is pictured.

Writes, under the output directory: ``topdown.png`` (the floor and the driven path),
``conditions.png`` (the same view under each condition), ``camera.gif`` (the camera while
driving, with the ground-truth line point) and ``summary.json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgedrive.media import contact_sheet, write_gif, write_png
from edgedrive.pipelines.steps import StepTimer
from edgedrive.progress import progress_bar
from edgedrive.sim.expert import PurePursuitExpert
from edgedrive.sim.simulator import Simulator
from edgedrive.sim.topdown import draw_topdown
from edgedrive.sim.world import WorldSpec

DEMO_CONDITIONS = ("nominal", "dim", "bright", "shadows", "spotlight", "warm", "textured", "noisy")


def annotate(frame: np.ndarray, truth, crop_rows: tuple[int, int]) -> np.ndarray:
    """The frame with the crop band outlined and the ground-truth line point drawn."""
    img = frame.copy()
    top, bottom = crop_rows
    cv2.rectangle(img, (0, top), (img.shape[1] - 1, bottom - 1), (255, 200, 0), 1)
    if truth.line_visible:
        c = (int(round(truth.line_x_px)), int(round(truth.line_y_px + top)))
        cv2.circle(img, c, 9, (0, 255, 0), 2, cv2.LINE_AA)
    return img


def run_sim_demo(
    out: str | Path,
    world: WorldSpec | str | Path = "oval",
    laps: int = 3,
    condition: str = "nominal",
    seed: int = 0,
    gif_seconds: float = 8.0,
    progress: bool = True,
    view: Callable[[Simulator], Any] | None = None,
) -> dict:
    """The expert drives ``world`` (a built-in name, a YAML path or a spec) for ``laps`` laps;
    writes the pictures and ``summary.json`` under ``out`` and returns the summary. ``view``
    (``edgedrive sim --view``: :class:`edgedrive.view.sim.SimView`) is called with the simulator
    and gets ``step(obs, cmd)`` for each step, ``close()`` at the end and ``report()`` for the
    summary's ``view``."""
    if laps < 1:
        raise ValueError(f"laps must be >= 1 (got {laps})")
    # The world and the condition are loaded (and checked) before anything is written.
    sim = Simulator(world, condition=condition, seed=seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    sim_view = view(sim) if view is not None else None
    xy, cte, gif = [], [], []
    gif_every = 3
    max_steps = int(laps * sim.path.length / 0.05 / sim.dt)  # generous: 5 cm/s minimum
    timer = StepTimer()
    with timer.step("drive_s"):
        bar = progress_bar(
            total=laps, desc=f"expert on {sim.world.name}", unit="lap", disable=not progress
        )
        while obs.truth.laps < laps and obs.step < max_steps:
            cmd = expert.step(obs, obs.stamp)
            if sim_view is not None:
                sim_view.step(obs, cmd)
            obs = sim.step(cmd)
            xy.append((obs.truth.pose.x, obs.truth.pose.y))
            cte.append(obs.truth.cross_track_error_m)
            if obs.stamp <= gif_seconds and obs.step % gif_every == 0:
                gif.append(annotate(obs.image.data, obs.truth, sim.crop_rows))
            if obs.truth.laps > bar.n:
                bar.update(obs.truth.laps - bar.n)
        bar.close()
    if sim_view is not None:
        sim_view.close()
    wall = timer.seconds["drive_s"]
    xy_arr = np.array(xy)
    top = draw_topdown(
        sim.world,
        [("expert (pure pursuit on ground truth)", xy_arr, (0, 0, 255))],
        title=f"{sim.world.name}: {obs.truth.laps} laps in {obs.stamp:.1f} s simulated",
        markers=[(xy_arr[0], (255, 0, 0))],
    )
    write_png(out / "topdown.png", top)
    write_gif(out / "camera.gif", gif, fps=30 / gif_every, width=360)
    tiles = []
    for cond in DEMO_CONDITIONS:
        s = Simulator(sim.world, condition=cond, seed=seed + 1)
        o = s.reset(s=sim.path.length * 0.1)
        tiles.append((cond, annotate(o.image.data, o.truth, s.crop_rows)))
    write_png(out / "conditions.png", contact_sheet(tiles, columns=2))
    summary = {
        "world": sim.world.name,
        "condition": condition,
        "laps_completed": obs.truth.laps,
        "sim_time_s": obs.stamp,
        "wall_time_s": round(wall, 2),
        "steps": obs.step,
        "steps_per_s": round(obs.step / wall, 1),
        "mean_abs_cross_track_error_m": float(np.mean(np.abs(cte))),
        "max_abs_cross_track_error_m": float(np.max(np.abs(cte))),
        "files": ["topdown.png", "conditions.png", "camera.gif"],
    }
    if sim_view is not None:
        summary["view"] = sim_view.report()
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
