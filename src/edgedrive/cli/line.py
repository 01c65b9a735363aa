"""Line-following verbs: ``train line``, ``export line``, ``eval`` (closed loop) and ``check model``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgedrive.cli.common import (
    COUNT,
    POSITIVE_INT,
    SEED_HELP,
    add_config_file,
    add_require,
    check_require,
    config_arg,
    config_from_args,
    fetch_models,
    group,
    local_outputs,
    number,
    print_verdict,
    split_list,
    verb,
)
from edgedrive.cli.engine import placement_of
from edgedrive.learn.configs import LINE_AUGMENT_ALIASES, LINE_AUGMENTS, LINE_LOSSES

DEFAULT_WORLD = "test_track"  # closed-loop eval line's world when --world is not given


def _cmd_train_line(a: argparse.Namespace) -> int:
    from edgedrive.cli.weights import with_local_weights
    from edgedrive.learn.configs import TrainLineConfig
    from edgedrive.learn.runtime import configure_threads

    cfg = with_local_weights(config_from_args(TrainLineConfig, a))  # --weights may be a URL
    configure_threads()  # before torch is imported
    from edgedrive.learn.line.train import train_line
    from edgedrive.storage.paths import input_dataset, training_output

    # --data and --out may be s3:// or gs:// URLs; under torchrun rank 0 alone uploads.
    with training_output(a.out) as out:
        m = train_line(input_dataset(a.data), out, cfg)
    if not m:
        return 0  # a torchrun worker other than rank 0: rank 0 reports
    b = m["best"]
    print(
        f"best epoch {m['best_epoch']} (lowest val P95): val error mean {b['val_px_mean']:.1f} px, P95 "
        f"{b['val_px_p95']:.1f} px (960-px frame); wrote {a.out}/model.pt, metrics.json, loss.png, "
        "config.yaml"
    )
    return 0


def _cmd_export_line(a: argparse.Namespace) -> int:
    from edgedrive.learn.export_steps import export_line_model
    from edgedrive.learn.latency import format_latency_table
    from edgedrive.storage.files import output_file
    from edgedrive.storage.paths import input_dataset, input_file

    # --checkpoint, --data and --out may be s3:// or gs:// URLs: a remote --out's folder
    # (the ONNX file, the INT8 one, x3/) is written locally, then uploaded; a folder that
    # already holds an upload (the run's own) is refused, as its manifest would be replaced.
    checkpoint = input_file(a.checkpoint)
    data = input_dataset(a.data) if a.data is not None else None
    with output_file(a.out) as out:
        r = export_line_model(
            checkpoint, out, data=data, int8=a.int8, opset=a.opset,
            per_channel=a.per_channel, weight_bits=a.weight_bits, x3=a.x3,
        )  # fmt: skip
    shown = _shown(a.out, out)
    print(f"wrote {shown(r.fp32)} (opset {a.opset}, input 'input', output 'output')")
    if r.int8 is not None:
        rep = r.int8_report
        print(
            f"wrote {shown(r.int8)}: drift mean {rep.mean_px:.2f} px, P95 {rep.p95_px:.2f} px "
            f"over {rep.n_gate} val images"
        )
    if r.int8_rejected:
        print(f"edgedrive export: {r.int8_rejected}", file=sys.stderr)
    if r.x3_dir is not None:
        print(
            f"wrote the X3 toolchain files under {shown(r.x3_dir)} (not runnable here: needs "
            "the vendor docker)"
        )
    print(format_latency_table(r.latency))
    return 1 if r.int8_rejected else 0


def _shown(arg: str, local: Path):
    """A written file's name as the user gave it: under a remote --out, its URL."""
    from edgedrive.storage.files import parent_url
    from edgedrive.storage.urls import is_remote

    if not is_remote(arg):
        return str
    folder = parent_url(arg)[0]
    return lambda p: f"{folder}/{Path(p).relative_to(local.parent).as_posix()}"


def _export_outputs(a: argparse.Namespace) -> list[Path]:
    """What `export line` writes: the ONNX file, the INT8 one beside it, the X3 folder (a
    remote --out is staged and uploaded only when the export succeeds)."""
    if not local_outputs(a):
        return []
    out = Path(a.out)
    return [out, out.with_name(out.stem + ".int8.onnx"), out.parent / "x3"]


