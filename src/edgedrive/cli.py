"""The ``edgedrive`` command: one verb per job."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from edgedrive import __version__
from edgedrive.config import ConfigError


def _cmd_sim(a: argparse.Namespace) -> int:
    from edgedrive.sim.demo import run_sim_demo

    s = run_sim_demo(a.out, world=a.world, laps=a.laps, condition=a.condition, seed=a.seed)
    print(
        f"{s['world']}: {s['laps_completed']} laps, {s['sim_time_s']:.1f} s simulated in "
        f"{s['wall_time_s']:.1f} s ({s['steps_per_s']:.0f} steps/s); cross-track error "
        f"mean {100 * s['mean_abs_cross_track_error_m']:.1f} cm, max {100 * s['max_abs_cross_track_error_m']:.1f} cm"
    )
    print(f"wrote {a.out}/topdown.png, conditions.png, camera.gif, summary.json")
    return 0


def _cmd_record(a: argparse.Namespace) -> int:
    from edgedrive.data.record import Terminated, format_summary, record_sim

    try:
        summary, facts = record_sim(
            a.out,
            world=a.world,
            driver=a.driver,
            duration_s=a.duration,
            condition=a.condition,
            robot=a.robot,
            seed=a.seed,
            compression=a.compression,
            image_format=a.image_format,
            jpeg_quality=a.jpeg_quality,
            topics=_record_topics(a),
            chunk_seconds=a.chunk_seconds,
        )
    except KeyboardInterrupt as err:
        # record_sim closed the bag on the way out: say so, with the usual exit codes.
        how, code = ("SIGTERM", 143) if isinstance(err, Terminated) else ("Ctrl-C", 130)
        if (Path(a.out) / "metadata.yaml").is_file():
            print(
                f"edgedrive record: stopped by {how}; {a.out} is closed and readable up to "
                "there, and marked as an interrupted (incomplete) session in its metadata.yaml "
                f"(`edgedrive bag info {a.out}`)",
                file=sys.stderr,
            )
        return code
    print(format_summary(summary, facts))
    return 0 if summary.dropped == 0 else 1


def _record_topics(a: argparse.Namespace) -> dict[str, str]:
    """The topic names given on the command line, by the recorder's message kind."""
    image_kind = "image_jpeg" if a.image_format == "jpeg" else "image"
    given = {
        image_kind: a.image_topic,
        "car" if a.robot == "donkey" else "cmd_vel": a.cmd_topic,
        "scan": a.scan_topic,
        "odom": a.odom_topic,
    }
    return {k: v for k, v in given.items() if v}


def _cmd_bag_info(a: argparse.Namespace) -> int:
    from edgedrive.data.bag import bag_info

    info = bag_info(a.bag)
    print(f"{a.bag}: {info.get('duration_s', 0):.1f} s")
    for topic, t in sorted(info["topics"].items()):
        print(f"  {topic:24s} {t['count']:7d}  {t['type']}")
    if info["interrupted"]:
        print(f"  INTERRUPTED: {info['interrupted']}; an incomplete session")
    if info["recovered"]:
        print(f"  recovered: {info['recovered']}")
    if info["damaged"]:
        print(f"  DAMAGED: {len(info['damage'])} span(s) fail their checks:")
        for d in info["damage"]:
            print(f"    {d}")
        print(f"  `edgedrive bag recover {a.bag}` writes a copy with every intact chunk")
        return 1
    return 0


def _cmd_bag_recover(a: argparse.Namespace) -> int:
    from edgedrive.data.bag import recover

    r = recover(a.bag, a.out)
    print(f"recovered into {r.out_dir} ({r.stop_reason or 'read to the end'})")
    for topic, n in sorted(r.counts.items()):
        bad = r.undecodable.get(topic, 0)
        print(f"  {topic:24s} {n:7d} messages" + (f", {bad} undecodable" if bad else ""))
    for topic, n in sorted(r.undecodable.items()):
        if topic not in r.counts:
            print(f"  {topic:24s} {0:7d} messages, {n} undecodable")
    if r.damaged:
        lost = "" if r.lost_in_damage is None else f", {r.lost_in_damage} messages lost"
        print(f"  skipped {len(r.damaged)} damaged span(s){lost}:")
        for d in r.damaged:
            print(f"    {d.describe()}")
    if r.discarded_tail_bytes:
        print(f"  discarded {r.discarded_tail_bytes} bytes of an unfinished record at the end")
    for reason, n in sorted(r.lost.items()):
        print(f"  lost {n} messages: {reason.replace('_', ' ')}")
    for topic, n in sorted(r.skipped_non_ros2.items()):
        print(f"  skipped {n} non-ROS 2 messages on {topic}")
    if not r.counts:
        print("  nothing could be salvaged", file=sys.stderr)
    return 0 if r.counts else 1


