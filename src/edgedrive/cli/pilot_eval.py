"""Pilot verbs of issue 16's evaluation: ``eval pilot`` (closed loop with a safety driver;
with ``--data``, offline scores on recorded drives, ``eval.pilot_offline``),
``train pilot-dagger`` (DAgger rounds) and ``demo pilot`` (dispatched from cli/demo.py)."""

from __future__ import annotations

import argparse

from edgedrive.cli.common import (
    CONDITION_HELP,
    POSITIVE_INT,
    add_require,
    check_require,
    fetch_models,
    group,
    local_outputs,
    number,
    print_verdict,
    split_list,
    verb,
)
from edgedrive.cli.engine import placement_of

POSITIVE = number(float, 0.0, above=True)


def _seeds(text: str) -> list[int]:
    out = []
    for part in split_list(text):
        try:
            v = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"seeds: expected integers >= 0, got {part!r}"
            ) from None
        if v < 0:
            raise argparse.ArgumentTypeError(f"seeds: expected integers >= 0, got {v}")
        out.append(v)
    if not out:
        raise argparse.ArgumentTypeError("seeds: expected at least one integer")
    return out


def _rule(a: argparse.Namespace):
    from edgedrive.errors import UserError
    from edgedrive.eval.interventions import InterventionRule

    try:
        return InterventionRule(
            take_over_m=a.take_over, hand_back_m=a.hand_back, hand_back_s=a.hand_back_time
        )
    except ValueError as err:
        raise UserError(f"--take-over/--hand-back: {err}") from None


def _throttle(a: argparse.Namespace) -> dict | None:
    if a.throttle == "constant":
        return {"policy": "constant", **({"value": a.throttle_value} if a.throttle_value else {})}
    return {"policy": "curvature", "max_throttle": a.throttle_max, "min_throttle": a.throttle_min}


def _cmd_eval_pilot_offline(a: argparse.Namespace) -> int:
    from edgedrive.errors import UserError
    from edgedrive.eval.pilot_offline import (
        PILOT_OFFLINE_METRICS,
        format_lines,
        score_offline,
        verdict_values,
    )
    from edgedrive.storage.paths import input_dataset, output_folder

    check_require(a, PILOT_OFFLINE_METRICS, "eval pilot --data (offline)")
    if any(m in ("expert", "wander") for m in split_list(a.model)):
        raise UserError("--model expert/wander drive the simulator; --data scores ONNX files")
    models, _ = fetch_models(a.model, ())
    with output_folder(a.out) as out:
        rep = score_offline(
            models, input_dataset(a.data), out, split=a.split, window=a.window, worst=a.worst
        )
    for line in format_lines(rep):
        print(line)
    print(f"wrote {a.out}/report.json, predictions_*.csv and worst_*.png")
    return print_verdict(verdict_values(rep), a, PILOT_OFFLINE_METRICS)


def _cmd_eval_pilot(a: argparse.Namespace) -> int:
    from edgedrive.eval.pilot_eval import STAND_INS, PilotEvalOptions, evaluate_pilots
    from edgedrive.eval.require import PILOT_METRICS

    if a.data is not None:
        return _cmd_eval_pilot_offline(a)
    check_require(a, PILOT_METRICS, "closed-loop eval pilot")
    from edgedrive.storage.paths import output_folder

    # Models and --out may be s3:// or gs:// URLs: models fetched (hash-checked), the report
    # folder written locally and uploaded at the end.
    models, sources = fetch_models(a.model, STAND_INS)
    with output_folder(a.out) as out:
        rep = evaluate_pilots(
            models,
            split_list(a.world),
            split_list(a.condition),
            out,
            PilotEvalOptions(
                seeds=a.seeds,
                laps=a.laps,
                robot=a.robot,
                camera=a.camera,
                speed=a.speed,
                rule=_rule(a),
                throttle=_throttle(a),
            ),
            placement=placement_of(a),
            model_sources=sources,
        )
    for m in rep["by_model"]:
        print(
            f"{m['model']}: {m['laps_completed']}/{m['laps_target']} laps without take-over, "
            f"{m['interventions']} interventions, autonomy {m['autonomy_pct']:.1f}%, cte mean "
            f"{m['cte_mean_cm']:.1f} cm P95 {m['cte_p95_cm']:.1f} cm, speed "
            + (f"{100 * m['speed_ratio']:.0f}% of the expert's" if m["speed_ratio"] else "-")
        )
    print(f"wrote {a.out}/report.json and trajectories.png")
    by = rep["by_model"]

    def worst(key: str, higher_is_better: bool) -> float | None:
        vals = [float(m[key]) for m in by if m.get(key) is not None]
        return (min if higher_is_better else max)(vals) if vals else None

    laps = [m["laps_completed"] / m["laps_target"] for m in by if m["laps_target"]]
    values = {"laps": min(laps) if laps else None}
    values.update(
        {k: worst(k, m.higher_is_better) for k, m in PILOT_METRICS.items() if k != "laps"}
    )
    return print_verdict(values, a, PILOT_METRICS)


