"""Pilot verbs (the Donkey car's behaviour cloning): ``train pilot`` and ``export pilot``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgedrive.cli.common import (
    COUNT,
    POSITIVE_INT,
    add_config_file,
    config_arg,
    config_from_args,
    group,
    local_outputs,
    number,
    verb,
)
from edgedrive.errors import UserError
from edgedrive.learn.pilot.config import (
    PILOT_ARCH_ALIASES,
    PILOT_ARCHS,
    PILOT_LOSSES,
    TrainPilotConfig,
)


def data_with_weight(text: str) -> tuple[str, float | None]:
    """``--data PATH[:WEIGHT]``: the dataset and its sampling weight (None when not given). A
    path that exists as written, colon and all, is a path; a weight is a finite number > 0."""
    import math
    from pathlib import Path

    path, sep, tail = text.rpartition(":")
    if not sep or not path or "/" in tail or Path(text).exists():
        return text, None
    try:
        w = float(tail)
    except ValueError:
        return text, None
    if not (math.isfinite(w) and w > 0):
        raise UserError(f"--data {text}: the weight after ':' must be a number > 0, got {tail!r}")
    return path, w


def _cmd_train_pilot(a: argparse.Namespace) -> int:
    from edgedrive.learn.pilot.steps import train_pilot
    from edgedrive.runconfig import build_config

    if a.no_flip and a.flip_on:
        raise UserError("--flip and --no-flip: give one")
    if a.no_flip:
        a.flip = False
    if a.flip_on:
        a.flip = True
    if a.data:
        parsed = [data_with_weight(d) for d in a.data]
        a.data = [p for p, _ in parsed]
        if any(w is not None for _, w in parsed):
            a.data_weights = [1.0 if w is None else w for _, w in parsed]
    cfg = config_from_args(TrainPilotConfig, a)
    if a.pilot_outputs is not None:
        cfg = build_config(TrainPilotConfig, None, {**cfg.model_dump(), "outputs": a.pilot_outputs})
    from edgedrive.cli.weights import with_local_weights

    cfg = with_local_weights(cfg)  # --weights may be a URL
    if a.dagger:
        return _dagger(a, cfg)
    from edgedrive.storage.paths import training_output
    from edgedrive.storage.urls import is_remote

    if a.resume and is_remote(a.out):
        raise UserError(
            f"--resume with a URL --out ({a.out}): fetch the run with `edgedrive storage pull "
            f"{a.out} runs/NAME`, resume it there and push it back (a torchrun restart resumes "
            "by itself from the run's staging folder)"
        )
    # --data and --out may be s3:// or gs:// URLs; under torchrun rank 0 alone writes and uploads.
    with training_output(a.out) as out:
        m = train_pilot(cfg, out, resume=a.resume)
    if not m:
        return 0  # a torchrun worker other than rank 0: rank 0 reports
    b = m["best"]
    thr = f", throttle MAE {b['val_throttle_mae']:.3f}" if "val_throttle_mae" in b else ""
    print(
        f"{m['arch']}: {m['train_sessions']} train sessions ({m['n_train']} frames), "
        f"{m['val_sessions']} val sessions ({m['n_val']} frames), {m['excluded']} excluded; "
        f"best epoch {m['best_epoch']} (lowest val MSE): steering MAE "
        f"{b['val_steering_mae']:.3f}, P95 {b['val_steering_p95']:.3f}{thr} (normalised "
        f"units){'; stopped early' if m['stopped_early'] else ''}"
    )
    for name, e in (b.get("val_by_source") or {}).items():
        thr = f", throttle MAE {e['throttle_mae']:.3f}" if "throttle_mae" in e else ""
        print(
            f"  {name} val ({e['frames']} frames, {m['n_train_by_source'][name]} train "
            f"frames{', weight ' + format(w, 'g') if (w := _weight(m, name)) else ''}): "
            f"steering MAE {e['steering_mae']:.3f}, P95 {e['steering_p95']:.3f}{thr}"
        )
    for note in m["notes"]:
        print(f"note: {note}")
    print(f"wrote {a.out}/model.pt, last.pt, metrics.json, loss.png, config.yaml")
    return 0


def _weight(m: dict, name: str) -> float | None:
    """The data weight of source ``name`` in a run's metrics, None without weights."""
    if not m.get("data_weights"):
        return None
    return m["data_weights"][m["sources"].index(name)]


