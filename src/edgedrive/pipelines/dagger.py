"""DAgger for pilots: the expert labels the states the pilot itself visits, and the pilot is
retrained on everything gathered so far (Ross, Gordon and Bagnell, AISTATS 2011).

A pilot cloned from demonstrations only has seen the states its teacher drove through; once
it drifts a little it meets frames it never saw, and drifts further. Each DAgger iteration:

1. rolls the current pilot out in the simulator (several worlds, conditions and seeds); the
   pilot's command is executed, and the expert (PurePursuitExpert on ground truth) takes over
   beyond the intervention threshold, so that the episode goes on (see
   :mod:`edgedrive.eval.interventions`);
2. labels every frame of the rollout with the expert's command for that state, and writes
   them as new sessions of a drive dataset, ``data/dagger<k>`` (provenance: the iteration,
   who drove, world, condition, time); all of its sessions are training sessions, so the
   validation sessions stay the human's;
3. retrains the pilot from scratch on the demonstrations plus every DAgger dataset so far,
   exports it to ONNX, and evaluates it in closed loop (autonomy, cross-track error).

Iteration 0 is plain behaviour cloning on the demonstrations. The trainer and exporter are
parameters (the defaults are ``learn.pilot``'s steps), so tests can run the loop on tiny
data.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from edgedrive.episodes import Placement
from edgedrive.errors import UserError
from edgedrive.eval.interventions import Driver, InterventionRule
from edgedrive.eval.pilot_eval import (
    PilotEvalOptions,
    drive,
    evaluate_pilots,
    make_expert,
    make_pilot,
    make_throttle,
)
from edgedrive.sim.simulator import Observation, Simulator
from edgedrive.types import CarCommand

TRAIN_CONDITIONS_KEY = "edgedrive.train_conditions"  # the same key eval line reads
DAGGER_KEY = "edgedrive.pilot.dagger_iteration"

# trainer(config, out_dir) -> metrics; exporter(run_dir, onnx_path) -> the ONNX path used.
Trainer = Callable[[Any, Path], dict]
Exporter = Callable[[Path, Path], Path]


@dataclass(frozen=True)
class DaggerPlan:
    """How many iterations, where the pilot rolls out, where it is evaluated.

    ``every``: keep every n-th rollout frame. Lengths in m, times in s, speed in m/s.
    """

    iterations: int = 2
    rollout_worlds: tuple[str, ...] = ("oval",)
    rollout_conditions: tuple[str, ...] = ("nominal",)
    rollout_seeds: tuple[int, ...] = (1000,)
    rollout_laps: int = 1
    every: int = 1
    eval_worlds: tuple[str, ...] = ("oval",)
    eval_conditions: tuple[str, ...] = ("nominal",)
    eval_seeds: tuple[int, ...] = (0,)
    eval_laps: int = 2
    robot: str = "donkey"
    camera: str = "donkey_160x120"
    speed: float | None = None
    rule: InterventionRule = field(default_factory=InterventionRule)
    throttle: dict | None = None  # for steering-only pilots (eval.pilot_eval.make_throttle)
    jobs: int = 1

    def __post_init__(self) -> None:
        if self.iterations < 0:
            raise UserError(f"DAgger iterations must be >= 0 (got {self.iterations})")
        if self.every < 1 or self.rollout_laps < 1 or self.eval_laps < 1:
            raise UserError("DAgger every, rollout_laps and eval_laps must be >= 1")
        if not (self.rollout_worlds and self.rollout_conditions and self.rollout_seeds):
            raise UserError("DAgger needs at least one rollout world, condition and seed")


def stamp_model(path: Path, train_conditions: Sequence[str], extra: dict[str, str]) -> None:
    """Add the training conditions (what ``eval`` calls held out) and ``extra`` to an ONNX
    file's metadata, keeping what is there."""
    import onnx

    proto = onnx.load(str(path))
    props = {p.key: p.value for p in proto.metadata_props}
    props[TRAIN_CONDITIONS_KEY] = ",".join(train_conditions)
    props.update(extra)
    onnx.helper.set_model_props(proto, props)
    onnx.save(proto, str(path))


@dataclass
class Rollout:
    """What one rollout added: frames written, and of those how many the expert drove."""

    session: str
    frames: int
    expert_frames: int
    interventions: int


