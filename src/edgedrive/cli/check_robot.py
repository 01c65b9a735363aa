"""``check robot PROFILE``: is the robot ready for a launch profile, before it drives."""

from __future__ import annotations

import argparse

from edgedrive.cli import common as c

SECONDS = c.number(float, 0.0, 600.0, above=True)
NON_NEGATIVE = c.number(float, 0.0)


def _cmd_check_robot(a: argparse.Namespace) -> int:
    from edgedrive.ros.check.run import check_robot
    from edgedrive.ros.check.verdicts import Tolerances

    tol = Tolerances(
        stamp_behind_s=a.stamp_tolerance,
        rate_fraction=a.rate_fraction,
        intrinsics=a.intrinsics_tolerance,
    )
    return check_robot(
        a.profile,
        overrides=a.param or (),
        renames=a.topic or (),
        timeout_s=a.timeout,
        use_sim_time=True if a.use_sim_time else None,
        tolerances=tol,
        dry=not a.no_dry_run,
        dry_timeout_s=a.dry_run_timeout,
        threads=a.threads,
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``check robot`` to the ``check`` group."""
    s = c.verb(
        c.group(sub, "check"),
        "robot",
        "check that the robot serves a launch profile's topics, types, rates, camera and "
        "clock, that its models pass their self-check here, and dry-run it with the motors off",
        "edgedrive check robot tb4-line\n"
        "edgedrive check robot my-originbot.yaml --timeout 10 --topic /image_raw:=/cam/image_raw",
        description="Run on the robot (or a PC on its network) before `edgedrive up PROFILE`. "
        "Prints one PASS/FAIL line per check, with what to do on a FAIL, then a verdict line; "
        "exit 1 when any fails. Topics: each one the profile needs from the robot's own "
        "drivers is published with its type (a Twist/TwistStamped mismatch is named, with "
        "the cmd_type to set), at its rate, and each motor command is taken by a driver of "
        "its type. Camera: frame size and camera_info (size, intrinsics) against the node's "
        "camera profile. Stamps: within tolerance of this machine's clock (/clock under "
        "use_sim_time). Models: each node's ONNX self-check on this CPU. Dry run: the "
        "profile's nodes run without the motor drivers, their commands remapped under "
        "/edgedrive_check and printed; nothing reaches the motors. docs/robots.md, "
        '"check robot".',
    )
    s.add_argument("profile", help="a built-in profile (`edgedrive up --list`) or a YAML file")
    s.add_argument(
        "--timeout",
        type=SECONDS,
        default=5.0,
        help="longest to listen to the robot's topics, s (ends sooner once each is measured)",
    )
    s.add_argument(
        "--topic",
        action="append",
        metavar="/OLD:=/NEW",
        help="check (and dry-run) the profile with topic OLD moved to NEW, as a remap in a "
        "copy of the profile would; repeatable (default: none)",
    )
    s.add_argument(
        "-p",
        "--param",
        action="append",
        metavar="NODE.PARAM:=VALUE",
        help="a node parameter override, as `edgedrive up -p` takes it; repeatable (default: none)",
    )
    s.add_argument(
        "--use-sim-time",
        action="store_true",
        help="compare stamps with /clock (a simulator as the robot), whatever the profile says",
    )
    s.add_argument(
        "--stamp-tolerance",
        type=NON_NEGATIVE,
        default=0.5,
        help="s a message's stamp may be behind the clock when it arrives",
    )
    s.add_argument(
        "--rate-fraction",
        type=c.number(float, 0.0, 1.0, above=True),
        default=1.0,
        help="the share of each topic's needed rate that passes",
    )
    s.add_argument(
        "--intrinsics-tolerance",
        type=c.FRACTION,
        default=0.05,
        help="relative difference of camera_info's fx, fy (cx, cy: of the size) to the profile",
    )
    s.add_argument("--no-dry-run", action="store_true", help="skip the motors-off dry run")
    s.add_argument(
        "--dry-run-timeout",
        type=SECONDS,
        default=30.0,
        help="longest the dry run waits for commands, s (nodes loading models take a while)",
    )
    s.add_argument(
        "--threads",
        type=c.POSITIVE_INT,
        default=1,
        help="ONNX Runtime threads for a model whose node sets none",
    )
    s.set_defaults(func=_cmd_check_robot)