def _dagger(a: argparse.Namespace, cfg: TrainPilotConfig) -> int:
    """``train pilot --dagger K``: behaviour cloning on --data, then K DAgger rounds with the
    default plan (rollouts and evaluation on oval, nominal light, the Donkey car);
    `train pilot-dagger` sets the worlds, conditions and the safety driver."""
    from edgedrive.pipelines.dagger import DaggerPlan, format_iteration, run_dagger
    from edgedrive.storage.urls import is_remote

    if a.resume:
        raise UserError("--resume and --dagger do not go together: DAgger retrains each round")
    remote = [p for p in [*cfg.data, a.out] if is_remote(p)]
    if remote:
        raise UserError(
            f"--dagger takes local folders only ({remote[0]} is a URL): fetch the datasets "
            "with `edgedrive storage pull`, and push the run with `edgedrive storage push`"
        )
    s = run_dagger(cfg.data, cfg, a.out, DaggerPlan(iterations=a.dagger))
    for row in s["iterations"]:
        print(format_iteration(row))
    print(f"wrote {a.out}/dagger.json, dagger.md, dagger.png and one folder per iteration")
    return 0


def _cmd_export_pilot(a: argparse.Namespace) -> int:
    import json

    from edgedrive.learn.latency import format_latency_table
    from edgedrive.learn.pilot.quantize import PilotInt8GateError
    from edgedrive.learn.pilot.steps import export_pilot
    from edgedrive.storage.files import output_file
    from edgedrive.storage.paths import input_folder

    # --run and --out may be s3:// or gs:// URLs (a URL --out's folder is uploaded at the end,
    # the rejected INT8 model and the report with the FP32 file).
    run = input_folder(a.run)
    with output_file(a.out) as out:
        report_path = out.with_name(out.stem + ".export.json")
        try:
            path = export_pilot(run, out, int8=a.int8, weight_bits=a.weight_bits)
        except PilotInt8GateError as err:
            print(f"wrote {a.out} (FP32, PilotSpec in its metadata)")
            print(f"edgedrive export: {err}", file=sys.stderr)
            failed = True
        else:
            failed = False
            rep = json.loads(report_path.read_text(encoding="utf-8"))
    if failed:
        return 1
    print(f"wrote {a.out} (FP32, PilotSpec in its metadata, checked against torch)")
    if a.int8:
        drift = ", ".join(
            f"{k} P95 {v['p95']:.4f} (limit {rep['int8']['limits_p95'][k]}), largest "
            f"{v['max']:.4f} (limit {rep['int8']['limits_max'][k]})"
            for k, v in rep["int8"]["drift"].items()
        )
        head, sep, _ = a.out.rpartition("/")  # beside --out, a path or a URL
        n_gate = rep["int8"]["n_gate"]
        print(
            f"wrote {head}{sep}{path.name}: INT8 drift from FP32 {drift} over {n_gate} val frames"
        )
    print(format_latency_table(rep.get("latency_ms", [])))
    return 0