def _cmd_dataset_build(a: argparse.Namespace) -> int:
    from edgedrive.data.build import build_from_bags

    overrides = {v: "val" for v in a.val_session}
    r = build_from_bags(
        a.bags,
        a.out,
        task=a.task,
        every=a.every,
        val_fraction=a.val_fraction,
        split_overrides=overrides or None,
        strict=a.strict,
        overwrite=a.overwrite,
        image_topic=a.image_topic,
        cmd_topic=a.cmd_topic,
    )
    print(r.summary())
    return 0


def _cmd_dataset_info(a: argparse.Namespace) -> int:
    from edgedrive.data.inspect import main_info

    return main_info(a.path)


def _cmd_dataset_preview(a: argparse.Namespace) -> int:
    from edgedrive.data.inspect import main_preview

    # OpenCV picks the image format by the file name and fails without one it knows.
    if Path(a.out).suffix.lower() != ".png":
        raise ValueError(f"--out {a.out}: the contact sheet is a PNG; give a file name ending .png")
    return main_preview(a.path, a.out, n=a.n, split=a.split)


def _cmd_dataset_validate(a: argparse.Namespace) -> int:
    from edgedrive.data.inspect import main_validate

    return main_validate(a.path, fmt=a.format, progress=True)


def _cmd_dataset_import(a: argparse.Namespace) -> int:
    from edgedrive.data.importers import ImportSkipError, import_dataset

    options: dict = {}
    if a.rescale:
        if a.format != "xy":
            raise ValueError(f"--rescale is for xy folders, not {a.format}")
        options["rescale"] = True
    if a.missing_label is not None:
        if a.format != "yolo":
            raise ValueError(f"--missing-label is for YOLO folders, not {a.format}")
        options["missing_label"] = a.missing_label
    try:
        # A pickle index is read with an unpickler that refuses every Python object.
        r = import_dataset(
            a.format,
            a.sources,
            a.out,
            val_fraction=a.val_fraction,
            strict=a.strict,
            overwrite=a.overwrite,
            **options,
        )
    except ImportSkipError as err:
        print(f"edgedrive dataset import: --strict: {err}", file=sys.stderr)
        return 1
    print(r.summary())
    return 0


def _cmd_dataset_export(a: argparse.Namespace) -> int:
    from edgedrive.data.exporters import export_xy, export_yolo

    fn = export_xy if a.format == "xy" else export_yolo
    r = fn(a.path, a.out, split=a.split, overwrite=a.overwrite)
    print(r.summary())
    return 0