def _cmd_eval_offline(a: argparse.Namespace) -> int:
    from edgedrive.eval.line_offline import (
        LINE_OFFLINE_METRICS,
        THRESHOLD,
        format_lines,
        score_offline,
        verdict_values,
    )
    from edgedrive.storage.paths import input_dataset, output_folder

    check_require(a, LINE_OFFLINE_METRICS, "eval line --data (offline)")
    models, _ = fetch_models(a.model, {THRESHOLD})
    with output_folder(a.out) as out:
        rep = score_offline(
            models, input_dataset(a.data), out, split=a.split, camera=a.camera,
            threshold=a.threshold, worst=a.worst,
        )  # fmt: skip
    for line in format_lines(rep):
        print(line)
    print(f"wrote {a.out}/results.json, predictions_*.csv and worst_*.png")
    return print_verdict(verdict_values(rep), a, LINE_OFFLINE_METRICS)


def _cmd_eval(a: argparse.Namespace) -> int:
    from edgedrive.errors import UserError

    if a.data is not None:
        if a.world is not None:
            raise UserError(
                "--data and --world: give one; --data scores the model on a dataset's "
                "labelled frames, --world drives it in the simulator"
            )
        return _cmd_eval_offline(a)
    from edgedrive.eval.line_eval import THRESHOLD, evaluate
    from edgedrive.eval.require import LINE_METRICS
    from edgedrive.storage.paths import output_folder

    check_require(a, LINE_METRICS, "closed-loop eval line")
    # Models and --out may be s3:// or gs:// URLs: models fetched (hash-checked), the report
    # folder written locally and uploaded at the end.
    models, sources = fetch_models(a.model, {THRESHOLD})
    with output_folder(a.out) as out:
        results = evaluate(
            split_list(a.world or DEFAULT_WORLD),
            models,
            split_list(a.conditions),
            split_list(a.controller),
            out,
            laps=a.laps,
            seed=a.seed,
            placement=placement_of(a),
            model_sources=sources,
        )

    ok = sum(r.laps_completed for r in results)
    total = sum(r.laps_attempted for r in results)
    print(f"{ok}/{total} laps completed; wrote {a.out}/results.json and trajectories.png")
    values = {
        "laps": ok / total if total else None,
        "cte_mean_cm": max((100 * r.mean_cross_track_error_m for r in results), default=None),
        "cte_max_cm": max((100 * r.max_cross_track_error_m for r in results), default=None),
    }
    return print_verdict(values, a, LINE_METRICS)