def _add_eval_flags(s: argparse.ArgumentParser) -> None:
    """The closed-loop flags shared by ``eval pilot`` and ``train pilot-dagger``."""
    s.add_argument("--robot", default="donkey",
                   help="robot: a name (see `edgedrive worlds`), a YAML file or URL")  # fmt: skip
    s.add_argument("--camera", default="donkey_160x120",
                   help="camera profile of the robot: a name, a YAML file or URL")  # fmt: skip
    s.add_argument(
        "--speed",
        type=POSITIVE,
        default=None,
        help="the expert's cruise speed in m/s, for take-overs and the reference speed "
        "(default: the expert's, 0.25)",
    )
    s.add_argument(
        "--take-over",
        type=POSITIVE,
        default=0.15,
        help="the expert takes over beyond this cross-track error, m",
    )
    s.add_argument(
        "--hand-back",
        type=POSITIVE,
        default=0.05,
        help="... and hands back once within this many m ...",
    )
    s.add_argument("--hand-back-time", type=POSITIVE, default=1.0, help="... for this many s")
    s.add_argument(
        "--throttle",
        choices=["constant", "curvature"],
        default="constant",
        help="throttle for steering-only models (a model that predicts throttle uses its own)",
    )
    s.add_argument(
        "--throttle-value",
        type=number(float, 0.0, 1.0, above=True),
        default=None,
        help="constant throttle, normalised (default: the expert's cruise speed / max speed)",
    )
    s.add_argument("--throttle-max", type=number(float, 0.0, 1.0), default=0.15,
                   help="curvature throttle at straight steering")  # fmt: skip
    s.add_argument("--throttle-min", type=number(float, 0.0, 1.0), default=0.08,
                   help="curvature throttle at full lock")  # fmt: skip
    s.add_argument("--jobs", type=POSITIVE_INT, default=2, help="runs in parallel (processes)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    # -- eval pilot --------------------------------------------------------------------------
    s = verb(
        group(sub, "eval"),
        "pilot",
        "closed-loop pilot driving with a safety driver: laps, cross-track, interventions, "
        "autonomy",
        "edgedrive eval pilot --model runs/pilot/pilot.int8.onnx --world test_track "
        "--condition dim,bright --laps 10 --out runs/eval_pilot\n"
        "edgedrive eval pilot --model expert --world oval --laps 2 --out runs/eval_expert\n"
        "edgedrive eval pilot --model s3://fleet/runs/pilot-onnx/pilot.int8.onnx --seeds 0,1,2,3 "
        "--engine ray --out s3://models/eval_pilot\n"
        "edgedrive eval pilot --model runs/pilot/pilot.onnx --data runs/donkey "
        "--require steering_mae=0.2 --out runs/eval_pilot_real",
        description="Drive the simulator with a pilot model (frames -> PilotDriver -> car "
        "command; steering-only models get their throttle from --throttle). The expert takes "
        "over beyond --take-over m from the line or after a 3 s stall and hands back after "
        "--hand-back-time s within --hand-back m; each take-over is an intervention. Reports "
        "per run and aggregated: laps without take-over, cross-track error (mean, P95, max, "
        "cm), mean speed against the expert's, interventions, time under expert control, NaN "
        "outputs (each answered with a stop) and NVIDIA's autonomy score, (1 - interventions "
        "x 6 s / elapsed s) x 100. Writes report.json and trajectories.png (green: pilot, "
        "orange: expert, red crosses: take-overs). 'expert' and 'wander' are stand-in pilots. "
        "With --data DATASET it scores the model offline instead, on recorded drives (real or "
        "simulated): steering and throttle MAE, P95, sign agreement, beside the constant (mean "
        "command) baseline, per session, with the worst stretches plotted (report.json, "
        "predictions_*.csv, worst_*.png; docs/pilot_eval.md).",
    )
    s.add_argument(
        "--model",
        required=True,
        help="pilot ONNX file(s) (or s3://, gs:// URLs) from `edgedrive export pilot`, or "
        "expert/wander; comma-separated",
    )
    s.add_argument(
        "--world", default="test_track", help="world name(s) or YAML file(s), comma-separated"
    )
    s.add_argument("--condition", default="nominal", help=CONDITION_HELP + "; comma-separated")
    s.add_argument("--laps", type=POSITIVE_INT, default=10, help="laps per run (integer >= 1)")
    s.add_argument(
        "--seeds",
        type=_seeds,
        default=[0],
        help="comma-separated simulator seeds, one run each (default: 0)",
    )
    _add_eval_flags(s)
    from edgedrive.cli.engine import add_engine_flags

    add_engine_flags(s, "runs")
    s.add_argument("--out", default="runs/eval_pilot", help="output folder (or s3://, gs:// URL)")
    s.add_argument(
        "--data",
        default=None,
        metavar="DATASET",
        help="score offline on this drive dataset (folder or URL) instead of driving the "
        "simulator; --world, --condition, --laps and the closed-loop flags are then unused "
        "(default: none, closed loop)",
    )
    s.add_argument("--split", default="val",
                   help="--data: the split scored, train/val/test or all (default: val)")  # fmt: skip
    s.add_argument("--window", type=POSITIVE_INT, default=20,
                   help="--data: frames of a worst stretch (default: 20, 1 s at 20 Hz)")  # fmt: skip
    s.add_argument("--worst", type=number(int, 0), default=4,
                   help="--data: worst stretches listed and plotted (default: 4)")  # fmt: skip
    from edgedrive.eval.pilot_offline import PILOT_OFFLINE_METRICS
    from edgedrive.eval.require import PILOT_METRICS

    # One --require for both modes; a name of the other mode is refused when it runs.
    add_require(s, {**PILOT_METRICS, **PILOT_OFFLINE_METRICS})
    s.set_defaults(func=_cmd_eval_pilot, outputs=local_outputs)
    register_dagger(sub)


def run_demo_pilot(a: argparse.Namespace) -> int:
    """``edgedrive demo pilot`` (dispatched from cli/demo.py): its --out, --quick, --laps,
    --jobs and --seed."""
    import dataclasses

    from edgedrive.pipelines.pilot_demo import PILOT_QUICK, PilotDemoPlan, run_pilot_demo

    plan = PILOT_QUICK if a.quick else PilotDemoPlan()
    if a.laps is not None:
        plan = dataclasses.replace(plan, laps=a.laps)
    out = a.out if a.out != "runs/demo" else "runs/demo_pilot"
    run_pilot_demo(out, plan=plan, jobs=a.jobs, seed=a.seed)
    return 0


def _fetched(value: str) -> str:
    """A world, robot or camera argument: an s3:// or gs:// YAML file fetched once, up front
    (hash-checked), so that a missing object stops the run before its first round and the
    rollout processes read a local copy; names and local paths as given."""
    from edgedrive.storage.paths import input_file
    from edgedrive.storage.urls import is_remote

    return str(input_file(value)) if is_remote(value) else value


def _cmd_dagger(a: argparse.Namespace) -> int:
    from edgedrive.cli.weights import with_local_weights
    from edgedrive.learn.pilot.config import TrainPilotConfig
    from edgedrive.pipelines.dagger import DaggerPlan, format_iteration, run_dagger
    from edgedrive.runconfig import build_config
    from edgedrive.storage.paths import input_dataset, input_file, output_folder

    given = {"outputs": tuple(split_list(a.pilot_outputs)), "arch": a.arch}
    if a.epochs is not None:
        given["epochs"] = a.epochs
    cfg = with_local_weights(build_config(TrainPilotConfig, a.config, given))
    # Inputs may be s3:// or gs:// URLs, read once into the local cache. --out is written
    # round by round into a staging folder and uploaded when the last round ends; a failed or
    # interrupted run keeps that folder, with the `storage push` that uploads it.
    data = [str(input_dataset(d)) for d in a.data or []]
    model = str(input_file(a.model)) if a.model is not None else None
    plan = DaggerPlan(
        iterations=a.iterations,
        rollout_worlds=tuple(_fetched(w) for w in split_list(a.world)),
        rollout_conditions=tuple(split_list(a.condition)),
        rollout_seeds=tuple(a.seeds),
        rollout_laps=a.rollout_laps,
        every=a.every,
        eval_worlds=tuple(_fetched(w) for w in split_list(a.eval_world)),
        eval_conditions=tuple(split_list(a.eval_condition)),
        eval_laps=a.eval_laps,
        robot=_fetched(a.robot),
        camera=_fetched(a.camera),
        speed=a.speed,
        rule=_rule(a),
        throttle=_throttle(a),
        jobs=a.jobs,
    )
    with output_folder(a.out, keep_on_failure=True) as out:
        s = run_dagger(
            data, cfg, out, plan, initial_model=model,
            train_conditions=tuple(split_list(a.train_conditions)) if a.train_conditions else (),
        )  # fmt: skip
    for row in s["iterations"]:
        print(format_iteration(row))
    print(f"wrote {a.out}/dagger.json, dagger.md, dagger.png and one folder per iteration")
    return 0


def register_dagger(sub: argparse._SubParsersAction) -> None:
    """``train pilot-dagger``: DAgger rounds on top of ``train pilot``'s training."""
    s = verb(
        group(sub, "train"),
        "pilot-dagger",
        "DAgger for a pilot: roll it out, the expert labels what it visits, retrain, evaluate",
        "edgedrive train pilot-dagger --data runs/drive --iterations 2 --world oval "
        "--condition nominal,dim --eval-world test_track --out runs/dagger\n"
        "edgedrive train pilot-dagger --model runs/pilot/pilot.onnx --data runs/drive "
        "--iterations 3 --out runs/dagger\n"
        "edgedrive train pilot-dagger --data s3://fleet/ds/drive --robot s3://fleet/cars/car.yaml "
        "--out s3://fleet/runs/dagger",
        description="Iteration 0 trains a pilot on the demonstrations (--data; or takes "
        "--model as it is). Each of --iterations then rolls the current pilot out on every "
        "--world x --condition x --seeds (the expert takes over beyond --take-over m so the "
        "episode goes on), labels every frame it visited with the expert's command into a "
        "new drive dataset (data/dagger<k>, training sessions), retrains from scratch on the "
        "demonstrations plus every DAgger set, exports ONNX and evaluates in closed loop. "
        "Writes dagger.json, dagger.md (autonomy and cross-track per iteration) and "
        "dagger.png. `train pilot --dagger K` runs the same with the default plan.",
    )
    s.add_argument(
        "--data",
        action="append",
        default=None,
        metavar="DATASET",
        help="drive dataset of demonstrations (its val sessions validate), a folder or an "
        "s3://, gs:// URL; repeat to aggregate (default: none, then --model is needed)",
    )
    s.add_argument(
        "--model",
        default=None,
        help="start from this pilot ONNX, a file or an s3://, gs:// URL (default: train one first)",
    )
    s.add_argument("--iterations", type=number(int, 0), default=2, help="DAgger iterations, K")
    s.add_argument("--config", default=None, metavar="FILE",
                   help="TrainPilotConfig YAML for every retraining (default: none)")  # fmt: skip
    s.add_argument("--arch", default="fast", help="pilot architecture (see `train pilot`)")
    s.add_argument("--outputs", dest="pilot_outputs", default="steering,throttle",
                   choices=["steering", "steering,throttle"], help="what the pilot predicts")  # fmt: skip
    s.add_argument("--epochs", type=POSITIVE_INT, default=None,
                   help="epochs per retraining (default: TrainPilotConfig's)")  # fmt: skip
    s.add_argument("--world", default="oval",
                   help="rollout world(s): names, YAML files or URLs, comma-separated")  # fmt: skip
    s.add_argument("--condition", default="nominal", help="rollout condition(s), comma-separated")
    s.add_argument("--seeds", type=_seeds, default=[1000], help="rollout simulator seeds")
    s.add_argument("--rollout-laps", type=POSITIVE_INT, default=1, help="laps per rollout")
    s.add_argument("--every", type=POSITIVE_INT, default=1, help="keep every n-th rollout frame")
    s.add_argument("--eval-world", default="oval",
                   help="evaluation world(s): names, YAML files or URLs, comma-separated")  # fmt: skip
    s.add_argument("--eval-condition", default="nominal", help="evaluation condition(s)")
    s.add_argument("--eval-laps", type=POSITIVE_INT, default=2, help="laps per evaluation run")
    s.add_argument("--train-conditions", default=None,
                   help="conditions the demonstrations were recorded under, stamped into each "
                   "model (default: the rollout conditions)")  # fmt: skip
    _add_eval_flags(s)
    s.add_argument("--out", required=True,
                   help="output folder (or s3://, gs:// URL: uploaded after the last round)")  # fmt: skip
    s.set_defaults(func=_cmd_dagger, outputs=local_outputs)