def _number(kind: type, lo: float | None = None, hi: float | None = None, *, above: bool = False):
    """An argparse ``type`` for an int or float in a range, checked as the command line is read.

    ``lo`` is inclusive unless ``above`` (then the value must exceed it); ``hi`` is inclusive.
    The message names the range, e.g. ``must be an integer >= 1 (got 0)``.
    """
    name = "an integer" if kind is int else "a number"
    parts = []
    if lo is not None:
        parts.append(f"> {lo:g}" if above else f">= {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    want = f"{name} {' and '.join(parts)}".strip()

    def parse(text: str) -> int | float:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {want} (got {text!r})") from None
        low_bad = lo is not None and (v <= lo if above else v < lo)
        if low_bad or (hi is not None and v > hi) or v != v:  # v != v: NaN
            raise argparse.ArgumentTypeError(f"must be {want} (got {text})")
        return v

    parse.__name__ = kind.__name__  # argparse names the type in its own messages
    return parse


POSITIVE_INT = _number(int, 1)
COUNT = _number(int, 0)
FRACTION = _number(float, 0.0, 1.0)


def _split_list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def _cmd_eval(a: argparse.Namespace) -> int:
    from edgedrive.eval.line_eval import evaluate

    models = _split_list(a.model)
    results = evaluate(
        _split_list(a.world),
        models,
        _split_list(a.conditions),
        _split_list(a.controller),
        a.out,
        laps=a.laps,
        seed=a.seed,
        jobs=a.jobs,
    )
    ok = sum(r.laps_completed for r in results)
    total = sum(r.laps_attempted for r in results)
    print(f"{ok}/{total} laps completed; wrote {a.out}/results.json and trajectories.png")
    return 0


def _cmd_train_line(a: argparse.Namespace) -> int:
    from edgedrive.learn.train_line import train_line

    m = train_line(
        a.data,
        a.model,
        a.epochs,
        a.out,
        batch_size=a.batch_size,
        lr=a.lr,
        seed=a.seed,
        hflip=a.hflip,
        workers=a.workers,
        weights=a.weights,
        lr_schedule=a.lr_schedule,
        augment=a.augment,
        loss=a.loss,
    )
    b = m["best"]
    print(
        f"best epoch {m['best_epoch']} (lowest val P95): val error mean {b['val_px_mean']:.1f} px, P95 "
        f"{b['val_px_p95']:.1f} px (960-px frame); wrote {a.out}/model.pt, metrics.json, loss.png"
    )
    return 0


def _cmd_export_line(a: argparse.Namespace) -> int:
    from edgedrive.learn.export import export_onnx
    from edgedrive.learn.models import load_checkpoint
    from edgedrive.learn.quantize import (
        Int8GateError,
        dataset_images,
        format_latency_table,
        latency_table,
        quantize_from_dataset,
        write_hb_mapper_files,
    )

    out = Path(a.out)
    fp32 = export_onnx(a.checkpoint, out, opset=a.opset)
    print(f"wrote {fp32} (opset {a.opset}, input 'input', output 'output')")
    models = {"fp32": fp32}
    status = 0
    if a.int8:
        if not a.data:
            raise ValueError("--int8 needs --data DATASET (calibration and the accuracy gate)")
        _, spec, _ = load_checkpoint(a.checkpoint)
        int8_path = out.with_name(out.stem + ".int8.onnx")
        try:
            r = quantize_from_dataset(
                fp32,
                int8_path,
                a.data,
                spec,
                per_channel=a.per_channel,
                weight_bits=a.weight_bits,
            )
            print(
                f"wrote {r.path}: drift mean {r.mean_px:.2f} px, P95 {r.p95_px:.2f} px over {r.n_gate} val images"
            )
            models["int8"] = Path(r.path)
        except Int8GateError as err:
            print(f"edgedrive export: {err}", file=sys.stderr)
            status = 1
        if a.x3:
            rgb, _ = dataset_images(a.data, spec, "train", 100)
            d = write_hb_mapper_files(fp32, out.parent / "x3", rgb, spec)
            print(
                f"wrote the X3 toolchain files under {d} (not runnable here: needs the vendor docker)"
            )
    print(format_latency_table(latency_table(models, threads=(1, 2), runs=50)))
    return status


def _export_outputs(a: argparse.Namespace) -> list[Path]:
    """What `export line` writes: the ONNX file, the INT8 one beside it, the X3 folder."""
    out = Path(a.out)
    return [out, out.with_name(out.stem + ".int8.onnx"), out.parent / "x3"]


def _cmd_demo(a: argparse.Namespace) -> int:
    if a.scenario == "signs":
        from edgedrive.demo_signs import run_signs_demo

        out = a.out if a.out != DEFAULT_DEMO_OUT else "runs/demo_signs"
        run_signs_demo(out, quick=a.quick, jobs=a.jobs, seed=a.seed)
        return 0
    from edgedrive.demo import QUICK, DemoPlan, run_demo

    plan = QUICK if a.quick else DemoPlan()
    if a.laps is not None:
        plan = DemoPlan(**{**plan.__dict__, "laps": a.laps})
    run_demo(a.out, plan=plan, jobs=a.jobs, seed=a.seed)
    return 0


def _cmd_check_model(a: argparse.Namespace) -> int:
    from edgedrive.eval.line_eval import check_model_file
    from edgedrive.perception.line import OnnxLineDetector
    from edgedrive.perception.selfcheck import cpu_description, run_reference, stored_reference

    check_model_file(str(a.model), flag="model")
    det = OnnxLineDetector(a.model, threads=a.threads, selfcheck="off")
    ref = stored_reference(det.session, str(a.model))
    if ref is None:
        print(
            f"{a.model}: no self-check reference stored (exported before the self-check, or not "
            f"by edgedrive), so nothing to compare on this CPU ({cpu_description()})"
        )
        return 0
    result = run_reference(det.session, ref)
    print(result.describe(str(a.model)))
    return 0 if result.passed else 1


def _first_comment(path: Path) -> str:
    """The first sentence of a YAML file's leading ``#`` comment (its description)."""
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("# ").strip())
    text = " ".join(lines)
    end = text.find(". ")
    return text if end < 0 else text[: end + 1]


def _cmd_worlds(a: argparse.Namespace) -> int:
    from importlib import resources

    from edgedrive.control.line import PROFILES
    from edgedrive.sim.conditions import load_conditions
    from edgedrive.sim.robots import ROBOT_PROFILES, CarSpec, load_robot
    from edgedrive.sim.world import BUILTIN_WORLDS, load_world

    print("worlds (--world):")
    for name in BUILTIN_WORLDS:
        w = load_world(name)
        print(f"  {name:12s} {w.path.length:5.1f} m a lap  {' '.join(w.description.split())}")
    print("robots (record --robot):")
    for name in ROBOT_PROFILES:
        r = load_robot(name)
        if isinstance(r, CarSpec):
            kind = f"car, steering and throttle, up to {r.max_speed:g} m/s"
        else:
            kind = f"differential drive (Twist), wheels up to {r.max_wheel_speed:g} m/s"
        text = _first_comment(
            Path(str(resources.files("edgedrive.sim") / "robots" / f"{name}.yaml"))
        )
        print(f"  {name:12s} {kind}; {text}")
    print("conditions (--condition, --conditions):")
    for name, c in load_conditions().items():
        print(f"  {name:12s} {c.description}")
    print("controllers (eval --controller):")
    for name in PROFILES:
        text = _first_comment(
            Path(str(resources.files("edgedrive.control") / "configs" / f"line_{name}.yaml"))
        )
        print(f"  {name:12s} {text}")
    return 0


