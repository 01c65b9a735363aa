"""The one way edgedrive starts ROS 2: discovery kept on this host unless the user says otherwise.

DDS discovery multicasts on every network interface by default. ``ros_context`` sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` before rclpy initializes, unless the user has set
a discovery range (``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_STATIC_PEERS`` or the older
``ROS_LOCALHOST_ONLY``): on a real robot they will, to reach the robot from a PC.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, MutableMapping, Sequence
from contextlib import contextmanager
from typing import Any

from edgedrive.errors import UserError

RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
# Any of these set by the user means they chose how far discovery reaches.
USER_RANGE_VARS = (RANGE_VAR, "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")
INSTALL_HINT = (
    "pip install 'edgedrive[ros]' (ROS 2 Jazzy wheels from PyPI), or source a ROS 2 Jazzy install"
)


class RosUnavailableError(UserError, RuntimeError):
    """rclpy (the ``ros`` extra) is not importable here; the message says how to install it."""


def discovery_environment(env: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set the discovery range in ``env`` (default ``os.environ``) unless the user set one.

    Returns the variables this call set (empty when the user's choice stands). Child
    processes started with ``env`` inherit the same range.
    """
    env = os.environ if env is None else env
    if any(env.get(v) for v in USER_RANGE_VARS):
        return {}
    env[RANGE_VAR] = "LOCALHOST"
    return {RANGE_VAR: "LOCALHOST"}


def import_rclpy() -> Any:
    """``rclpy``, or RosUnavailableError naming what failed and how to install it."""
    try:
        import rclpy
    except ImportError as err:  # also the wheels' missing shared libraries (an ImportError)
        raise RosUnavailableError(f"ROS 2 is not available ({err}); {INSTALL_HINT}") from None
    return rclpy


@contextmanager
def ros_context(
    args: Sequence[str] | None = None,
    domain_id: int | None = None,
    own_signals: bool = False,
) -> Iterator[Any]:
    """An initialized ``rclpy.context.Context`` of its own, shut down on exit.

    ``args``: ROS command-line arguments (``--ros-args -r old:=new -p name:=value
    --params-file f.yaml``). ``domain_id``: the DDS domain (default: ``ROS_DOMAIN_ID`` or 0).
    A context per caller lets tests and tools run several ROS sessions in one process.
    ``own_signals``: the caller handles SIGINT and SIGTERM itself (a node that must publish a
    stop before the context goes down); otherwise rclpy's handlers shut the context down.
    """
    discovery_environment()
    rclpy = import_rclpy()
    from rclpy.context import Context

    ctx = Context()
    kwargs: dict[str, Any] = {"context": ctx, "args": list(args) if args is not None else None}
    if domain_id is not None:
        kwargs["domain_id"] = domain_id
    if own_signals:
        from rclpy.signals import SignalHandlerOptions

        kwargs["signal_handler_options"] = SignalHandlerOptions.NO
    rclpy.init(**kwargs)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
