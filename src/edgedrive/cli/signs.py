"""Sign-detection verbs: ``eval signs`` (offline on a dataset, or closed loop in a world) and
``detect`` (photos, folders, bags, videos)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgedrive.cli.common import (
    COUNT,
    FRACTION,
    POSITIVE_INT,
    SEED_HELP,
    add_config_file,
    add_require,
    config_arg,
    config_from_args,
    group,
    local_outputs,
    number,
    print_verdict,
    split_list,
    verb,
)
from edgedrive.cli.engine import placement_of
from edgedrive.errors import UserError

MODEL_HELP = (
    "sign detector ONNX file: `edgedrive export signs`' or an Ultralytics YOLOv5/v8+ export "
    "(class names from its metadata, matched by name)"
)


# -- eval signs ------------------------------------------------------------------------------


def _cmd_eval_signs(a: argparse.Namespace) -> int:
    from edgedrive.eval.signs_config import EvalSignsConfig
    from edgedrive.perception.yolo_onnx import open_sign_detector
    from edgedrive.runconfig import save_config

    if (a.data is None) == (a.world is None):
        raise UserError("give --data DATASET (offline) or --world WORLD (closed loop), not both")
    from edgedrive.eval.require import SIGNS_CLOSED_LOOP_METRICS, SIGNS_OFFLINE_METRICS

    mode, allowed = (
        ("offline (--data)", SIGNS_OFFLINE_METRICS)
        if a.data is not None
        else ("closed loop (--world)", SIGNS_CLOSED_LOOP_METRICS)
    )
    other = sorted(set(a.require or ()) - set(allowed))
    if other:
        raise UserError(
            f"--require {', '.join(other)}: not a metric of the {mode} score; it has "
            f"{', '.join(allowed)}"
        )
    cfg = config_from_args(EvalSignsConfig, a)
    if a.data is not None and (a.engine != "local" or a.jobs > 1):
        raise UserError("--engine/--jobs: the closed loop (--world) runs as tasks; offline "
                        "scoring (--data) runs in this process")  # fmt: skip
    from edgedrive.storage.paths import input_dataset, input_file, output_folder
    from edgedrive.storage.urls import is_remote

    # --model, --data and --out may be s3:// or gs:// URLs: fetched (hash-checked), the
    # report folder written locally and uploaded at the end.
    model = str(input_file(a.model))
    with output_folder(a.out) as local:
        out = Path(local)
        if a.data is not None:
            from edgedrive.eval.signs_offline import AP_CONF, evaluate_on_dataset, format_offline

            det = open_sign_detector(model, conf=min(AP_CONF, cfg.conf), threads=cfg.threads)
            _report_unknown(det, a.model)
            res = evaluate_on_dataset(
                det, input_dataset(a.data), out, split=cfg.split, conf=cfg.conf, model=a.model
            )
            print(format_offline(res))
            metrics = SIGNS_OFFLINE_METRICS
            per = res["per_class"].values()
            recalls = [v["recall"] for v in per if v["recall"] is not None]
            precisions = [v["precision"] for v in per if v["precision"] is not None]
            values = {
                "map50": res["map50"],
                "recall_min": min(recalls) if recalls else None,
                "precision_min": min(precisions) if precisions else None,
            }
        else:
            from edgedrive.eval.signs_closed_loop import (
                DetectorSpec,
                format_closed_loop,
                run_closed_loop,
            )

            det = open_sign_detector(model, conf=cfg.conf, threads=cfg.threads)
            _report_unknown(det, a.model)
            expect = split_list(cfg.expect) if cfg.expect is not None else None
            spec = DetectorSpec(model, cfg.conf, cfg.threads,
                                a.model if is_remote(a.model) else None)  # fmt: skip
            res = run_closed_loop(
                det, a.world, out, duration_s=cfg.duration, expect=expect, seed=cfg.seed,
                detect_every=cfg.detect_every, sign_profile=cfg.sign_profile, model=a.model,
                placement=placement_of(a), detector_spec=spec,
            )  # fmt: skip
            print(format_closed_loop(res))
            metrics = SIGNS_CLOSED_LOOP_METRICS
            summary, runs = res["summary"], res["scenarios"]
            values = {
                "scenarios": summary["passed"] / summary["scenarios"]
                if summary["scenarios"]
                else None,
                "collisions": summary["collisions"],
                "actions_wrong": sum(r["actions_wrong"] for r in runs),
                "actions_missed": sum(r["actions_missed"] for r in runs),
            }
        save_config(cfg, out)
    print(f"wrote {a.out}/results.json, confusion.png and config.yaml")
    return print_verdict(values, a, metrics)


def _report_unknown(det, model: str) -> None:
    unknown = getattr(det, "unknown_classes", None)
    if unknown:
        print(
            f"{model}: model classes that are not project signs (their detections are dropped): "
            f"{', '.join(unknown)}",
            file=sys.stderr,
        )


def _register_eval_signs(sub: argparse._SubParsersAction) -> None:
    from edgedrive.eval.signs_config import EvalSignsConfig

    s = verb(
        group(sub, "eval"),
        "signs",
        "score a sign detector: offline on a labelled dataset, or closed loop in a world",
        "edgedrive eval signs --model runs/signs/model.onnx --data runs/signs_ds --split val "
        "--out runs/eval_signs\n"
        "edgedrive eval signs --model yolov8n_signs.onnx --world scenarios --out runs/eval_loop\n"
        "edgedrive eval signs --model s3://fleet/runs/signs-onnx/model.onnx --world scenarios --engine "
        "ray --out s3://models/eval_loop",
        description="Offline (--data): mAP50, mAP50-95 and per-class precision and recall at "
        "the sign controller's confidence on a boxes dataset's split. Closed loop (--world): "
        "the sign scenarios driven with the detector, scored against the simulator's ground "
        "truth. Both write results.json, confusion.png and config.yaml under --out.",
    )
    s.add_argument("--model", required=True, help=MODEL_HELP + " (or an s3://, gs:// URL)")
    s.add_argument(
        "--data",
        default=None,
        help="offline: a boxes dataset (`dataset import yolo`, simulator data, or both) "
        "(default: none)",
    )
    s.add_argument(
        "--world",
        default=None,
        help="closed loop: 'scenarios' (the demo's set), signs_route (the course), or any "
        "world name or YAML file (default: none)",
    )
    s.add_argument("--out", required=True,
                   help="output folder (or s3://, gs:// URL) for results.json and pictures")  # fmt: skip
    add_config_file(s, EvalSignsConfig)
    config_arg(s, EvalSignsConfig, "split", "--split", choices=["train", "val", "test"],
               help="offline: the split scored")  # fmt: skip
    config_arg(s, EvalSignsConfig, "conf", "--conf", type=FRACTION,
               help="operating confidence (the sign controller's) for precision, recall, "
               "the confusion matrix and closed-loop driving")  # fmt: skip
    config_arg(s, EvalSignsConfig, "threads", "--threads", type=POSITIVE_INT,
               help="ONNX Runtime intra-op threads")  # fmt: skip
    config_arg(s, EvalSignsConfig, "duration", "--duration", type=number(float, 0, above=True),
               help="closed loop on a world of your own: seconds simulated")  # fmt: skip
    # Default None ("infer"): stated in the help, as config_arg would print "None".
    s.add_argument("--expect", default=None,
                   help="closed loop on a world of your own: the signs expected, in order, "
                   "comma-separated (default: the world's signs in line order)")  # fmt: skip
    config_arg(s, EvalSignsConfig, "detect_every", "--detect-every", type=POSITIVE_INT,
               help="closed loop: run the detector on every n-th camera frame")  # fmt: skip
    config_arg(s, EvalSignsConfig, "sign_profile", "--sign-profile",
               help="closed loop: sign controller profile name or YAML file")  # fmt: skip
    config_arg(s, EvalSignsConfig, "seed", "--seed", type=COUNT, help=SEED_HELP)
    s.add_argument("--jobs", type=POSITIVE_INT, default=1,
                   help="closed loop: scenarios at once, each opening its own detector "
                   "(default 1: one after another)")  # fmt: skip
    from edgedrive.cli.engine import add_engine_flags

    add_engine_flags(s, "closed-loop scenarios")
    from edgedrive.eval.require import SIGNS_CLOSED_LOOP_METRICS, SIGNS_OFFLINE_METRICS

    add_require(s, {**SIGNS_OFFLINE_METRICS, **SIGNS_CLOSED_LOOP_METRICS})
    s.set_defaults(func=_cmd_eval_signs, outputs=local_outputs)


# -- detect ----------------------------------------------------------------------------------


def _cmd_detect(a: argparse.Namespace) -> int:
    from edgedrive.eval.detect_files import run_detect
    from edgedrive.eval.signs_config import DetectConfig
    from edgedrive.perception.yolo_onnx import open_sign_detector
    from edgedrive.runconfig import save_config
    from edgedrive.storage.paths import input_file, input_path, output_folder

    cfg = config_from_args(DetectConfig, a)
    # Any path may be an s3:// or gs:// URL: inputs fetched, --out staged and uploaded.
    model = str(input_file(a.model))
    inputs = [str(input_path(i)) for i in a.inputs]
    det = open_sign_detector(model, conf=cfg.conf, threads=cfg.threads)
    _report_unknown(det, a.model)
    with output_folder(a.out) as out:
        rep = run_detect(det, inputs, str(out), cfg, model=a.model)
        save_config(cfg, out)
    print(
        f"{rep.frames} frames, {rep.detections} detections at confidence {cfg.conf:g}; wrote "
        f"{a.out}/detections.json"
        + (f" and {len(rep.written) - 1} pictures" if rep.written else "")
    )
    if rep.other_files:
        print(f"{rep.other_files} files in the input folders are not images (not read)")
    if rep.undecoded:
        print(
            f"edgedrive detect: {len(rep.undecoded)} frames could not be decoded (listed under "
            f"'undecoded' in detections.json), e.g. {rep.undecoded[0]['source']}: "
            f"{rep.undecoded[0]['reason']}",
            file=sys.stderr,
        )
    if not rep.frames:
        print("edgedrive detect: error: no frame could be decoded", file=sys.stderr)
        return 1
    return 0


def _register_detect(sub: argparse._SubParsersAction) -> None:
    from edgedrive.eval.signs_config import DetectConfig

    s = verb(
        sub,
        "detect",
        "detect road signs in photos, folders, bags or videos; boxes drawn and JSON out",
        "edgedrive detect --model runs/signs/model.onnx photos/ --out runs/detect\n"
        "edgedrive detect --model yolov8n_signs.onnx runs/bags/drive1 drive.mp4 --out runs/det",
        description="Run a sign detector over every INPUT (image files, folders of images, "
        "rosbag2 folders or .mcap files, videos) and write the frames with boxes drawn (a PNG "
        "per image, an MP4 per bag or video by default) and detections.json (per frame: its "
        "source, boxes in px, class and score). Frames that cannot be decoded are counted and "
        "listed, never dropped.",
    )
    s.add_argument("inputs", nargs="+", metavar="INPUT", help="images, folders, bags or videos")
    s.add_argument("--model", required=True, help=MODEL_HELP)
    s.add_argument("--out", required=True, help="output folder")
    add_config_file(s, DetectConfig)
    config_arg(s, DetectConfig, "conf", "--conf", type=FRACTION,
               help="confidence a detection needs (the sign controller's)")  # fmt: skip
    config_arg(s, DetectConfig, "format", "--format",
               choices=["auto", "png", "gif", "mp4", "none"],
               help="pictures: auto is a PNG per image and an MP4 per bag or video; png a "
               "PNG per frame; none only the JSON")  # fmt: skip
    s.add_argument(
        "--topic", default=None, help="a bag's image topic (default: the bag's only image topic)"
    )
    config_arg(s, DetectConfig, "every", "--every", type=POSITIVE_INT,
               help="detect on every n-th frame of a bag or video")  # fmt: skip
    s.add_argument("--fps", default=None, type=number(float, 0, 240, above=True),
                   help="GIF/MP4 frame rate (default: the video's, or 10)")  # fmt: skip
    config_arg(s, DetectConfig, "threads", "--threads", type=POSITIVE_INT,
               help="ONNX Runtime intra-op threads")  # fmt: skip
    s.set_defaults(func=_cmd_detect, outputs=local_outputs)


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    _register_eval_signs(sub)
    _register_detect(sub)