DEFAULT_DEMO_OUT = "runs/demo"


class _HelpFormatter(argparse.HelpFormatter):
    """Keeps the epilog's example lines as written, and ends each flag's help with its default.

    A switch (``store_true``) says "default: off", a required flag "required"; a flag whose
    default is None states its default in its own help text, since "None" would say nothing.
    """

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("example"):  # command lines: one per line, never re-wrapped
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" in text or action.default is argparse.SUPPRESS:
            return text
        if not action.option_strings and action.nargs != "?":
            return text  # a required positional has no default
        if action.required:
            return text + " (required)"
        if action.nargs == 0 and action.const is True:
            return text + " (default: off)"
        if action.default is None or action.default == []:
            return text
        return text + " (default: %(default)s)"


def _verb(sub, name: str, help: str, example: str, description: str | None = None):
    """A verb's parser: its one-line help, a description, and an example in the epilog."""
    return sub.add_parser(
        name,
        help=help,
        description=description or help[0].upper() + help[1:] + ".",
        epilog="example:\n" + "\n".join(f"  {line}" for line in example.strip().splitlines()),
        formatter_class=_HelpFormatter,
    )


def _group(sub, name: str, help: str, dest: str, metavar: str, example: str):
    """A verb with verbs of its own (``dataset``, ``bag``, ...)."""
    p = _verb(sub, name, help, example)
    return p.add_subparsers(dest=dest, metavar=metavar, required=True)


