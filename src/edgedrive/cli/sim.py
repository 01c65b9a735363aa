"""Simulator verbs: ``sim`` (the expert drives a world), ``worlds`` (what is built in), ``record`` (a bag)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgedrive.cli.common import (
    CONDITION_HELP,
    COUNT,
    POSITIVE_INT,
    SEED_HELP,
    WORLD_HELP,
    add_config_file,
    config_arg,
    config_from_args,
    local_outputs,
    number,
    verb,
)
from edgedrive.cli.engine import add_episode_flags
from edgedrive.data.record_config import RecordConfig
from edgedrive.runconfig import build_config


def _cmd_sim(a: argparse.Namespace) -> int:
    from edgedrive.pipelines.sim_drive import run_sim_demo
    from edgedrive.storage.paths import output_folder

    if a.view:  # the drive served live to Foxglove (edgedrive.view.sim), no ROS
        from edgedrive.cli.view import sim_view

        with sim_view(a) as view, output_folder(a.out) as out:
            s = run_sim_demo(
                str(out), world=a.world, laps=a.laps, condition=a.condition, seed=a.seed, view=view
            )
    else:
        with output_folder(a.out) as out:  # a URL: staged, uploaded at the end
            s = run_sim_demo(
                str(out), world=a.world, laps=a.laps, condition=a.condition, seed=a.seed
            )
    print(
        f"{s['world']}: {s['laps_completed']} laps, {s['sim_time_s']:.1f} s simulated in "
        f"{s['wall_time_s']:.1f} s ({s['steps_per_s']:.0f} steps/s); cross-track error "
        f"mean {100 * s['mean_abs_cross_track_error_m']:.1f} cm, max {100 * s['max_abs_cross_track_error_m']:.1f} cm"
    )
    print(f"wrote {a.out}/topdown.png, conditions.png, camera.gif, summary.json")
    return 0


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


#: A recording bound for a bucket is split every this many seconds unless told otherwise, so
#: that its files are uploaded while it goes on.
BUCKET_SPLIT_S = 60.0


def _split(a: argparse.Namespace) -> dict:
    """The split settings for the bag writer: the flags, or :data:`BUCKET_SPLIT_S` for a bucket."""
    from edgedrive.storage.urls import is_remote

    seconds, size = a.max_bag_duration, a.max_bag_size
    if seconds is None and size is None and is_remote(a.out):
        seconds = BUCKET_SPLIT_S
    return {"split_seconds": seconds, "split_bytes": size}


def _cmd_record_ros(a: argparse.Namespace) -> int:
    from edgedrive.ros.live_record import record_topics
    from edgedrive.storage.paths import output_recording

    # An s3:// or gs:// --out: each finished file is uploaded while the recording goes on.
    with output_recording(a.out) as dest:
        r = record_topics(
            a.ros,
            dest.path,
            duration_s=a.duration_s,
            compression=a.compression or "zstd",
            chunk_seconds=a.chunk_seconds or 1.0,
            on_file=dest.on_file,
            **_split(a),
        )
        r.out = a.out
        print(r.describe())
    if r.interrupted:
        print(f"edgedrive record: stopped by {r.interrupted}; {a.out} is closed", file=sys.stderr)
    return 1 if (r.unknown or r.missing or r.dropped) else 0


def _cmd_record(a: argparse.Namespace) -> int:
    from edgedrive.cli.engine import run_record_episodes, wants_episodes
    from edgedrive.sim.record import Terminated, format_summary, record_sim
    from edgedrive.storage.paths import output_recording

    if a.ros:
        return _cmd_record_ros(a)
    cfg = config_from_args(RecordConfig, a)
    if wants_episodes(a):  # many bags, on the local pool or Ray (edgedrive.scale)
        return run_record_episodes(a, cfg)
    topics = _record_topics(a, cfg)
    if topics:  # the topic flags go on top of the file's topics
        cfg = build_config(
            RecordConfig, None, {**cfg.model_dump(), "topics": {**cfg.topics, **topics}}
        )
    try:
        # An s3:// or gs:// --out is recorded locally, each finished file uploaded at once.
        with output_recording(a.out) as dest:
            summary, facts = record_sim(dest.path, cfg, on_file=dest.on_file, **_split(a))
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


def _record_topics(a: argparse.Namespace, cfg: RecordConfig) -> dict[str, str]:
    """The topic names given on the command line, by the recorder's message kind."""
    image_kind = "image_jpeg" if cfg.image_format == "jpeg" else "image"
    given = {
        image_kind: a.image_topic,
        "car" if cfg.robot == "donkey" else "cmd_vel": a.cmd_topic,
        "scan": a.scan_topic,
        "odom": a.odom_topic,
    }
    return {k: v for k, v in given.items() if v}


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    # -- sim ---------------------------------------------------------------------------------
    s = verb(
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
    s.add_argument("--out", default="runs/sim", help="output folder (or s3://, gs:// URL)")
    from edgedrive.cli.view import add_sim_view_flags

    add_sim_view_flags(s)
    s.set_defaults(func=_cmd_sim, outputs=local_outputs)

    # -- worlds ------------------------------------------------------------------------------
    s = verb(
        sub,
        "worlds",
        "list the built-in worlds, robots, appearance conditions and controllers",
        "edgedrive worlds",
    )
    s.set_defaults(func=_cmd_worlds)

    # -- record ------------------------------------------------------------------------------
    s = verb(
        sub,
        "record",
        "drive the simulator and record a rosbag2/MCAP bag",
        "edgedrive record --world oval --driver wander --duration 60 --out runs/bags/oval1\n"
        "edgedrive record --robot turtlebot4 --image-topic /oakd/rgb/preview/image_raw "
        "--out runs/bags/tb4\n"
        "edgedrive record --ros /image_raw/compressed /cmd_vel /odom --out runs/bags/robot1\n"
        "edgedrive record --ros /image_raw /odom --max-bag-duration 30 --out s3://fleet/bags/r1",
        description="Record camera, scan, command, odometry and ground truth from the simulator "
        "into a rosbag2 folder (metadata.yaml + MCAP) that `ros2 bag play` and Foxglove open. "
        "Ctrl-C or SIGTERM stops it, closes the bag cleanly and marks it as interrupted; a "
        "kill loses at most the last --chunk-seconds, which `edgedrive bag recover` shows. "
        "The recording's settings are saved as config.yaml in the bag folder (rosbag2 tools "
        "ignore it); --config FILE reads them back, flags given on top win.",
    )
    add_config_file(s, RecordConfig)
    config_arg(s, RecordConfig, "world", "--world", help=WORLD_HELP)
    config_arg(
        s,
        RecordConfig,
        "driver",
        "--driver",
        choices=["expert", "wander", "human"],
        help="expert: pure pursuit; wander: expert plus a random weave (varied labels); human: "
        "the simulated human (reaction delay, steering drift, uneven speed)",
    )
    config_arg(
        s,
        RecordConfig,
        "duration_s",
        "--duration",
        type=number(float, 0.0, 86400.0, above=True),
        metavar="SECONDS",
        help="simulated seconds to record (> 0, at most a day)",
    )
    config_arg(s, RecordConfig, "condition", "--condition", help=CONDITION_HELP)
    config_arg(
        s,
        RecordConfig,
        "robot",
        "--robot",
        help="built-in robot (originbot, turtlebot4, donkey; see `edgedrive worlds`) or a "
        "robot YAML file",
    )
    config_arg(
        s, RecordConfig, "camera", "--camera", help="camera profile (donkey_160x120, ...) or YAML"
    )
    config_arg(s, RecordConfig, "seed", "--seed", type=COUNT, help=SEED_HELP)
    config_arg(
        s,
        RecordConfig,
        "compression",
        "--compression",
        choices=["none", "lz4", "zstd"],
        help="MCAP chunk compression",
    )
    config_arg(
        s,
        RecordConfig,
        "image_format",
        "--image-format",
        choices=["raw", "jpeg"],
        help="raw: sensor_msgs/Image on /image_raw; jpeg: CompressedImage on /image_raw/compressed",
    )
    config_arg(
        s,
        RecordConfig,
        "jpeg_quality",
        "--jpeg-quality",
        type=number(int, 0, 100),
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
    config_arg(
        s,
        RecordConfig,
        "chunk_seconds",
        "--chunk-seconds",
        type=number(float, 0.0, 3600.0, above=True),
        metavar="SECONDS",
        help="finish an MCAP chunk once it spans this much recorded time: a kill (SIGKILL, a "
        "crash) loses at most about this much (`bag recover` keeps the rest)",
    )
    s.add_argument(
        "--max-bag-duration",
        type=number(float, 0.0, 86400.0, above=True),
        default=None,
        metavar="SECONDS",
        help="split the bag into MCAP files of at most about this much recorded time, as "
        "`ros2 bag record -d` (default: no split; for an s3:// or gs:// --out, "
        f"{BUCKET_SPLIT_S:g} s, each finished file uploaded while the recording goes on)",
    )
    s.add_argument(
        "--max-bag-size",
        type=number(int, 1024),
        default=None,
        metavar="BYTES",
        help="split the bag into MCAP files of about this many bytes, as `ros2 bag record -b` "
        "(default: no split)",
    )
    s.add_argument("--scan-topic", default=None, help="lidar topic name (default: /scan)")
    s.add_argument("--odom-topic", default=None, help="odometry topic name (default: /odom)")
    s.add_argument(
        "--ros",
        nargs="+",
        metavar="TOPIC",
        default=None,
        help="record these live ROS 2 topics instead of the simulator (the ros extra), raw, "
        "until Ctrl-C or --duration s of wall time; --compression and --chunk-seconds apply "
        "(default: none, the simulator is recorded)",
    )
    s.add_argument(
        "--out", required=True, help="bag folder to create (must not exist, or be empty)"
    )
    add_episode_flags(s)
    s.set_defaults(func=_cmd_record)
