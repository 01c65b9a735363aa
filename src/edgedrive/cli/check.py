"""``check pilot``: the motors-off check of a pilot on a recording (no torch needed)."""

from __future__ import annotations

import argparse

from edgedrive.cli import common as c
from edgedrive.eval.pilot_check import PilotCheckConfig

POSITIVE = c.number(float, 0.0, above=True)


def _cmd_check_pilot(a: argparse.Namespace) -> int:
    from contextlib import nullcontext

    from edgedrive.eval.pilot_check import check_pilot, format_report
    from edgedrive.storage.paths import input_file, input_path, output_folder

    cfg = c.config_from_args(PilotCheckConfig, a)
    model, bag = input_file(a.model), input_path(a.bag)  # URLs fetched, hash-checked
    with output_folder(a.out) if a.out else nullcontext(None) as out:
        report = check_pilot(
            str(model),
            str(bag),
            str(out) if out else None,
            cfg,
            image_topic=a.image_topic,
            cmd_topic=a.cmd_topic,
            threads=a.threads,
        )
    print(format_report(report))
    if a.out:
        print(f"wrote {a.out}/report.json and {', '.join(report.get('plots', [])) or 'no plots'}")
    return 0 if report["passed"] else 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``check pilot`` to the ``check`` group."""
    s = c.verb(
        c.group(sub, "check"),
        "pilot",
        "replay a recording through a pilot with the motors off and score it against the "
        "human's commands",
        "edgedrive check pilot --model runs/pilot/pilot.onnx --bag runs/bags/donkey1 "
        "--out runs/check",
        description="Pair each camera frame of a bag with the recorded human command as "
        "`dataset build --task drive` does (ApproximateTime, queue 10, slop 0.2 s), run the "
        "pilot on it, and report the steering's sign agreement, gain (slope of predicted on "
        "human, lag removed), lag (cross-correlation peak; > 0 means the pilot is later than "
        "the human), RMS error, and the inference latency, each with a PASS/FAIL line naming "
        "its threshold. Exit 1 when any fails. With --out: report.json and plots.",
    )
    s.add_argument("--model", required=True, help="a pilot ONNX file (`edgedrive export pilot`)")
    s.add_argument("--bag", required=True, help="a rosbag2 folder or .mcap file")
    s.add_argument(
        "--out", default=None, help="folder for report.json and the plots (default: print only)"
    )
    s.add_argument(
        "--image-topic",
        default=None,
        help="camera topic (default: /image_raw or /image_raw/compressed)",
    )
    s.add_argument(
        "--cmd-topic", default=None, help="human command topic (default: /cmd_vel or /cmd_car)"
    )
    s.add_argument(
        "--threads", type=c.POSITIVE_INT, default=1, help="ONNX Runtime intra-op threads"
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "deadband",
        "--deadband",
        type=c.FRACTION,
        help="|human steering| below which a sample has no sign",
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "min_sign_agreement",
        "--min-sign-agreement",
        type=c.FRACTION,
        help="least share of samples steering the human's way",
    )
    c.config_arg(
        s, PilotCheckConfig, "min_gain", "--min-gain", type=POSITIVE, help="least steering gain"
    )
    c.config_arg(
        s, PilotCheckConfig, "max_gain", "--max-gain", type=POSITIVE, help="largest steering gain"
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "max_lag_s",
        "--max-lag",
        type=c.number(float, 0.0),
        help="longest the pilot may trail the human (lag > 0), s",
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "max_lead_s",
        "--max-lead",
        type=c.number(float, 0.0),
        help="longest the pilot may lead the human (lag < 0), s",
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "max_rms",
        "--max-rms",
        type=POSITIVE,
        help="largest RMS error (normalised units)",
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "max_latency_p95_ms",
        "--max-latency-p95-ms",
        type=POSITIVE,
        help="largest p95 inference latency, ms",
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "max_angular",
        "--max-angular",
        type=POSITIVE,
        help="a recorded Twist: angular_z (rad/s) that counts as steering 1",
    )
    c.config_arg(
        s,
        PilotCheckConfig,
        "max_linear",
        "--max-linear",
        type=POSITIVE,
        help="a recorded Twist: linear_x (m/s) that counts as throttle 1",
    )
    c.add_config_file(s, PilotCheckConfig)
    s.set_defaults(func=_cmd_check_pilot, outputs=c.local_outputs)