WORLD_HELP = "built-in world name (see `edgedrive worlds`) or a world YAML file"
CONDITION_HELP = "appearance condition: lighting, texture, noise (see `edgedrive worlds`)"
SEED_HELP = "random seed (integer >= 0) of the simulator's appearance, noise and driver"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="edgedrive",
        description="From camera frames to autonomous driving for small wheeled robots.",
        epilog="example:\n  edgedrive demo --quick\n  edgedrive VERB --help",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"edgedrive {__version__}")
    sub = p.add_subparsers(dest="verb", metavar="VERB")

    # -- sim ---------------------------------------------------------------------------------
    s = _verb(
        sub,
        "sim",
        "the expert drives a world in the simulator; writes pictures",
        "edgedrive sim --world figure8 --laps 2 --condition dim --out runs/sim",
        description="The expert (pure pursuit on the ground truth) drives a world for --laps laps. "
        "Writes topdown.png (the driven path), conditions.png (the camera under each condition), "
        "camera.gif and summary.json under --out.",
    )
    s.add_argument("--world", default="oval", help=WORLD_HELP)
    s.add_argument("--laps", type=POSITIVE_INT, default=3, help="laps to drive (integer >= 1)")
    s.add_argument("--condition", default="nominal", help=CONDITION_HELP)
    s.add_argument("--seed", type=COUNT, default=0, help=SEED_HELP)
    s.add_argument("--out", default="runs/sim", help="output folder")
    s.set_defaults(func=_cmd_sim, outputs=lambda a: [a.out])

    # -- demo --------------------------------------------------------------------------------
    s = _verb(
        sub,
        "demo",
        "the main job: record, train, export (ONNX, INT8), drive held-out conditions, compare",
        "edgedrive demo --quick          # a one-minute smoke run of every stage\n"
        "edgedrive demo                  # the measured run (about 10 minutes on 2 cores)\n"
        "edgedrive demo signs --quick",
        description="Record simulator data under training conditions, train the fast default line "
        "model, export ONNX and INT8, drive the test track in closed loop under held-out "
        "conditions, and compare the INT8 CNN with a threshold baseline. Writes report.md, "
        "results.json and the models under --out. `edgedrive demo signs` is seed 002's "
        "scenario: sign data from the simulator, the detector trained within 15 minutes, the "
        "closed-loop sign scenarios and course.",
    )
    s.add_argument(
        "scenario",
        nargs="?",
        default="line",
        choices=["line", "signs"],
        help="line: seed 000's CNN line follower against a threshold; signs: seed 002's "
        "sign detector and controller",
    )
    s.add_argument(
        "--out",
        default=DEFAULT_DEMO_OUT,
        help="output folder; an earlier demo's output there is replaced, anything else is refused "
        "(default: runs/demo; runs/demo_signs for signs)",
    )
    s.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run (a minute or two): every stage on tiny data; its figures are not "
        "the claim's",
    )
    s.add_argument(
        "--laps",
        type=POSITIVE_INT,
        default=None,
        help="line: laps per closed-loop run (default: 10; 1 with --quick)",
    )
    s.add_argument(
        "--jobs", type=POSITIVE_INT, default=2, help="processes for recording and closed loop"
    )
    s.add_argument("--seed", type=COUNT, default=0, help=SEED_HELP)
    s.set_defaults(func=_cmd_demo)

    # -- train -------------------------------------------------------------------------------
    train = _group(
        sub,
        "train",
        "train a model (needs the train extra)",
        "train_verb",
        "TASK",
        "edgedrive train line --data runs/ds --epochs 15 --hflip --out runs/line",
    )
    s = _verb(
        train,
        "line",
        "train the line-point regressor (seed 000)",
        "edgedrive train line --data runs/ds --epochs 15 --hflip --out runs/line",
        description="Train a line-point model on a line dataset's train split and keep the "
        "epoch with the lowest val P95 error (px in the 960-px frame, the figure reported). "
        "Writes model.pt, metrics.json and loss.png under --out.",
    )
    s.add_argument(
        "--data", required=True, help="a line dataset (`edgedrive dataset build` or `import`)"
    )
    s.add_argument(
        "--model",
        default="fast",
        help="fast (linecnn at 160x64, the demo's) or resnet18 (the seed's, 224x224)",
    )
    s.add_argument("--epochs", type=POSITIVE_INT, default=15, help="passes over the train split")
    s.add_argument("--out", required=True, help="output folder for model.pt, metrics.json")
    s.add_argument("--batch-size", type=POSITIVE_INT, default=24, help="images per step")
    s.add_argument(
        "--lr", type=_number(float, 0.0, above=True), default=1e-3, help="Adam learning rate"
    )
    s.add_argument(
        "--lr-schedule",
        default="cosine",
        choices=["constant", "cosine"],
        help="constant (the seed's) or a cosine decay to 0 over the run",
    )
    s.add_argument(
        "--hflip", action="store_true", help="random horizontal flip, the label x mirrored"
    )
    s.add_argument(
        "--augment",
        default="wide",
        choices=["seed", "wide"],
        help="seed: ColorJitter(0.3, 0.3, 0.3, 0.3); wide: brightness 0.25-1.9, contrast 0.5-1.5",
    )
    s.add_argument(
        "--loss",
        default="smooth_l1",
        choices=["mse", "l1", "smooth_l1"],
        help="training loss on the normalized point (mse is the seed's; smooth_l1, the demo's, "
        "is less pulled by the few frames whose line leaves at the image edge)",
    )
    s.add_argument(
        "--weights",
        default=None,
        help="local ResNet18 state-dict file to start from; nothing is downloaded "
        "(default: random initialization)",
    )
    s.add_argument(
        "--workers",
        type=COUNT,
        default=0,
        help="DataLoader worker processes (0: load in the training process)",
    )
    s.add_argument("--seed", type=COUNT, default=0, help="random seed of initialization and order")
    s.set_defaults(func=_cmd_train_line)

    # -- export ------------------------------------------------------------------------------
    export = _group(
        sub,
        "export",
        "export to ONNX and INT8 (needs the train extra)",
        "export_verb",
        "TASK",
        "edgedrive export line --checkpoint runs/line/model.pt --out runs/line/model.onnx",
    )
    s = _verb(
        export,
        "line",
        "export a line checkpoint to ONNX (opset 11 by default), INT8 through the accuracy gate",
        "edgedrive export line --checkpoint runs/line/model.pt --out runs/line/model.onnx "
        "--int8 --data runs/ds",
    )
    s.add_argument("--checkpoint", required=True, help="model.pt from `edgedrive train line`")
    s.add_argument(
        "--out", required=True, help="model.onnx path; INT8 goes beside it as .int8.onnx"
    )
    s.add_argument(
        "--opset",
        type=_number(int, 7),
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
        help="dataset for calibration (train split) and the gate (val split); needed by --int8 "
        "and --x3 (default: none)",
    )
    s.add_argument(
        "--x3",
        action="store_true",
        help="also write the X3 board's hb_mapper config and calibration",
    )
    s.set_defaults(func=_cmd_export_line, outputs=_export_outputs)

    # -- check -------------------------------------------------------------------------------
    check = _group(
        sub,
        "check",
        "check a deployed model on this machine (no torch needed)",
        "check_verb",
        "WHAT",
        "edgedrive check model runs/line/model.int8.onnx",
    )
    s = _verb(
        check,
        "model",
        "rerun a line model's stored reference frames on this CPU (the load-time self-check)",
        "edgedrive check model runs/line/model.int8.onnx",
        description="Rerun the reference frames that `edgedrive export line` stored in the model, "
        "on this machine's CPU kernels, and compare the line points with the exporting "
        "machine's. Exit 1 when they differ by more than the stored tolerance.",
    )
    s.add_argument("model", help="an ONNX line model (FP32 or INT8)")
    s.add_argument("--threads", type=POSITIVE_INT, default=1, help="ONNX Runtime intra-op threads")
    s.set_defaults(func=_cmd_check_model)

    # -- worlds ------------------------------------------------------------------------------
    s = _verb(
        sub,
        "worlds",
        "list the built-in worlds, robots, appearance conditions and controllers",
        "edgedrive worlds",
    )
    s.set_defaults(func=_cmd_worlds)

    # -- record ------------------------------------------------------------------------------
    s = _verb(
        sub,
        "record",
        "drive the simulator and record a rosbag2/MCAP bag",
        "edgedrive record --world oval --driver wander --duration 60 --out runs/bags/oval1\n"
        "edgedrive record --robot turtlebot4 --image-topic /oakd/rgb/preview/image_raw "
        "--out runs/bags/tb4",
        description="Record camera, scan, command, odometry and ground truth from the simulator "
        "into a rosbag2 folder (metadata.yaml + MCAP) that `ros2 bag play` and Foxglove open. "
        "Ctrl-C or SIGTERM stops it, closes the bag cleanly and marks it as interrupted; a "
        "kill loses at most the last --chunk-seconds, which `edgedrive bag recover` shows.",
    )
    s.add_argument("--world", default="oval", help=WORLD_HELP)
    s.add_argument(
        "--driver",
        default="expert",
        choices=["expert", "wander"],
        help="expert: pure pursuit; wander: expert plus a random weave (varied labels)",
    )
    s.add_argument(
        "--duration",
        type=_number(float, 0.0, 86400.0, above=True),
        default=60.0,
        help="simulated seconds to record (> 0, at most a day)",
    )
    s.add_argument("--condition", default="nominal", help=CONDITION_HELP)
    s.add_argument(
        "--robot",
        default="originbot",
        help="built-in robot (originbot, turtlebot4, donkey; see `edgedrive worlds`) or a "
        "robot YAML file",
    )
    s.add_argument("--seed", type=COUNT, default=0, help=SEED_HELP)
    s.add_argument(
        "--compression",
        default="zstd",
        choices=["none", "lz4", "zstd"],
        help="MCAP chunk compression",
    )
    s.add_argument(
        "--image-format",
        default="jpeg",
        choices=["raw", "jpeg"],
        help="raw: sensor_msgs/Image on /image_raw; jpeg: CompressedImage on /image_raw/compressed",
    )
    s.add_argument(
        "--jpeg-quality",
        type=_number(int, 0, 100),
        default=90,
        help="JPEG quality 0-100 of the camera frames (--image-format jpeg)",
    )
    s.add_argument(
        "--image-topic",
        default=None,
        help="camera topic name, to record under a robot's names (default: /image_raw, or "
        "/image_raw/compressed with --image-format jpeg)",
    )
    s.add_argument(
        "--cmd-topic",
        default=None,
        help="command topic name (default: /cmd_vel, or /cmd_car for the donkey)",
    )
    s.add_argument(
        "--chunk-seconds",
        type=_number(float, 0.0, 3600.0, above=True),
        default=1.0,
        help="finish an MCAP chunk once it spans this much recorded time: a kill (SIGKILL, a "
        "crash) loses at most about this much (`bag recover` keeps the rest)",
    )
    s.add_argument("--scan-topic", default=None, help="lidar topic name (default: /scan)")
    s.add_argument("--odom-topic", default=None, help="odometry topic name (default: /odom)")
    s.add_argument(
        "--out", required=True, help="bag folder to create (must not exist, or be empty)"
    )
    s.set_defaults(func=_cmd_record)

    # -- eval --------------------------------------------------------------------------------
    s = _verb(
        sub,
        "eval",
        "closed-loop line following in the simulator, scored against ground truth",
        "edgedrive eval --model runs/line/model.int8.onnx,threshold --conditions dim,bright "
        "--laps 3 --out runs/eval",
        description="Drive every (world, model, condition, controller) combination for --laps laps "
        "and write results.json, trajectories.png and a camera GIF with the predicted (red) and "
        "true (green) line points. A lap fails beyond 0.15 m from the line or after 5 s without "
        "progress; the next lap then starts from a reset pose. Every name and file is checked "
        "before the first run.",
    )
    s.add_argument(
        "--world",
        default="test_track",
        help="world name(s) or YAML file(s), comma-separated (see `edgedrive worlds`)",
    )
    s.add_argument(
        "--model",
        required=True,
        help="ONNX model file(s) from `edgedrive export line`, or 'threshold' for the tuned "
        "baseline; comma-separated",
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
        help="seed, pd, pursuit or a controller YAML file; comma-separated",
    )
    s.add_argument("--seed", type=COUNT, default=0, help=SEED_HELP)
    s.add_argument("--jobs", type=POSITIVE_INT, default=2, help="runs in parallel (processes)")
    s.add_argument("--out", default="runs/eval", help="output folder")
    s.set_defaults(func=_cmd_eval, outputs=lambda a: [a.out])

    # -- bag ---------------------------------------------------------------------------------
    bag = _group(
        sub,
        "bag",
        "inspect and recover bags",
        "bag_verb",
        "VERB",
        "edgedrive bag info runs/bags/oval1",
    )
    s = _verb(
        bag,
        "info",
        "topics, types and message counts; whether the bag is damaged or was interrupted",
        "edgedrive bag info runs/bags/oval1",
        description="Topics, types and message counts of a bag. Every chunk's CRC is checked "
        "(the whole file is read): exit 1 when any is damaged, with `edgedrive bag recover` to "
        "salvage the rest. A recording stopped by Ctrl-C or SIGTERM is shown as interrupted.",
    )
    s.add_argument("bag", help="a bag folder (metadata.yaml + MCAP) or an .mcap file")
    s.set_defaults(func=_cmd_bag_info)
    s = _verb(
        bag,
        "recover",
        "recover a recording killed mid-write or damaged: every intact chunk is kept",
        "edgedrive bag recover runs/bags/crashed --out runs/bags/crashed_ok",
        description="Copy every message of every intact chunk (its CRC checked) into a new, "
        "complete bag. A damaged chunk is skipped and counted with its time span, and reading "
        "resumes at the next intact chunk; the unfinished end of a killed recording is "
        "discarded. Exit 1 when nothing could be salvaged.",
    )
    s.add_argument("bag", help="the bag folder or .mcap file to read")
    s.add_argument("--out", default=None, help="output bag (default: <bag>_recovered)")
    s.set_defaults(func=_cmd_bag_recover)

    # -- dataset -----------------------------------------------------------------------------
    ds = _group(
        sub,
        "dataset",
        "build, import, export and inspect datasets",
        "dataset_verb",
        "VERB",
        "edgedrive dataset build runs/bags/* --out runs/ds --every 2\n"
        "edgedrive dataset validate runs/ds",
    )
    s = _verb(
        ds,
        "build",
        "build a dataset from bags (line: auto-labelled from the simulator's ground truth)",
        "edgedrive dataset build runs/bags/* --out runs/ds --every 2 --val-session oval2\n"
        "edgedrive dataset build runs/bags/tb4 --task drive --image-topic "
        "/oakd/rgb/preview/image_raw --out runs/drive",
        description="Build a dataset from bags, one session per bag (its folder name). line: "
        "each camera frame labelled from /sim/ground_truth; drive: each frame paired with the "
        "command (ApproximateTime, queue 10, slop 0.2 s). Sessions go to val by a hash of their "
        "name (or --val-session); when none does, the longest session is split by time, its "
        "last --val-fraction in val after a 2 s gap, and the summary says so.",
    )
    s.add_argument("bags", nargs="+", help="bag folders (or .mcap files), one session each")
    s.add_argument(
        "--task",
        default="line",
        choices=["line", "drive"],
        help="line: the line point from the ground truth; drive: the recorded command",
    )
    s.add_argument("--out", required=True, help="dataset folder to write")
    s.add_argument(
        "--every", type=POSITIVE_INT, default=1, help="keep every Nth synchronized frame"
    )
    s.add_argument(
        "--val-fraction",
        type=FRACTION,
        default=0.2,
        help="share of sessions (0-1) put in val by name; the time split's share of its session",
    )
    s.add_argument(
        "--val-session",
        action="append",
        default=[],
        metavar="NAME",
        help="put this session (a bag's folder name) in val; repeat for more (default: by hash)",
    )
    s.add_argument("--strict", action="store_true", help="a skipped frame is an error")
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the dataset already in --out (only files a dataset build or import wrote; "
        "refused if --out holds anything else)",
    )
    s.add_argument(
        "--image-topic",
        default=None,
        help="camera topic, sensor_msgs/Image or CompressedImage (default: /image_raw or "
        "/image_raw/compressed)",
    )
    s.add_argument(
        "--cmd-topic",
        default=None,
        help="drive task: command topic, Twist, TwistStamped or CarCommand (default: /cmd_vel "
        "or /cmd_car)",
    )
    s.set_defaults(func=_cmd_dataset_build)
    s = _verb(
        ds,
        "import",
        "import xy_ folders, YOLO folders, Donkey tubs or a seed-001 pickle",
        "edgedrive dataset import xy ~/jetbot/dataset_xy --rescale --out runs/jetbot\n"
        "edgedrive dataset import yolo ~/signs_yolo --missing-label empty --out runs/signs",
    )
    s.add_argument(
        "format",
        choices=["xy", "yolo", "donkey", "pickle"],
        help="xy: xy_XXX_YYY_<uuid>.jpg folders; yolo: images/ + labels/; donkey: tub v2; "
        "pickle: seed 001's index",
    )
    s.add_argument("sources", nargs="+", help="folders (or the pickle file) to import")
    s.add_argument("--out", required=True, help="dataset folder to write")
    s.add_argument(
        "--val-fraction", type=FRACTION, default=0.1, help="share of sessions (0-1) put in val"
    )
    s.add_argument("--strict", action="store_true", help="a skipped file is an error")
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the dataset already in --out (only files a dataset build or import wrote; "
        "refused if --out holds anything else)",
    )
    s.add_argument(
        "--rescale",
        action="store_true",
        help="xy: resize images of another size (JetBot's 224x224) to the 960x224 crop, "
        "scaling the labels",
    )
    s.add_argument(
        "--missing-label",
        choices=["skip", "empty"],
        default=None,
        help="yolo: an image without a label file is skipped, or imported as an image with no "
        "boxes (default: skip)",
    )
    s.set_defaults(func=_cmd_dataset_import)
    s = _verb(
        ds,
        "export",
        "export to xy_ folders or YOLO format",
        "edgedrive dataset export xy runs/ds --split val --out runs/ds_xy",
    )
    s.add_argument("format", choices=["xy", "yolo"], help="xy (line task) or yolo (boxes task)")
    s.add_argument("path", help="an edgedrive dataset folder")
    s.add_argument("--out", required=True, help="folder to write")
    s.add_argument("--split", default=None, help="train, val or test only (default: every split)")
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier export in --out (never the source or other files)",
    )
    s.set_defaults(func=_cmd_dataset_export)
    s = _verb(
        ds,
        "info",
        "counts per split, task, condition and session; label histograms",
        "edgedrive dataset info runs/ds",
    )
    s.add_argument("path", help="an edgedrive dataset folder")
    s.set_defaults(func=_cmd_dataset_info)
    s = _verb(
        ds,
        "preview",
        "a contact-sheet PNG with the labels drawn",
        "edgedrive dataset preview runs/ds --out runs/ds.png -n 24",
    )
    s.add_argument("path", help="an edgedrive dataset, an xy_ folder or a YOLO folder")
    s.add_argument("--out", default="preview.png", help="PNG file to write")
    s.add_argument("-n", type=POSITIVE_INT, default=16, help="samples to show, spread evenly")
    s.add_argument("--split", default=None, help="train, val or test only (default: every split)")
    s.set_defaults(func=_cmd_dataset_preview)
    s = _verb(
        ds,
        "validate",
        "check every image and label; non-zero exit on any problem",
        "edgedrive dataset validate runs/ds",
    )
    s.add_argument("path", help="an edgedrive dataset, an xy_ folder or a YOLO folder")
    s.add_argument(
        "--format",
        default="auto",
        choices=["auto", "edgedrive", "xy", "yolo"],
        help="the folder's format; auto tells them apart",
    )
    s.set_defaults(func=_cmd_dataset_validate)
    return p


