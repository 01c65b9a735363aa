"""Sign-detector training verbs: ``train signs`` and ``export signs`` (the ``train`` extra)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgedrive.cli.common import (
    COUNT,
    FRACTION,
    POSITIVE_INT,
    add_config_file,
    config_arg,
    config_from_args,
    group,
    local_outputs,
    number,
    split_list,
    verb,
)

CHECKPOINT_NAME = "detector.pt"


# -- train signs -----------------------------------------------------------------------------


def _cmd_train_signs(a: argparse.Namespace) -> int:
    from edgedrive.learn.configs import TrainDetectorConfig
    from edgedrive.learn.runtime import configure_threads
    from edgedrive.storage.paths import training_output
    from edgedrive.storage.urls import is_remote

    cfg = config_from_args(TrainDetectorConfig, a)
    resume: str | None = None
    if a.resume:
        # A URL --out: its finished run's detector.pt, fetched by train_detector; the new run
        # is uploaded over it at the end.
        resume = f"{a.out.rstrip('/')}/{CHECKPOINT_NAME}"
        if not is_remote(a.out) and not Path(resume).is_file():
            raise FileNotFoundError(f"--resume: no {CHECKPOINT_NAME} in {a.out} to resume from")
    data = [d for item in a.data for d in split_list(item)]
    configure_threads()  # before torch is imported
    from edgedrive.learn.signs.train import train_detector

    # --data and --out may be s3:// or gs:// URLs; under torchrun rank 0 alone writes and uploads.
    with training_output(a.out) as out:
        m = train_detector(data if len(data) > 1 else data[0], out, cfg, resume_from=resume)
    if not m:
        return 0  # a torchrun worker other than rank 0: rank 0 reports
    val = m.get("val")
    if val:
        print(
            f"val ({val['n_images']} images): mAP50 {val['map50']}, mAP50-95 {val['map50_95']}, "
            f"lowest class recall {val.get('min_class_recall')} at conf {cfg.conf}"
        )
    else:
        print("no val split: nothing validated, and the confidence is not calibrated")
    procs = m.get("processes", 1)
    print(
        f"{m['steps']} steps, {m['images_seen']} images in {m['train_s']} s on {m['device']}"
        f"{f' x {procs} processes' if procs > 1 else ''}; "
        f"wrote {a.out}/{CHECKPOINT_NAME}, metrics.json and config.yaml"
    )
    return 0


def _train_outputs(a: argparse.Namespace) -> list[Path]:
    """A failed fresh run leaves nothing behind; a failed resume keeps the folder it resumed.
    A URL's staging folder is training_output's to handle, and under torchrun the folder is
    rank 0's (another rank's failure must not remove it)."""
    from edgedrive.learn.distributed import under_torchrun
    from edgedrive.storage.urls import is_remote

    return [] if a.resume or is_remote(a.out) or under_torchrun() else [Path(a.out)]


def _register_train_signs(sub: argparse._SubParsersAction) -> None:
    from edgedrive.learn.configs import TrainDetectorConfig as C

    s = verb(
        group(sub, "train"),
        "signs",
        "train the road-sign detector on your boxes dataset(s) (the TurtleBot 4 sign course)",
        "edgedrive train signs --data runs/photos_ds --box-steps 3200 --out runs/signs\n"
        "edgedrive train signs --data runs/photos_ds,runs/demo_signs/data --out runs/signs\n"
        "edgedrive train signs --data runs/photos_ds --out runs/signs --resume\n"
        "torchrun --standalone --nproc-per-node 2 -m edgedrive train signs --data "
        "s3://fleet/datasets/signs --out s3://fleet/runs/signs",
        description="Train the sign detector on the train split of one or more boxes datasets "
        "(`edgedrive dataset import yolo`, the signs demo's simulator data, or both "
        "mixed), validate on their val split (and calibrate the confidence there), and write "
        "detector.pt, metrics.json, the confusion PNGs and config.yaml under --out. Images of "
        "another size are resized to the model's 300x150 px, as the runtime does. Uses CUDA "
        "when present. --resume starts from the weights of --out's detector.pt (same arch) "
        "instead of random ones and trains for the new budget. Each stage stops at the first "
        "of --box-steps / --classifier-steps, --epochs and --time-budget; steps and epochs give "
        "the same model for a seed on any load, a time budget does not. --data and --out may "
        "be s3:// or gs:// URLs. Under torchrun each process takes its share of --batch-size (the "
        "global batch) and rank 0 alone writes (docs/scaling.md).",
    )
    s.add_argument(
        "--data",
        required=True,
        action="append",
        help="boxes dataset folder(s) or URL(s), comma-separated or --data repeated",
    )
    s.add_argument("--out", required=True, help="output folder or s3:// / gs:// URL")
    s.add_argument(
        "--resume",
        action="store_true",
        help="start from --out's detector.pt instead of random weights",
    )
    add_config_file(s, C)
    config_arg(s, C, "box_steps", "--box-steps", type=POSITIVE_INT, metavar="N",
               help="box-stage steps (the same model for a seed on any load)")  # fmt: skip
    config_arg(s, C, "classifier_steps", "--classifier-steps", type=POSITIVE_INT, metavar="N",
               help="fcos_cls: crop-classifier steps")  # fmt: skip
    config_arg(s, C, "time_budget_s", "--time-budget", type=number(float, 0, above=True),
               metavar="S", help="also stop after S training seconds (box stage and classifier "
               "together), if sooner; the model then depends on the machine's load")  # fmt: skip
    config_arg(s, C, "max_train_s", "--max-train-s", type=number(float, 0, above=True),
               metavar="S", help="safety cap: stop after S seconds with a warning, recorded in "
               "metrics.json")  # fmt: skip
    config_arg(s, C, "epochs", "--epochs", type=POSITIVE_INT,
               help="stop after this many epochs per stage, if sooner")  # fmt: skip
    config_arg(s, C, "arch", "--arch", choices=["fcos_cls", "fcos_tiny"],
               help="fcos_cls: boxes then a crop classifier; fcos_tiny: one ten-class FCOS")  # fmt: skip
    config_arg(s, C, "batch_size", "--batch-size", type=POSITIVE_INT,
               help="box-stage images per step (global under torchrun)")  # fmt: skip
    config_arg(s, C, "lr", "--lr", type=number(float, 0.0, above=True),
               help="peak AdamW learning rate")  # fmt: skip
    config_arg(s, C, "conf", "--conf", type=FRACTION,
               help="confidence the reported precision and recall are taken at")  # fmt: skip
    config_arg(s, C, "threads", "--threads", type=POSITIVE_INT,
               help="torch threads (none: torch's default)")  # fmt: skip
    config_arg(s, C, "device", "--device",
               help="torch device, e.g. cpu or cuda (none: CUDA when present)")  # fmt: skip
    config_arg(s, C, "seed", "--seed", type=COUNT, help="random seed")
    s.set_defaults(func=_cmd_train_signs, outputs=_train_outputs)


# -- export signs ----------------------------------------------------------------------------


def _cmd_export_signs(a: argparse.Namespace) -> int:
    from edgedrive.learn.export_steps import export_sign_model
    from edgedrive.learn.latency import format_latency_table
    from edgedrive.learn.quiet_export import harmless_export_warnings_silenced
    from edgedrive.storage.files import output_file
    from edgedrive.storage.paths import input_dataset, input_file

    # Each may be an s3:// or gs:// URL; a URL --out's folder is uploaded when the export ends.
    checkpoint = input_file(a.checkpoint)
    data = input_dataset(a.data) if a.data is not None else None
    with output_file(a.out) as out, harmless_export_warnings_silenced():
        r = export_sign_model(checkpoint, out, data=data, int8=a.int8)
    head, sep, _ = a.out.rpartition("/")  # what is written is named beside --out (a URL too)
    print(f"wrote {a.out} (input 'input', outputs 'boxes', 'scores', 'labels')")
    for note in r.notes:
        print(note)
    if r.int8 is not None:
        rep = r.int8_report
        print(
            f"wrote {head}{sep}{r.int8.name}: {rep.matched} of {max(rep.fp32_detections, rep.int8_detections)} "
            f"confident detections agree with FP32, corners moved mean {rep.mean_px:.2f} px, P95 "
            f"{rep.p95_px:.2f} px over {rep.n_gate} val images"
        )
    if r.int8_rejected:
        print(f"edgedrive export: {r.int8_rejected}", file=sys.stderr)
    print(format_latency_table(r.latency))
    return 1 if r.int8_rejected else 0


def _export_outputs(a: argparse.Namespace) -> list[Path]:
    if not local_outputs(a):
        return []  # a URL's staging folder is removed by output_folder on failure
    out = Path(a.out)
    return [out, out.with_name(out.stem + ".int8.onnx")]


def _register_export_signs(sub: argparse._SubParsersAction) -> None:
    s = verb(
        group(sub, "export"),
        "signs",
        "export a sign-detector checkpoint to ONNX, INT8 through the accuracy gate",
        "edgedrive export signs --checkpoint runs/signs/detector.pt --out runs/signs/model.onnx "
        "--data runs/photos_ds\n"
        "edgedrive export signs --checkpoint runs/signs/detector.pt --out runs/signs/model.onnx "
        "--int8 --data runs/photos_ds\n"
        "edgedrive export signs --checkpoint s3://fleet/runs/signs/detector.pt "
        "--out s3://fleet/runs/signs-onnx/model.onnx --data s3://fleet/datasets/signs",
        description="Export a detector checkpoint to ONNX (box decoding and NMS in the graph). "
        "With --data, the val images with the most signs and this machine's detections on them "
        "are stored in the model, and the runtime reruns them when it loads it (the "
        "self-check). --int8 also writes model.int8.onnx when its confident detections agree "
        "with the FP32 model's on the val split (docs/detector.md); a rejected one is written "
        "as .int8.rejected.onnx and the verb exits 1.",
    )
    s.add_argument(
        "--checkpoint", required=True, help="detector.pt from `edgedrive train signs` (or its URL)"
    )
    s.add_argument(
        "--out",
        required=True,
        help="model.onnx path or URL; INT8 goes beside it. A local folder may be "
        "the training run's (an earlier export of that name is replaced); a URL's folder must "
        "hold no earlier upload (a new one, e.g. RUN-onnx/)",
    )
    s.add_argument("--int8", action="store_true", help="also write the INT8 model (static QDQ)")
    s.add_argument(
        "--data",
        default=None,
        help="boxes dataset: the self-check's frames and INT8's calibration (train) and gate "
        "(val); needed by --int8 (default: none)",
    )
    s.set_defaults(func=_cmd_export_signs, outputs=_export_outputs)


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    _register_train_signs(sub)
    _register_export_signs(sub)
