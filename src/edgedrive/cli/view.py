"""``edgedrive view``: the robot's ROS topics live in Foxglove; ``sim --view``'s flags.

The view is foxglove-sdk's WebSocket server (the ``view`` extra), on 127.0.0.1:8765 unless
told otherwise. ``edgedrive view`` runs the ``view_bridge`` node (the ``ros`` extra too);
``edgedrive sim --view`` serves the simulator loop itself, with no ROS. docs/view.md.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
from collections.abc import Iterator
from typing import Any

from edgedrive.cli.common import number, verb

PORT = number(int, 0, 65535)
HOST_HELP = (
    "address to listen on; anything but loopback is reachable from the network and prints a "
    "warning (default: 127.0.0.1)"
)
OPEN_HINT = (
    "open Foxglove, then Open connection -> Foxglove WebSocket -> {url}; the layout: "
    "`edgedrive view --layout edgedrive.json`, then Layouts -> Import from file"
)


def add_view_flags(s: argparse.ArgumentParser, view_help: str, port: int | None = 8765) -> None:
    """``--view``, ``--view-host`` and ``--view-port`` on a verb. ``port`` None: the port is
    None when not given (``up`` refuses --view-port without --view), 8765 meant."""
    s.add_argument("--view", action="store_true", help=view_help)
    s.add_argument("--view-host", default=None, help="with --view: " + HOST_HELP)
    s.add_argument(
        "--view-port",
        type=PORT,
        default=port,
        help="with --view: WebSocket port (0: a free one, printed)"
        + (" (default: 8765)" if port is None else ""),
    )


def add_sim_view_flags(s: argparse.ArgumentParser) -> None:
    """``--view`` and its settings on ``edgedrive sim``."""
    add_view_flags(
        s,
        "serve the drive live to Foxglove (the view extra; no ROS needed): camera, "
        "line point, signs, scan, odometry and path, commands, collision zones, map",
    )
    s.add_argument(
        "--view-speed",
        type=number(float, 0.0, 100.0),
        default=1.0,
        metavar="FACTOR",
        help="with --view, drive at this many times real time so it can be watched (0: as "
        "fast as the CPU allows)",
    )
    s.add_argument(
        "--view-wait",
        type=number(float, 0.0, 3600.0),
        default=30.0,
        metavar="SECONDS",
        help="with --view, wait up to this long for Foxglove to connect before driving, so "
        "the drive is seen from its start (0: start at once)",
    )


@contextlib.contextmanager
def sim_view(a: argparse.Namespace) -> Iterator[Any]:
    """The ``view`` argument of ``run_sim_demo`` for ``sim --view``, its server running."""
    from edgedrive.view.server import ViewServer
    from edgedrive.view.sim import SimView
    from edgedrive.web.server import LOOPBACK

    with ViewServer(a.view_host or LOOPBACK, a.view_port) as server:
        print(f"edgedrive sim: live view on {server.url}; " + OPEN_HINT.format(url=server.url))
        if a.view_wait > 0:
            print(f"edgedrive sim: waiting up to {a.view_wait:g} s for Foxglove to connect")
        sys.stdout.flush()
        yield functools.partial(SimView, server=server, speed=a.view_speed, wait_s=a.view_wait)


def _param(name: str, value: Any) -> list[str]:
    return ["-p", f"{name}:={value}"]


def _cmd_view(a: argparse.Namespace) -> int:
    if a.layout:
        from edgedrive.storage.paths import refuse_url
        from edgedrive.view.layout import write_layout

        refuse_url(
            a.layout,
            "--layout",
            "it is a file to import into Foxglove",
            "write it here, then `edgedrive storage push` its folder if you want it in a bucket",
        )
        path = write_layout(a.layout)
        print(f"wrote {path}: in Foxglove, Layouts -> Import from file, and pick it")
        return 0
    from edgedrive.storage.paths import input_file
    from edgedrive.storage.urls import is_remote
    from edgedrive.view import require_sdk

    # The node reads these as local files (or names): a URL is fetched here first.
    for field in ("world", "camera", "collision_profile"):
        value = getattr(a, field)
        if is_remote(value):
            setattr(a, field, str(input_file(value)))
    require_sdk()
    from edgedrive.ros.nodes.view_bridge import ViewBridgeNode
    from edgedrive.ros.runner import run_node
    from edgedrive.web.server import LOOPBACK

    extra = list(a.ros_args or [])
    params = _param("host", a.host or LOOPBACK) + _param("port", a.port)
    if a.world:
        params += _param("world", a.world)
    params += _param("camera", a.camera) + _param("collision_profile", a.collision_profile)
    return run_node(ViewBridgeNode, ["--ros-args", *params, *extra])


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    s = verb(
        sub,
        "view",
        "the robot's ROS 2 topics live in Foxglove, no system ROS install (view + ros extras)",
        "edgedrive view\n"
        "edgedrive view --world test_track --port 8766\n"
        "edgedrive view --ros-args -r image_raw:=/oakd/rgb/preview/image_raw\n"
        "edgedrive view --layout edgedrive.json",
        description="Run the view_bridge node: it subscribes to the robot's topics (camera, "
        "detections, scan, odom, cmd_vel_in and cmd_vel, the collision monitor's state, "
        "/diagnostics, sim/ground_truth, the line follower's line/estimate and line/crop) and serves them to Foxglove on a WebSocket, "
        "127.0.0.1:8765 by default, until Ctrl-C. In Foxglove: Open connection -> Foxglove "
        "WebSocket -> ws://127.0.0.1:8765. --layout FILE writes the matching layout and exits. "
        "`edgedrive sim --view` serves the simulator with no ROS at all; `edgedrive up PROFILE "
        "--view` runs this node with a profile's. docs/view.md.",
    )
    s.add_argument("--host", default=None, help=HOST_HELP)
    s.add_argument("--port", type=PORT, default=8765, help="WebSocket port (0: a free one)")
    s.add_argument(
        "--world",
        default=None,
        help="a world (built-in name or YAML) to draw as the map: floor, line, signs, "
        "obstacles (default: none, the map shows the path and scan only)",
    )
    s.add_argument(
        "--camera",
        default="originbot_x3",
        help="camera profile whose line-follower crop is outlined (default: originbot_x3)",
    )
    s.add_argument(
        "--collision-profile",
        default="front_sector",
        help="collision profile (name or YAML) whose zones and lidar mounting are drawn "
        "(default: front_sector, the collision_monitor node's default)",
    )
    s.add_argument(
        "--layout",
        default=None,
        metavar="FILE",
        help="write the Foxglove layout for these channels to FILE (JSON) and exit (default: "
        "serve the view)",
    )
    # An option, not a positional: argparse's REMAINDER positional refuses a first word that
    # starts with "--" when no positional comes before it.
    s.add_argument(
        "--ros-args",
        dest="ros_args",
        nargs=argparse.REMAINDER,
        default=[],
        metavar="ARG",
        help="ROS arguments, the rest of the line: -r from:=to, -p name:=value (default: none)",
    )
    s.set_defaults(func=_cmd_view)