class _ClosedPipeGuard:
    """A standard stream whose reader may go away (``edgedrive ... | head``).

    A write to a closed pipe raises BrokenPipeError; here it points the stream's file
    descriptor at /dev/null instead (the recipe of Python's signal documentation), so the
    command finishes its work, keeps what it wrote and exits as it would have, and the
    interpreter's final flush does not fail either. Everything else is the wrapped stream's.
    """

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.broken = False

    def _silence(self) -> None:
        self.broken = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, self._stream.fileno())
        finally:
            os.close(devnull)

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._silence()
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._silence()

    def __getattr__(self, name: str) -> object:
        return getattr(self._stream, name)


def _guarded(stream: TextIO) -> TextIO:
    """``stream`` guarded against a closed pipe when it is a real file (not a test capture)."""
    try:
        stream.fileno()
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError
        return stream
    return _ClosedPipeGuard(stream)  # type: ignore[return-value]


def main(argv: Sequence[str] | None = None) -> int:
    """Run one verb; the exit code. stdout and stderr survive their reader going away."""
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _guarded(sys.stdout), _guarded(sys.stderr)
    try:
        return _main(argv)
    except BrokenPipeError:  # a pipe other than stdout and stderr: still no traceback
        return 1
    finally:
        # Flushed while guarded: a pipe-buffered stdout meets a closed pipe only here.
        for guard in (sys.stdout, sys.stderr):
            if isinstance(guard, _ClosedPipeGuard):
                guard.flush()
        sys.stdout, sys.stderr = saved


def _main(argv: Sequence[str] | None) -> int:
    from edgedrive.data.bag_messages import BagError
    from edgedrive.data.dataset import DatasetError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from edgedrive.outputs import removed_on_failure

    outputs = getattr(args, "outputs", None)
    try:
        # A run that fails leaves no empty or half-written output behind (what was there stays).
        with removed_on_failure(*(outputs(args) if outputs else [])):
            return int(args.func(args))
    except ConfigError as err:
        print(f"edgedrive {args.verb}: error: {err}", file=sys.stderr)
        return 2
    except (BagError, DatasetError, FileExistsError, FileNotFoundError, ValueError) as err:
        print(f"edgedrive {args.verb}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