def _cmd_check_model(a: argparse.Namespace) -> int:
    from edgedrive.perception.onnx import check_model_file, open_session
    from edgedrive.perception.selfcheck import cpu_description, run_reference, stored_reference
    from edgedrive.storage.paths import input_file

    a.model = str(input_file(a.model))  # an s3:// or gs:// model fetched, hash-checked
    # Any kind (line, pilot, signs): the stored reference says how to run and compare it.
    check_model_file(
        a.model, flag="model", export="`edgedrive export line|pilot|signs` (see its --help)"
    )
    session = open_session(a.model, threads=a.threads)
    ref = stored_reference(session, str(a.model))
    if ref is None:
        print(
            f"{a.model}: no self-check reference stored (exported before the self-check, or not "
            f"by edgedrive), so nothing to compare on this CPU ({cpu_description()})"
        )
        return 0
    result = run_reference(session, ref)
    print(result.describe(str(a.model)))
    return 0 if result.passed else 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    # -- train -------------------------------------------------------------------------------
    train = group(sub, "train")
    s = verb(
        train,
        "line",
        "train the line-point regressor (the OriginBot line follower)",
        "edgedrive train line --data runs/ds --epochs 15 --hflip --out runs/line\n"
        "edgedrive train line --data s3://fleet/ds --out s3://models/line",
        description="Train a line-point model on a line dataset's train split and keep the "
        "epoch with the lowest val P95 error (px in the 960-px frame, the figure reported). "
        "Writes model.pt, metrics.json, loss.png and config.yaml under --out.",
    )
    from edgedrive.learn.configs import TrainLineConfig

    C = TrainLineConfig
    s.add_argument(
        "--data", required=True, help="a line dataset (`edgedrive dataset build` or `import`)"
    )
    s.add_argument("--out", required=True, help="output folder for model.pt, metrics.json")
    add_config_file(s, C)
    config_arg(
        s,
        C,
        "model",
        "--model",
        help="fast (linecnn at 160x64, the demo's) or resnet18 (the OriginBot write-up's, "
        "224x224; older name: seed)",
    )
    config_arg(s, C, "epochs", "--epochs", type=POSITIVE_INT, help="passes over the train split")
    config_arg(s, C, "batch_size", "--batch-size", type=POSITIVE_INT, help="images per step")
    config_arg(s, C, "lr", "--lr", type=number(float, 0.0, above=True), help="Adam learning rate")
    config_arg(
        s,
        C,
        "lr_schedule",
        "--lr-schedule",
        choices=["constant", "cosine"],
        help="constant (the OriginBot write-up's) or a cosine decay to 0 over the run",
    )
    config_arg(
        s,
        C,
        "hflip",
        "--hflip",
        action="store_true",
        help="random horizontal flip, the label x mirrored",
    )
    config_arg(
        s,
        C,
        "augment",
        "--augment",
        choices=[*LINE_AUGMENTS, *LINE_AUGMENT_ALIASES],
        help="originbot (older name: seed): ColorJitter(0.3, 0.3, 0.3, 0.3); wide: brightness "
        "0.25-1.9, contrast 0.5-1.5",
    )
    config_arg(
        s,
        C,
        "loss",
        "--loss",
        choices=list(LINE_LOSSES),
        help="training loss on the normalized point (mse is the OriginBot write-up's; smooth_l1 is "
        "less pulled by the few frames whose line leaves at the image edge)",
    )
    config_arg(
        s,
        C,
        "weights",
        "--weights",
        help="ResNet18 state-dict file to start from, local or an s3://, gs:// URL; nothing "
        "else is downloaded (none: random initialization)",
    )
    config_arg(
        s,
        C,
        "workers",
        "--workers",
        type=COUNT,
        help="DataLoader worker processes (0: load in the training process)",
    )
    config_arg(s, C, "seed", "--seed", type=COUNT, help="random seed of initialization and order")
    config_arg(
        s, C, "device", "--device", help="torch device, e.g. cpu or cuda (none: CUDA when present)"
    )
    s.set_defaults(func=_cmd_train_line)

    # -- export ------------------------------------------------------------------------------
    export = group(sub, "export")
    s = verb(
        export,
        "line",
        "export a line checkpoint to ONNX (opset 11 by default), INT8 through the accuracy gate",
        "edgedrive export line --checkpoint runs/line/model.pt --out runs/line/model.onnx "
        "--int8 --data runs/ds\n"
        "edgedrive export line --checkpoint s3://models/line/model.pt --int8 --data "
        "s3://fleet/ds --out s3://models/line-onnx/model.onnx",
    )
    s.add_argument(
        "--checkpoint",
        required=True,
        help="model.pt from `edgedrive train line` (a path, or an s3://, gs:// URL in a run "
        "folder that train line uploaded)",
    )
    s.add_argument(
        "--out",
        required=True,
        help="model.onnx path or URL; INT8 goes beside it as .int8.onnx (a URL's folder is "
        "uploaded when the export ends)",
    )
    s.add_argument(
        "--opset",
        type=number(int, 7),
        default=11,
        help="ONNX opset (11 is what the X3 board's toolchain reads)",
    )
    s.add_argument("--int8", action="store_true", help="also write the INT8 model (static QDQ)")
    s.add_argument(
        "--per-channel", action="store_true", help="per-channel INT8 (quantizes an opset-13 copy)"
    )
    s.add_argument(
        "--weight-bits",
        type=int,
        choices=(7, 8),
        default=7,
        help="INT8 weight range: 7 gives the same integer sums on every CPU's kernels; "
        "8 saturates on x86 CPUs without VNNI (docs/models.md)",
    )
    s.add_argument(
        "--data",
        default=None,
        help="dataset (or its s3://, gs:// URL) for calibration (train split) and the gate (val "
        "split); needed by --int8 and --x3 (default: none)",
    )
    s.add_argument(
        "--x3",
        action="store_true",
        help="also write the X3 board's hb_mapper config and calibration",
    )
    s.set_defaults(func=_cmd_export_line, outputs=_export_outputs)

    # -- eval --------------------------------------------------------------------------------
    s = verb(
        group(sub, "eval"),
        "line",
        "closed-loop line following in the simulator, scored against ground truth; or, with "
        "--data, a line model on a dataset's labelled frames",
        "edgedrive eval line --model runs/line/model.int8.onnx,threshold --conditions dim,bright "
        "--laps 3 --out runs/eval\n"
        "edgedrive eval line --model s3://models/line-onnx/model.int8.onnx --conditions dim,bright "
        "--engine ray --out s3://models/eval1\n"
        "edgedrive eval line --model runs/line/model.onnx --data runs/real_ds --split all "
        "--require px_p95=40 --out runs/eval_real",
        description="Drive every (world, model, condition, controller) combination for --laps laps "
        "and write results.json, trajectories.png and a camera GIF with the predicted (red) and "
        "true (green) line points. A lap fails beyond 0.15 m from the line or after 5 s without "
        "progress; the next lap then starts from a reset pose. Every name and file is checked "
        "before the first run. With --data DATASET it scores the model offline instead, frame "
        "by frame on a line dataset's labelled frames (real or simulated): mean, P95 and max "
        "error in px of the 960-px frame, per session and per condition, beside the threshold "
        "baseline, the worst frames drawn in worst_*.png; frames without a label or unreadable "
        "are counted, never dropped (results.json, predictions_*.csv; docs/line_eval.md).",
    )
    s.add_argument(
        "--world",
        default=None,
        help=f"world name(s) or YAML file(s), comma-separated (see `edgedrive worlds`) "
        f"(default: {DEFAULT_WORLD}; not with --data)",
    )
    s.add_argument(
        "--model",
        required=True,
        help="ONNX model file(s) (or s3://, gs:// URLs) from `edgedrive export line`, or "
        "'threshold' for the tuned baseline; comma-separated",
    )
    s.add_argument(
        "--laps", type=POSITIVE_INT, default=10, help="lap attempts per run (integer >= 1)"
    )
    s.add_argument(
        "--conditions",
        default="nominal",
        help="comma-separated conditions (see `edgedrive worlds`)",
    )
    s.add_argument(
        "--controller",
        default="pursuit",
        help="originbot_x3, pd, pursuit or a controller YAML file; comma-separated",
    )
    s.add_argument("--seed", type=COUNT, default=0, help=SEED_HELP)
    s.add_argument("--jobs", type=POSITIVE_INT, default=2, help="runs in parallel (processes)")
    from edgedrive.cli.engine import add_engine_flags

    add_engine_flags(s, "runs")
    s.add_argument("--out", default="runs/eval", help="output folder (or s3://, gs:// URL)")
    s.add_argument(
        "--data",
        default=None,
        metavar="DATASET",
        help="score offline on this line dataset (folder or URL; `dataset build`, the label "
        "app, `dataset import`) instead of driving the simulator; --laps, --conditions, "
        "--controller and the engine flags are then unused (default: none, closed loop)",
    )
    s.add_argument("--split", default="val",
                   help="--data: the split scored, train/val/test or all (default: val)")  # fmt: skip
    s.add_argument(
        "--camera",
        default="originbot_x3",
        help="--data: the camera profile (name or YAML) whose frames, or line crops, the "
        "images that are not the 960x224 crop are",
    )
    s.add_argument(
        "--threshold",
        type=number(float, 0.0, 255.0),
        default=None,
        help="--data: the threshold baseline's grey level (default: tuned with labels on the "
        "train split's frames, nominal light first)",
    )
    s.add_argument("--worst", type=COUNT, default=8,
                   help="--data: worst frames drawn per model (default: 8)")  # fmt: skip
    from edgedrive.eval.line_offline import LINE_OFFLINE_METRICS
    from edgedrive.eval.require import LINE_METRICS

    # One --require for both modes; a name of the other mode is refused when it runs.
    add_require(s, {**LINE_METRICS, **LINE_OFFLINE_METRICS})
    s.set_defaults(func=_cmd_eval, outputs=local_outputs)

    # -- check -------------------------------------------------------------------------------
    check = group(sub, "check")
    s = verb(
        check,
        "model",
        "rerun a line model's or pilot's stored reference frames on this CPU (the load-time "
        "self-check)",
        "edgedrive check model runs/line/model.int8.onnx",
        description="Rerun the reference frames that `edgedrive export line` (or `export pilot`) "
        "stored in the model, on this machine's CPU kernels, and compare the outputs (line "
        "points; a pilot's steering and throttle) with the exporting machine's. Exit 1 when "
        "they differ by more than the stored tolerance.",
    )
    s.add_argument("model", help="an ONNX line model, pilot or sign detector (FP32 or INT8)")
    s.add_argument("--threads", type=POSITIVE_INT, default=1, help="ONNX Runtime intra-op threads")
    s.set_defaults(func=_cmd_check_model)