def rollout_into(
    writer: Any,
    model: str,
    iteration: int,
    world: str,
    condition: str,
    seed: int,
    plan: DaggerPlan,
) -> Rollout:
    """Drive ``model`` for ``plan.rollout_laps`` laps and add every ``plan.every``-th frame,
    labelled with the expert's command, to ``writer`` (a drive DatasetWriter)."""
    sim = Simulator(world, robot=plan.robot, camera=plan.camera, condition=condition, seed=seed)
    expert = make_expert(sim, plan.speed)
    throttle = make_throttle(plan.throttle, sim.robot_spec.max_speed, expert.speed)
    pilot = make_pilot(model, sim, seed=seed, speed=plan.speed, throttle=throttle)
    session = f"dagger{iteration}_{sim.world.name}_{condition}_s{seed}"
    counts = {"frames": 0, "expert": 0, "seen": 0}

    def record(obs: Observation, pcmd: Any, ecmd: CarCommand, who: Driver) -> None:
        counts["seen"] += 1
        if (counts["seen"] - 1) % plan.every:
            return
        if not isinstance(ecmd, CarCommand):
            raise UserError(f"robot {plan.robot!r}: DAgger labels car commands (a car robot)")
        writer.add(
            obs.image.data,
            {"steering": ecmd.steering, "throttle": ecmd.throttle},
            session,
            {
                "world": sim.world.name,
                "condition": condition,
                "stamp": obs.stamp,
                "source": "dagger",
                "dagger_iteration": iteration,
                "driver": who.value,
                "seed": seed,
            },
        )
        counts["frames"] += 1
        counts["expert"] += who is Driver.EXPERT

    r = drive(
        sim, pilot, laps=plan.rollout_laps, rule=plan.rule, expert=expert, on_step=record,
        model_name=Path(model).name, seed=seed,
    )  # fmt: skip
    return Rollout(session, counts["frames"], counts["expert"], r.interventions)


def collect(model: str, iteration: int, out: Path, plan: DaggerPlan) -> tuple[Path, list]:
    """Every rollout of one iteration into the drive dataset ``out`` (all sessions train)."""
    from edgedrive.data.dataset import DatasetWriter

    runs = [
        (w, c, s) for w in plan.rollout_worlds for c in plan.rollout_conditions
        for s in plan.rollout_seeds
    ]  # fmt: skip
    sessions = {f"dagger{iteration}_{world_name(w)}_{c}_s{s}": "train" for w, c, s in runs}
    rollouts = []
    with DatasetWriter(
        out,
        "drive",
        val_fraction=0.0,
        split_overrides=sessions,
        created_by=f"edgedrive DAgger iteration {iteration}",
        notes=f"DAgger iteration {iteration}: frames the pilot {Path(model).name} visited, "
        "labelled with the expert's command",
    ) as writer:
        for w, c, s in runs:
            rollouts.append(rollout_into(writer, model, iteration, w, c, s, plan))
    return out, rollouts


def world_name(world: str) -> str:
    """The name a world file or built-in name gives its world (the session names use it)."""
    from edgedrive.sim.world import load_world

    return load_world(world).name


def default_trainer(cfg: Any, out_dir: Path) -> dict:
    """``learn.pilot``'s training step."""
    from edgedrive.learn.pilot.steps import train_pilot

    return train_pilot(cfg, out_dir, progress=False)


def default_exporter(run_dir: Path, onnx_path: Path) -> Path:
    """``learn.pilot``'s FP32 ONNX export of the run's best checkpoint."""
    from edgedrive.learn.pilot.steps import export_pilot

    return Path(export_pilot(run_dir, onnx_path, int8=False, latency_runs=0))


def run_dagger(
    base_data: Sequence[str | Path],
    train_config: Any,
    out: str | Path,
    plan: DaggerPlan = DaggerPlan(),
    *,
    trainer: Trainer | None = None,
    exporter: Exporter | None = None,
    initial_model: str | Path | None = None,
    train_conditions: Sequence[str] = (),
    progress: bool = True,
) -> dict:
    """Iteration 0 (behaviour cloning on ``base_data``, or ``initial_model`` if given) and
    ``plan.iterations`` DAgger iterations into ``out``; returns the summary, also written as
    ``dagger.json``, with ``dagger.md`` (the table) and ``dagger.png`` (the plot).

    ``train_config`` is a TrainPilotConfig (its ``data`` is replaced each iteration).
    ``train_conditions`` are stamped into each model (what its evaluation calls held out).
    """
    trainer = trainer or default_trainer
    exporter = exporter or default_exporter
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = [str(Path(d)) for d in base_data]
    if not data and initial_model is None:
        raise UserError("DAgger needs demonstrations (--data) or an initial model")
    conds = tuple(train_conditions) or tuple(plan.rollout_conditions)
    iterations: list[dict] = []
    model: Path | None = Path(initial_model) if initial_model is not None else None
    t_start = time.perf_counter()
    for k in range(plan.iterations + 1):
        t0 = time.perf_counter()
        it_dir = out / f"iter{k}"
        added: list[Rollout] = []
        if k > 0:
            assert model is not None
            ds, added = collect(str(model), k, out / "data" / f"dagger{k}", plan)
            data.append(str(ds))
            if progress:
                n = sum(r.frames for r in added)
                e = sum(r.expert_frames for r in added)
                print(
                    f"  DAgger {k}: {n} frames labelled by the expert ({e} of them driven by "
                    f"the expert) in {len(added)} rollouts",
                    flush=True,
                )
        metrics: dict = {}
        if k > 0 or model is None:
            metrics = trainer(replace_data(train_config, data), it_dir / "model")
            model = exporter(it_dir / "model", it_dir / "model.onnx")
            stamp_model(Path(model), conds, {DAGGER_KEY: str(k)})
        t_train = time.perf_counter() - t0
        rep = evaluate_pilots(
            [str(model)], list(plan.eval_worlds), list(plan.eval_conditions), it_dir / "eval",
            PilotEvalOptions(
                seeds=plan.eval_seeds, laps=plan.eval_laps, robot=plan.robot,
                camera=plan.camera, speed=plan.speed, rule=plan.rule, throttle=plan.throttle,
            ),
            placement=Placement(jobs=plan.jobs),
            progress=False, labels={Path(model).name: f"dagger{k}"},
        )  # fmt: skip
        agg = rep["by_model"][0]
        row = {
            "iteration": k,
            "model": str(model),
            "datasets": list(data),
            "frames_added": sum(r.frames for r in added),
            "expert_frames_added": sum(r.expert_frames for r in added),
            "rollout_interventions": sum(r.interventions for r in added),
            "autonomy_pct": agg["autonomy_pct"],
            "interventions": agg["interventions"],
            "laps_completed": agg["laps_completed"],
            "laps_target": agg["laps_target"],
            "cte_mean_cm": agg["cte_mean_cm"],
            "cte_p95_cm": agg["cte_p95_cm"],
            "cte_max_cm": agg["cte_max_cm"],
            "speed_ratio": agg["speed_ratio"],
            "val": _val_summary(metrics),
            "seconds": time.perf_counter() - t0,
            "train_export_s": t_train,
        }
        iterations.append(row)
        if progress:
            print("  " + format_iteration(row), flush=True)
    summary = {
        "iterations": iterations,
        "plan": _plan_dict(plan),
        "wall_time_s": time.perf_counter() - t_start,
    }
    (out / "dagger.json").write_text(json.dumps(summary, indent=2, default=str))
    (out / "dagger.md").write_text(iteration_table(iterations) + "\n")
    plot_iterations(iterations, out / "dagger.png")
    return summary