def _export_outputs(a: argparse.Namespace) -> list[Path]:
    """What `export pilot` writes: the ONNX file and the INT8 one beside it (a URL's staging
    folder is output_file's to remove)."""
    if not local_outputs(a):
        return []
    out = Path(a.out)
    return [out, out.with_name(out.stem + ".int8.onnx")]


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    C = TrainPilotConfig
    s = verb(
        group(sub, "train"),
        "pilot",
        "train a driving pilot (image -> steering, throttle) on drive datasets (the Donkey car)",
        "edgedrive train pilot --data runs/drive --arch fast --outputs steering,throttle "
        "--out runs/pilot\n"
        "edgedrive train pilot --data runs/donkey_real:3 --data runs/drive_sim:1 --out runs/mix\n"
        "torchrun --standalone --nproc-per-node 2 -m edgedrive train pilot --data "
        "s3://fleet/datasets/drive --out s3://fleet/runs/pilot",
        description="Train a behaviour-cloning pilot on drive datasets (`dataset build --task "
        "drive`), validated on the datasets' val sessions (never on frames of a training "
        "session); several --data are aggregated. Keeps the epoch with the lowest val MSE, "
        "stops early after --patience epochs without improvement. Writes model.pt, last.pt, "
        "metrics.json, loss.png and config.yaml under --out. --data and --out may be s3:// or "
        "gs:// URLs. Under torchrun each process takes its share of --batch-size (the global "
        "batch), rank 0 alone writes, and a restarted group resumes from last.pt "
        "(docs/scaling.md).",
    )
    s.add_argument(
        "--data",
        action="append",
        default=None,
        metavar="DATASET",
        help="a drive dataset (folder or URL), optionally :WEIGHT, a per-frame sampling "
        "weight (real:3 draws each frame of real three times as often as one of weight 1); "
        "repeat to mix several; with several, each one's val error is reported apart (default: "
        "the --config file's)",
    )
    s.set_defaults(data_weights=None)
    s.add_argument("--out", required=True, help="run folder (or URL) for model.pt, metrics.json")
    add_config_file(s, C)
    config_arg(s, C, "arch", "--arch", choices=[*PILOT_ARCHS, *PILOT_ARCH_ALIASES],
               help="architecture (docs/pilot.md): fast is the measured default; seed is "
               "the older name of resnet18")  # fmt: skip
    # Not dest "outputs": the command line's main() reads args.outputs as the files a verb writes.
    s.add_argument(
        "--outputs",
        dest="pilot_outputs",
        choices=["steering", "steering,throttle"],
        default=None,
        help="what the model predicts; a steering-only model needs a throttle policy "
        "(default: steering,throttle)",
    )
    config_arg(s, C, "epochs", "--epochs", type=POSITIVE_INT, help="at most this many epochs")
    config_arg(s, C, "batch_size", "--batch-size", type=POSITIVE_INT,
               help="frames per step (global: split over torchrun's processes)")  # fmt: skip
    config_arg(s, C, "lr", "--lr", type=number(float, 0.0, above=True), help="Adam learning rate")
    config_arg(s, C, "lr_schedule", "--lr-schedule", choices=["cosine", "constant"],
               help="cosine: decay to 0 over --epochs; constant: the Donkey "
               "write-up's")  # fmt: skip
    config_arg(s, C, "patience", "--patience", type=COUNT,
               help="early stopping: epochs without val improvement (0: off)")  # fmt: skip
    config_arg(s, C, "min_delta", "--min-delta", type=number(float, 0.0),
               help="early stopping: the val MSE improvement that counts")  # fmt: skip
    config_arg(s, C, "loss", "--loss", choices=list(PILOT_LOSSES),
               help="training loss on normalised outputs (mse: DonkeyCar's and the Donkey "
               "write-up's; "
               "smooth_l1 sat at the constant on real drives, docs/pilot.md)")  # fmt: skip
    s.add_argument(
        "--flip",
        dest="flip_on",
        action="store_true",
        help="horizontal flip augmentation, steering negated, p = 0.5: for tracks driven both "
        "ways round (default: off; on a real one-way track it kept pilots from learning)",
    )
    s.add_argument(
        "--no-flip",
        action="store_true",
        help="no horizontal flip (the default; overrides a --config file's flip: true)",
    )
    s.set_defaults(flip=None)
    config_arg(s, C, "camera", "--camera",
               help="camera profile name stored in the model (none: the profile of the frames' "
               "size)")  # fmt: skip
    config_arg(s, C, "weights", "--weights",
               help="resnet18 arch: a ResNet18 state-dict file, local or an s3://, gs:// URL; "
               "nothing else is downloaded")  # fmt: skip
    config_arg(s, C, "seed", "--seed", type=COUNT, help="random seed of init, order, augmentation")
    config_arg(s, C, "device", "--device", help="torch device (none: CUDA when present)")
    s.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last.pt (default: off)",
    )
    s.add_argument(
        "--dagger",
        type=COUNT,
        default=0,
        metavar="K",
        help="then K DAgger rounds in the simulator with the default plan (oval, nominal; "
        "`train pilot-dagger` sets worlds, conditions and the safety driver)",
    )
    s.set_defaults(func=_cmd_train_pilot)

    s = verb(
        group(sub, "export"),
        "pilot",
        "export a pilot run to ONNX (PilotSpec in the metadata), INT8 through the gate",
        "edgedrive export pilot --run runs/pilot --int8 --out runs/pilot/pilot.onnx\n"
        "edgedrive export pilot --run s3://fleet/runs/pilot --int8 "
        "--out s3://fleet/runs/pilot-onnx/pilot.onnx",
        description="Export a run's best checkpoint to ONNX with its preprocessing (camera "
        "size, crop, input size, colour order, throttle range, output units) in the file's "
        "metadata, checked against torch on val frames. --int8 also writes .int8.onnx, "
        "calibrated on training frames and gated on val frames: P95 |INT8 - FP32| <= 0.05 "
        "and the largest drift <= 0.15, in steering and in throttle (exit 1 when rejected).",
    )
    s.add_argument("--run", required=True, help="run folder (or URL) of `edgedrive train pilot`")
    s.add_argument(
        "--out",
        required=True,
        help="model.onnx path or URL; INT8 goes beside it. A local folder may be "
        "the training run's (an earlier export of that name is replaced); a URL's folder must "
        "hold no earlier upload (a new one, e.g. RUN-onnx/)",
    )
    s.add_argument("--int8", action="store_true", help="also write the INT8 model (static QDQ)")
    s.add_argument(
        "--weight-bits",
        type=int,
        choices=(7, 8),
        default=7,
        help="INT8 weight range: 7 gives the same integer sums on every CPU (docs/models.md)",
    )
    s.set_defaults(func=_cmd_export_pilot, outputs=_export_outputs)
