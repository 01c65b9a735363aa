"""Closed-loop evaluation of driving pilots (behaviour cloning), with a safety driver.

A *pilot* is anything with ``step(obs, now) -> CarCommand`` (or a Twist for a differential
drive): an ONNX pilot model behind :class:`ModelPilot`, or a stand-in such as the expert. It
drives the simulator frame by frame; the simulator's expert (:class:`PurePursuitExpert`, on
ground truth) is the safety driver of :mod:`edgedrive.eval.interventions`: it takes over
beyond 0.15 m from the line (or after a stall) and hands back once the car is back. The run
goes on until ``laps`` laps have been driven, whoever drove them, so every run is scored over
the same distance.

Per run: laps driven and laps completed by the pilot alone (no take-over during the lap),
cross-track error (mean, P95, max, in cm, over the frames the pilot drove), mean speed along
the line against the expert's on the same world and robot at the same speed setting,
interventions with their reasons, the time under expert control, NaN (or invalid) outputs
(each answered with a zero command, never the last one) and NVIDIA's autonomy score.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from edgedrive.episodes import LOCAL, Placement, iter_episodes
from edgedrive.errors import UserError
from edgedrive.eval.interventions import Driver, InterventionMonitor, InterventionRule
from edgedrive.eval.interventions import autonomy_score as _autonomy
from edgedrive.sim.expert import PurePursuitExpert, WanderingExpert
from edgedrive.sim.simulator import Observation, Simulator
from edgedrive.sim.world import WorldSpec, load_world
from edgedrive.types import CarCommand, Twist

#: Stand-in pilots by name: the expert itself and the weaving expert (no model file needed).
STAND_INS = ("expert", "wander")
TRAJECTORY_EVERY = 5  # frames between stored trajectory points
MIN_SPEED_MPS = 0.05  # a run is cut off after ``laps`` laps at this speed


class Pilot(Protocol):
    """What drives: the command for an observation at time ``now`` (s)."""

    def step(self, obs: Observation, now: float) -> CarCommand | Twist: ...


# A hook called every frame before the command is sent: the observation the pilot saw, the
# pilot's command, the expert's command and who drives this frame. DAgger records with it.
StepHook = Callable[[Observation, "CarCommand | Twist", "CarCommand | Twist", Driver], None]


def _zero(cmd: CarCommand | Twist) -> CarCommand | Twist:
    return CarCommand(0.0, 0.0) if isinstance(cmd, CarCommand) else Twist(0.0, 0.0)


@dataclass
class PilotRunResult:
    """One run's figures. Cross-track in cm, speeds in m/s, times in s."""

    world: str
    condition: str
    robot: str
    model: str
    seed: int
    held_out: bool | None  # None: unknown which conditions the model was trained under
    laps_target: int
    laps_driven: int
    laps_completed: int  # laps the pilot drove without a take-over
    interventions: int
    intervention_reasons: dict[str, int]
    expert_time_s: float
    elapsed_s: float
    autonomy_pct: float
    cte_mean_cm: float  # over the frames the pilot drove (NaN if it drove none)
    cte_p95_cm: float
    cte_max_cm: float
    cte_all_mean_cm: float  # over every frame, expert's included
    mean_speed_mps: float
    expert_speed_mps: float | None
    speed_ratio: float | None
    nan_commands: int
    frames: int
    pilot_frames: int
    pilot_latency_ms_mean: float
    pilot_latency_ms_p95: float
    wall_time_s: float
    rule: dict = field(default_factory=dict)
    takeovers: list = field(default_factory=list)  # [stamp s, x m, y m, reason]
    trajectory: list = field(default_factory=list, repr=False)  # [x, y, 1 if expert drove]
    pilot_cte_m: np.ndarray | None = field(default=None, repr=False, compare=False)
    world_spec: WorldSpec | None = field(default=None, repr=False, compare=False)

    _SKIP = ("trajectory", "pilot_cte_m", "world_spec")

    def to_dict(self) -> dict:
        """The report.json entry: every figure, without the per-frame data and the world."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in self._SKIP}


class ModelPilot:
    """An ONNX pilot model as a :class:`Pilot`: frame -> PilotDriver -> CarCommand.

    A steering-only model gets its throttle from ``throttle_policy`` (anything with
    ``throttle(steering, now, human_throttle) -> float``, e.g. control.throttle's policies);
    a model that also predicts throttle uses its own. An invalid output (``valid`` false or
    not finite) becomes a NaN command, which the evaluation counts and answers with a stop.
    """

    def __init__(self, driver: Any, throttle_policy: Any | None = None) -> None:
        self.driver = driver
        self.throttle_policy = throttle_policy

    def step(self, obs: Observation, now: float) -> CarCommand:
        out = self.driver.predict(obs.image.data)
        if not out.valid:
            return CarCommand(math.nan, math.nan)
        thr = out.throttle
        if thr is None:
            if self.throttle_policy is None:
                raise UserError(
                    "the model predicts steering only: give a throttle policy (--throttle)"
                )
            thr = self.throttle_policy.throttle(out.steering, now, None)
        return CarCommand(float(out.steering), float(thr))


def make_expert(sim: Simulator, speed: float | None = None) -> PurePursuitExpert:
    """The safety driver (and reference): pure pursuit at ``speed`` m/s (None: its default)."""
    kw = {"speed": speed} if speed is not None else {}
    return PurePursuitExpert(sim.path, sim.robot_spec, **kw)


def make_pilot(
    model: str, sim: Simulator, *, seed: int = 0, speed: float | None = None, throttle: Any = None
) -> Pilot:
    """A pilot by name: ``expert``/``wander`` (stand-ins), else an ONNX pilot model file.

    ``throttle`` is a throttle policy for steering-only models (see :class:`ModelPilot`).
    """
    if model == "expert":
        return make_expert(sim, speed)
    if model == "wander":
        return WanderingExpert(make_expert(sim, speed), np.random.default_rng(seed + 7919), sim.dt)
    from edgedrive.perception.pilot import PilotDriver

    return ModelPilot(PilotDriver(model, camera=sim.camera.spec), throttle)


def drive(
    sim: Simulator,
    pilot: Pilot,
    *,
    laps: int = 1,
    rule: InterventionRule | None = None,
    expert: Pilot | None = None,
    on_step: StepHook | None = None,
    model_name: str = "pilot",
    seed: int = 0,
    held_out: bool | None = None,
    expert_speed_mps: float | None = None,
    max_time_s: float | None = None,
) -> PilotRunResult:
    """Drive ``laps`` laps of ``sim``'s world with ``pilot``, the expert taking over by ``rule``.

    ``sim`` is reset here. ``expert`` defaults to pure pursuit at its default speed;
    ``expert_speed_mps`` is the reference speed the result compares against (None: none).
    The run ends after ``laps`` laps or ``max_time_s`` of simulated time (default: the laps at
    :data:`MIN_SPEED_MPS`); laps not reached by then count as neither driven nor completed.
    """
    if laps < 1:
        raise UserError(f"laps must be >= 1 (got {laps})")
    rule = rule or InterventionRule()
    expert = expert or make_expert(sim)
    length = sim.path.length
    if not sim.path.closed:
        raise UserError(f"world {sim.world.name!r}: pilot laps need a closed line")
    if max_time_s is None:
        max_time_s = laps * length / MIN_SPEED_MPS
    obs = sim.reset(seed=seed)
    mon = InterventionMonitor(rule)
    mon.reset(obs.stamp, obs.truth.progress_m)
    p0 = obs.truth.progress_m
    pilot_cte: list[float] = []
    all_cte: list[float] = []
    latency: list[float] = []
    traj: list[list[float]] = []
    nan = frames = expert_frames = 0
    laps_driven = laps_completed = 0
    lap_clean = True
    t_wall = time.perf_counter()
    while obs.stamp < max_time_s:
        t = obs.truth
        driver = mon.update(obs.stamp, t.cross_track_error_m, t.progress_m, t.pose.x, t.pose.y)
        if driver is Driver.EXPERT:
            lap_clean = False
        # The pilot sees every frame, also while the expert drives, so that its state (a
        # throttle policy, a filter) follows the car and its latency is measured throughout.
        t1 = time.perf_counter()
        pcmd = pilot.step(obs, obs.stamp)
        latency.append(time.perf_counter() - t1)
        ecmd = expert.step(obs, obs.stamp)
        finite = pcmd.is_finite()
        nan += not finite
        if on_step is not None:
            on_step(obs, pcmd, ecmd, driver)
        if driver is Driver.EXPERT:
            cmd = ecmd
            expert_frames += 1
        else:
            cmd = pcmd if finite else _zero(pcmd)  # NaN: stop, never the last command
        if frames % TRAJECTORY_EVERY == 0:
            traj.append([round(t.pose.x, 4), round(t.pose.y, 4), int(driver is Driver.EXPERT)])
        obs = sim.step(cmd)
        frames += 1
        cte = abs(obs.truth.cross_track_error_m)
        all_cte.append(cte)
        if driver is Driver.PILOT:
            pilot_cte.append(cte)
        if obs.truth.progress_m - p0 >= (laps_driven + 1) * length:
            laps_driven += 1
            laps_completed += lap_clean
            lap_clean = mon.driver is Driver.PILOT
            if laps_driven >= laps:
                break
    elapsed = obs.stamp
    reasons: dict[str, int] = {}
    for tk in mon.takeovers:
        reasons[tk.reason] = reasons.get(tk.reason, 0) + 1
    pc = np.asarray(pilot_cte) * 100.0
    lat = np.asarray(latency) * 1000.0
    speed = (obs.truth.progress_m - p0) / elapsed if elapsed > 0 else math.nan
    return PilotRunResult(
        world=sim.world.name,
        condition=sim.condition,
        robot=sim.robot_spec.name,
        model=model_name,
        seed=seed,
        held_out=held_out,
        laps_target=laps,
        laps_driven=laps_driven,
        laps_completed=laps_completed,
        interventions=len(mon.takeovers),
        intervention_reasons=reasons,
        expert_time_s=expert_frames * sim.dt,
        elapsed_s=elapsed,
        autonomy_pct=_autonomy(len(mon.takeovers), elapsed, rule.penalty_s),
        cte_mean_cm=float(pc.mean()) if len(pc) else math.nan,
        cte_p95_cm=float(np.percentile(pc, 95)) if len(pc) else math.nan,
        cte_max_cm=float(pc.max()) if len(pc) else math.nan,
        cte_all_mean_cm=float(np.mean(all_cte) * 100.0),
        mean_speed_mps=float(speed),
        expert_speed_mps=expert_speed_mps,
        speed_ratio=speed / expert_speed_mps if expert_speed_mps else None,
        nan_commands=nan,
        frames=frames,
        pilot_frames=len(pilot_cte),
        pilot_latency_ms_mean=float(lat.mean()),
        pilot_latency_ms_p95=float(np.percentile(lat, 95)),
        wall_time_s=time.perf_counter() - t_wall,
        rule=rule.to_dict(),
        takeovers=[
            [round(k.stamp, 3), round(k.x, 4), round(k.y, 4), k.reason] for k in mon.takeovers
        ],
        trajectory=traj,
        pilot_cte_m=np.asarray(pilot_cte),
        world_spec=sim.world,
    )


def expert_reference_speed(
    world: WorldSpec | str | Path,
    robot: str = "donkey",
    speed: float | None = None,
    laps: int = 1,
    seed: int = 0,
) -> float:
    """The expert's mean speed along the line (m/s) over ``laps`` laps of ``world``, driven
    without rendering (it reads only the ground truth)."""
    sim = Simulator(world, robot=robot, render=False, seed=seed)
    expert = make_expert(sim, speed)
    obs = sim.reset()
    target = laps * sim.path.length
    cap = target / MIN_SPEED_MPS
    while obs.truth.progress_m < target and obs.stamp < cap:
        obs = sim.step(expert.step(obs, obs.stamp))
    return obs.truth.progress_m / obs.stamp


@dataclass(frozen=True)
class PilotEvalOptions:
    """How each closed-loop run of :func:`evaluate_pilots` is driven.

    ``seeds``: one run per seed and (model, world, condition). ``laps``: laps a run aims for.
    ``robot`` / ``camera``: the simulated robot's and camera profile's names. ``speed`` (m/s):
    the expert's cruise speed (None: the robot's). ``rule``: when the expert takes over.
    ``throttle``: the throttle of steering-only models, a ThrottleSpec-like dict
    (:func:`make_throttle`).
    """

    seeds: Sequence[int] = (0,)
    laps: int = 10
    robot: str = "donkey"
    camera: str = "donkey_160x120"
    speed: float | None = None
    rule: InterventionRule = InterventionRule()
    throttle: dict | None = None


@dataclass(frozen=True)
class RunSpec:
    """One run, picklable for a worker process: a model on a world under a condition, with
    ``seed``, driven as ``options`` say (its ``seeds`` unused here)."""

    world: WorldSpec
    model: str
    condition: str
    seed: int = 0
    options: PilotEvalOptions = PilotEvalOptions()
    held_out: bool | None = None
    expert_speed_mps: float | None = None
    model_source: str | None = None  # the URL ``model`` was fetched from, for other machines


def make_throttle(spec: dict | None, robot_max_speed: float, default_speed: float) -> Any:
    """A throttle policy (control.throttle) for steering-only models from ``{"policy": NAME,
    ...its arguments}``; None, or a constant without a value: the expert's cruise throttle
    (``default_speed`` m/s over the robot's ``robot_max_speed``)."""
    from edgedrive.control.throttle import make_throttle_policy

    spec = dict(spec or {"policy": "constant"})
    name = spec.pop("policy", "constant")
    if name == "constant":
        spec.setdefault("value", default_speed / robot_max_speed)
    return make_throttle_policy(name, **spec)


def run_one(spec: RunSpec) -> PilotRunResult:
    """Build the simulator and the pilot of ``spec`` and drive it (in a worker process or a
    Ray task; on a machine without the model file, it is fetched from ``model_source``)."""
    from dataclasses import replace

    import cv2

    from edgedrive.storage.paths import local_copy

    cv2.setNumThreads(1)
    spec = replace(spec, model=local_copy(spec.model, spec.model_source))
    o = spec.options
    sim = Simulator(
        spec.world, robot=o.robot, camera=o.camera, condition=spec.condition, seed=spec.seed
    )
    expert = make_expert(sim, o.speed)
    throttle = None
    if spec.model not in STAND_INS:
        throttle = make_throttle(o.throttle, sim.robot_spec.max_speed, expert.speed)
    pilot = make_pilot(spec.model, sim, seed=spec.seed, speed=o.speed, throttle=throttle)
    return drive(
        sim,
        pilot,
        laps=o.laps,
        rule=o.rule,
        expert=expert,
        model_name=Path(spec.model).name,
        seed=spec.seed,
        held_out=spec.held_out,
        expert_speed_mps=spec.expert_speed_mps,
    )


def aggregate(results: Sequence[PilotRunResult], penalty_s: float = 6.0) -> dict:
    """The figures over several runs: sums, the autonomy over the total time, cross-track
    statistics over every pilot-driven frame of every run."""
    if not results:
        raise ValueError("aggregate: no runs")
    cte = np.concatenate([r.pilot_cte_m for r in results if r.pilot_cte_m is not None]) * 100
    elapsed = sum(r.elapsed_s for r in results)
    n_int = sum(r.interventions for r in results)
    ratios = [r.speed_ratio for r in results if r.speed_ratio is not None]
    return {
        "runs": len(results),
        "laps_target": sum(r.laps_target for r in results),
        "laps_driven": sum(r.laps_driven for r in results),
        "laps_completed": sum(r.laps_completed for r in results),
        "interventions": n_int,
        "expert_time_s": sum(r.expert_time_s for r in results),
        "elapsed_s": elapsed,
        "autonomy_pct": _autonomy(n_int, elapsed, penalty_s),
        "cte_mean_cm": float(cte.mean()) if len(cte) else math.nan,
        "cte_p95_cm": float(np.percentile(cte, 95)) if len(cte) else math.nan,
        "cte_max_cm": float(cte.max()) if len(cte) else math.nan,
        "mean_speed_mps": float(np.mean([r.mean_speed_mps for r in results])),
        "speed_ratio": float(np.mean(ratios)) if ratios else None,
        "nan_commands": sum(r.nan_commands for r in results),
    }


def check_pilot_model(model: str, flag: str = "--model") -> None:
    """Refuse a missing or non-ONNX pilot before any driving (stand-in names pass)."""
    if model in STAND_INS:
        return
    from edgedrive.perception.onnx import check_model_file

    if not Path(model).is_file():
        raise FileNotFoundError(f"{flag} {model}: no such ONNX file (or use 'expert')")
    run = Path(model).parent
    check_model_file(
        model, flag, expect="pilot", export=f"`edgedrive export pilot --run {run} --out {run}/onnx`"
    )


def held_out_for(model: str, condition: str) -> bool | None:
    """Whether ``condition`` is one ``model`` was not trained under (its ONNX metadata)."""
    if model in STAND_INS:
        return None
    from edgedrive.eval.line_eval import train_conditions

    trained = train_conditions(model)
    return None if trained is None else condition not in trained


def evaluate_pilots(
    models: Sequence[str],
    worlds: Sequence[WorldSpec | str | Path],
    conditions: Sequence[str],
    out: str | Path,
    options: PilotEvalOptions = PilotEvalOptions(),
    *,
    placement: Placement = LOCAL,
    progress: bool = True,
    labels: dict[str, str] | None = None,
    model_sources: dict[str, str] | None = None,
) -> dict:
    """Every (model, world, condition, seed) run, driven as ``options`` say; writes report.json
    and trajectories.png under ``out`` and returns the report (runs, and the aggregate per
    model and world).

    Every name and file is checked before the first run. ``labels`` names models in the
    report (default: the file name). Runs go where ``placement`` says: one after another
    (``jobs`` 1), on ``jobs`` processes, or as Ray tasks (``engine="ray"``), with the same
    figures on each (:func:`edgedrive.episodes.iter_episodes`); ``model_sources`` maps a model's
    local path to the URL it came from, for tasks on other machines.
    """
    from edgedrive.sim.conditions import get_condition

    o = options
    specs = [w if isinstance(w, WorldSpec) else load_world(w) for w in worlds]
    for m in models:
        check_pilot_model(m)
    for c in conditions:
        get_condition(c)
    for w in specs:
        if not w.path.closed:
            raise UserError(f"world {w.name!r}: pilot laps need a closed line")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ref = {w.name: expert_reference_speed(w, o.robot, o.speed, laps=1) for w in specs}
    runs = [
        RunSpec(
            world=w, model=m, condition=c, seed=s, options=o, held_out=held_out_for(m, c),
            expert_speed_mps=ref[w.name], model_source=(model_sources or {}).get(m),
        )
        for m in models for w in specs for c in conditions for s in o.seeds
    ]  # fmt: skip
    t0 = time.perf_counter()
    results: list[PilotRunResult] = []
    for r in iter_episodes(run_one, runs, placement):
        if labels:
            r.model = labels.get(r.model, r.model)
        results.append(r)
        if progress:
            print(format_run(r), file=sys.stdout, flush=True)
    report = build_report(results, o.rule)
    report["meta"] = {
        "laps": o.laps,
        "seeds": list(o.seeds),
        "robot": o.robot,
        "camera": o.camera,
        "speed": o.speed,
        "throttle": o.throttle,
        "wall_time_s": time.perf_counter() - t0,
        **({"engine": placement.engine} if placement.engine != "local" else {}),
    }
    (out / "report.json").write_text(json.dumps(report, indent=2, default=_json_default))
    write_trajectories(out / "trajectories.png", results)
    return report


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def build_report(results: Sequence[PilotRunResult], rule: InterventionRule) -> dict:
    """report.json's body: every run, and the aggregate per (model, world) and per model."""
    by_mw: dict[tuple[str, str], list[PilotRunResult]] = {}
    by_m: dict[str, list[PilotRunResult]] = {}
    for r in results:
        by_mw.setdefault((r.model, r.world), []).append(r)
        by_m.setdefault(r.model, []).append(r)
    return {
        "runs": [r.to_dict() for r in results],
        "by_model_world": [
            {"model": m, "world": w, **aggregate(rs, rule.penalty_s)}
            for (m, w), rs in by_mw.items()
        ],
        "by_model": [{"model": m, **aggregate(rs, rule.penalty_s)} for m, rs in by_m.items()],
        "rule": rule.to_dict(),
    }


def format_run(r: PilotRunResult) -> str:
    """One line of a run's figures."""
    ratio = f"{100 * r.speed_ratio:4.0f}%" if r.speed_ratio is not None else "  - "
    return (
        f"{r.world:11s} {r.model:22s} {r.condition:10s} seed {r.seed:<3d} laps "
        f"{r.laps_completed}/{r.laps_target}  cte mean {r.cte_mean_cm:4.1f} cm P95 "
        f"{r.cte_p95_cm:4.1f} max {r.cte_max_cm:5.1f}  interventions {r.interventions} "
        f"autonomy {r.autonomy_pct:6.1f}%  speed {r.mean_speed_mps:.2f} m/s ({ratio} of expert)"
        f"  NaN {r.nan_commands}"
    )


PILOT_COLOR = (0, 160, 0)  # BGR: green where the pilot drove
EXPERT_COLOR = (0, 140, 255)  # orange where the expert drove
TAKEOVER_COLOR = (0, 0, 255)  # red crosses: the take-overs


def topdown_run(r: PilotRunResult, px_per_m: float = 80.0) -> np.ndarray:
    """The driven path on the world's map: green pilot, orange expert, red take-overs."""
    from edgedrive.sim.topdown import draw_topdown

    if r.world_spec is None:
        raise ValueError(f"run {r.world}/{r.model}/{r.condition}: no world_spec to draw")
    tr = np.asarray(r.trajectory, dtype=np.float64).reshape(-1, 3)
    xy, by_expert = tr[:, :2], tr[:, 2] > 0
    pilot_xy, expert_xy = xy.copy(), xy.copy()
    # Each track keeps its own frames plus the first of the other's, so the pieces join.
    pilot_xy[by_expert & ~np.roll(~by_expert, 1)] = np.nan
    expert_xy[~by_expert & ~np.roll(by_expert, 1)] = np.nan
    markers = [(np.array([k[1], k[2]]), TAKEOVER_COLOR) for k in r.takeovers]
    title = (
        f"{r.model} / {r.condition}: {r.laps_completed}/{r.laps_target} laps, "
        f"{r.interventions} interventions, autonomy {r.autonomy_pct:.1f}%"
    )
    return draw_topdown(
        r.world_spec,
        [("pilot", pilot_xy, PILOT_COLOR), ("expert (take-over)", expert_xy, EXPERT_COLOR)],
        px_per_m=px_per_m,
        title=title,
        markers=markers,
    )


def write_trajectories(path: Path, results: Sequence[PilotRunResult]) -> None:
    """A contact sheet of every run's top-down plot (take-overs marked)."""
    from edgedrive.media import contact_sheet, write_png

    tiles = [(f"{r.world} {r.condition} {r.model} s{r.seed}", topdown_run(r)) for r in results]
    if tiles:
        write_png(path, contact_sheet(tiles, columns=min(len(tiles), 4), width=400))
