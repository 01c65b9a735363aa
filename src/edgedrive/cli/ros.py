"""ROS 2 verbs (the ``ros`` extra): ``node`` runs one node, ``up`` runs a launch profile."""

from __future__ import annotations

import argparse

from edgedrive.cli.common import verb
from edgedrive.errors import UserError


def _cmd_node(a: argparse.Namespace) -> int:
    from edgedrive.ros.nodes import NODES, resolve
    from edgedrive.ros.runner import composition_problem, node_help, run_nodes

    if a.list:
        for name, target in sorted(NODES.items()):
            print(f"  {name:18s} {target}")
        return 0
    if not a.name:
        raise UserError("give a node name (see `edgedrive node --list`) or module:Class")
    names = a.name.split("+")
    problem = composition_problem(names)
    if problem:
        raise UserError(f"{a.name!r}: {problem}")
    classes = [resolve(name) for name in names]
    if any(x in ("-h", "--help") for x in a.ros_args):
        print("\n\n".join(node_help(n, c) for n, c in zip(names, classes, strict=True)))
        return 0
    return run_nodes(classes, a.ros_args)


def _cmd_up(a: argparse.Namespace) -> int:
    from edgedrive.ros.launch import describe, up
    from edgedrive.storage.paths import refuse_url

    for flag, value in (("--ros-setup", a.ros_setup), ("--workdir", a.workdir)):
        refuse_url(value, flag, "it is a path on the robot, written into its systemd unit",
                   "give the robot's own path")  # fmt: skip
    view = _view_address(a)
    if a.install_service or a.uninstall_service:
        if view is not None:
            raise UserError(
                "--view: a live view is for a run in this terminal, not a boot service (add a "
                "view_bridge node to the profile to serve one from the service)"
            )
        from edgedrive.ros.service import run_from_args

        return run_from_args(a)
    if a.list or not a.profile:
        for name, text in describe():
            print(f"  {name:14s} {text}")
        return 0 if a.list else 2
    if a.show:
        from edgedrive.ros.launch import show

        print(show(a.profile, a.param, view), end="")
        return 0
    return up(a.profile, a.param, view)


def _view_address(a: argparse.Namespace) -> tuple[str, int] | None:
    """(host, port) of ``up --view``, or None; --view-host/--view-port without it: an error."""
    from edgedrive.web.server import LOOPBACK

    if not a.view:
        if a.view_host is not None or a.view_port is not None:
            raise UserError("--view-host and --view-port go with --view")
        return None
    if not a.show:  # here, not as a node that dies at start and stops the others
        from edgedrive.view import require_sdk

        require_sdk()
    return a.view_host or LOOPBACK, 8765 if a.view_port is None else a.view_port


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    s = verb(
        sub,
        "node",
        "run one edgedrive ROS 2 node (needs the ros extra)",
        "edgedrive node line_follower --ros-args -p model:=runs/demo/model/model.int8.onnx\n"
        "edgedrive node camera+line_follower --ros-args -p source:=/dev/video0\n"
        "edgedrive node --list",
        description="Run one node until Ctrl-C or SIGTERM; it then publishes its safe state (a "
        "zero Twist for nodes that command the robot) and exits 0. Everything after the node "
        "name is ROS arguments: -r from:=to remaps, -p name:=value, --params-file FILE. "
        "NODE+NODE runs nodes in one process: a camera given first hands its frames to the "
        "others with no DDS in between (docs/ros.md, 'Camera and follower in one process'); "
        "-p reaches every node that has the parameter, -r NODE:from:=to remaps one node.",
    )
    s.add_argument(
        "name",
        nargs="?",
        help="an edgedrive node (see --list) or module:Class; NODE+NODE+... for one process",
    )
    s.add_argument("ros_args", nargs=argparse.REMAINDER, help="ROS arguments (--ros-args ...)")
    s.add_argument("--list", action="store_true", help="list the edgedrive nodes")
    s.set_defaults(func=_cmd_node)
    s = verb(
        sub,
        "up",
        "start a set of ROS 2 nodes from a launch profile, watch them, stop them together",
        "edgedrive up line\nedgedrive up line -p line_follower.threshold:=60\n"
        "edgedrive up --show line\nedgedrive up line --view\nedgedrive up my_robot.yaml\n"
        "edgedrive up --list",
        description="Start the nodes of a launch profile (built in, a YAML file, or its s3:// "
        "or gs:// URL) as processes with their parameters and remaps, and print their output "
        "prefixed by name. Ctrl-C "
        "stops them all (each publishes its stop). A node that dies is reported, the zero "
        "command goes to the profile's stop_topics (Twist or CarCommand) and the others are "
        "stopped (exit 1).",
    )
    s.add_argument(
        "profile",
        nargs="?",
        help="a built-in profile (see --list), a YAML file or its s3:// or gs:// URL",
    )
    s.add_argument("--list", action="store_true", help="list the built-in profiles")
    s.add_argument(
        "--show",
        action="store_true",
        help="print the profile's YAML (to copy and edit), run nothing",
    )
    s.add_argument(
        "-p",
        dest="param",
        action="append",
        default=[],
        metavar="NODE.PARAM:=VALUE",
        help="set a node's parameter for this run, e.g. -p line_follower.threshold:=60 "
        "(repeatable) (default: the profile's own)",
    )
    from edgedrive.cli.view import add_view_flags

    add_view_flags(
        s,
        "also run view_bridge: the nodes' topics live in Foxglove on ws://127.0.0.1:8765 "
        "(the view extra; docs/view.md); with --show, print the profile with it",
        port=None,
    )
    g = s.add_argument_group("start on boot (a systemd unit; docs/robot_install.md)")
    x = g.add_mutually_exclusive_group()
    x.add_argument(
        "--install-service",
        action="store_true",
        help="write and enable edgedrive-PROFILE.service: starts the profile at boot, restarts "
        "it on failure, puts the motor drivers to neutral after every stop",
    )
    x.add_argument(
        "--uninstall-service", action="store_true", help="stop, disable and remove that unit"
    )
    g.add_argument("--system", action="store_true", help="a system unit (sudo), not a user unit")
    g.add_argument(
        "--service-user",
        metavar="USER",
        help="system unit: run as USER (default: $SUDO_USER, or you)",
    )
    g.add_argument(
        "--ros-setup",
        metavar="FILE",
        help="the setup.bash the unit sources, or none (default: the sourced colcon "
        "workspace's install/setup.bash, else /opt/ros/$ROS_DISTRO/setup.bash, else none)",
    )
    g.add_argument(
        "--workdir", metavar="DIR", help="the unit's working directory (default: the current one)"
    )
    g.add_argument("--dry-run", action="store_true", help="print the unit, write nothing")
    s.set_defaults(func=_cmd_up)
