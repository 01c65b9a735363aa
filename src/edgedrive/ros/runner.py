"""Runs an edgedrive node process: parameters, signals, a stop on the way out, diagnostics.

Every node is a :class:`NodeAdapter` around one ROS-free core class. :func:`run_node` owns the
process: it starts ROS through :func:`~edgedrive.ros.context.ros_context`, spins until SIGINT
or SIGTERM, then calls :meth:`NodeAdapter.on_stop` while the context is still up (a node that
commands the robot publishes a zero Twist there), and exits 0. An exception in a callback
also ends in ``on_stop``, then exit 1: a crashed node stops the robot, it never leaves the
last command standing.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from edgedrive.ros.context import ros_context
from edgedrive.ros.qos import command_qos
from edgedrive.ros.telemetry import Telemetry, diagnostic_status

DIAGNOSTICS_PERIOD_S = 1.0
FLUSH_S = 0.2  # after the stop is published: time for reliable QoS to deliver it


class NodeAdapter:
    """Base of the edgedrive nodes: an rclpy node, its parameters and its telemetry.

    ``defaults``: parameter name -> default value (its type is the parameter's type). Values
    come from ``--ros-args -p name:=value`` or ``--params-file`` (``node_name: ros__parameters:``).
    """

    name = "edgedrive_node"
    defaults: Mapping[str, Any] = {}

    def __init__(self, ctx: Any, name: str | None = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = rclpy.create_node(name or self.name, context=ctx)
        self.params = {
            key: self.node.declare_parameter(key, value).value
            for key, value in self.defaults.items()
        }
        self.telemetry = Telemetry()
        self._diag = self.node.create_publisher(DiagnosticArray, "/diagnostics", command_qos())
        self.node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)

    def now(self) -> float:
        """This node's clock (sim time under ``use_sim_time``), s."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def health(self) -> tuple[bool, str]:
        """(ok, message) for the diagnostics; subclasses say what is wrong."""
        return True, ""

    def publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        ok, message = self.health()
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = [
            diagnostic_status(
                self.node.get_fully_qualified_name(), self.telemetry.snapshot(), ok, message
            )
        ]
        self._diag.publish(msg)

    def on_stop(self) -> None:
        """Called once on the way out, ROS still up: publish the safe state (zero Twist)."""

    def close(self) -> None:
        self.node.destroy_node()


def _ros_args(argv: Sequence[str]) -> list[str]:
    """``argv`` as rclpy takes it: everything is ROS arguments (remaps, parameters)."""
    argv = list(argv)
    return argv if not argv or argv[0] == "--ros-args" else ["--ros-args", *argv]


def run_node(
    factory: Callable[[Any], NodeAdapter],
    argv: Sequence[str] = (),
    domain_id: int | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run one node until SIGINT/SIGTERM (or ``stop`` is set); 0, or 1 after a crash."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    with ros_context(_ros_args(argv), domain_id=domain_id, own_signals=True) as ctx:
        from rclpy.executors import SingleThreadedExecutor

        adapter = factory(ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(adapter.node)
        status = 0
        try:
            while not stop.is_set() and ctx.ok():
                executor.spin_once(timeout_sec=0.05)
        except Exception as err:  # a bug in a callback: stop the robot, then report it
            print(f"{adapter.node.get_name()}: crashed: {err!r}", file=sys.stderr)
            import traceback

            traceback.print_exc()
            status = 1
        finally:
            adapter.on_stop()
            t_end = time.monotonic() + FLUSH_S
            while time.monotonic() < t_end and ctx.ok():
                try:
                    executor.spin_once(timeout_sec=0.02)
                except Exception:  # the crashed callback again: the stop is out, keep flushing
                    status = 1
            executor.shutdown()
            adapter.close()
    return status