def replace_data(cfg: Any, data: list[str]) -> Any:
    """``cfg`` (a pydantic config or a dataclass) with ``data`` replaced."""
    if hasattr(cfg, "model_copy"):
        return cfg.model_copy(update={"data": list(data)})
    return replace(cfg, data=list(data))


def _val_summary(metrics: dict) -> dict:
    best = metrics.get("best") or {}
    return {k: v for k, v in best.items() if k.startswith("val_")}


def _plan_dict(plan: DaggerPlan) -> dict:
    d = asdict(plan)
    d["rule"] = plan.rule.to_dict()
    return d


def format_iteration(row: dict) -> str:
    ratio = f"{100 * row['speed_ratio']:.0f}%" if row.get("speed_ratio") else "-"
    return (
        f"iteration {row['iteration']}: autonomy {row['autonomy_pct']:.1f}%, "
        f"{row['interventions']} interventions, laps {row['laps_completed']}/{row['laps_target']}, "
        f"cte mean {row['cte_mean_cm']:.1f} cm P95 {row['cte_p95_cm']:.1f} cm, speed {ratio}, "
        f"+{row['frames_added']} frames"
    )


def _f(x: float | None, fmt: str = ".1f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def iteration_table(rows: Sequence[dict]) -> str:
    """A markdown table: one row per iteration."""
    head = (
        "| iteration | frames added (expert-driven) | laps w/o take-over | interventions | "
        "autonomy (%) | cte mean (cm) | cte P95 (cm) | cte max (cm) | speed vs expert |\n"
        "|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        ratio = f"{100 * r['speed_ratio']:.0f}%" if r.get("speed_ratio") else "-"
        lines.append(
            f"| {r['iteration']}{' (BC)' if r['iteration'] == 0 else ''} | {r['frames_added']} "
            f"({r['expert_frames_added']}) | {r['laps_completed']}/{r['laps_target']} | "
            f"{r['interventions']} | {_f(r['autonomy_pct'])} | {_f(r['cte_mean_cm'])} | "
            f"{_f(r['cte_p95_cm'])} | {_f(r['cte_max_cm'])} | {ratio} |"
        )
    return "\n".join(lines)


def plot_iterations(rows: Sequence[dict], path: Path) -> None:
    """Autonomy and cross-track error per iteration, two panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [r["iteration"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6), dpi=100)
    a.plot(it, [r["autonomy_pct"] for r in rows], "o-")
    a.set_xlabel("DAgger iteration (0: behaviour cloning)")
    a.set_ylabel("autonomy (%)")
    a.set_xticks(it)
    a.grid(True, alpha=0.3)
    b.plot(it, [r["cte_mean_cm"] for r in rows], "o-", label="mean")
    b.plot(it, [r["cte_p95_cm"] for r in rows], "s--", label="P95")
    b.set_xlabel("DAgger iteration (0: behaviour cloning)")
    b.set_ylabel("cross-track error (cm)")
    b.set_xticks(it)
    b.grid(True, alpha=0.3)
    b.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
