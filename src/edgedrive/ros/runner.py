"""Runs an edgedrive node process: parameters, signals, a stop on the way out, diagnostics.

Every node is a :class:`NodeAdapter` around one ROS-free core class. :func:`run_node` owns the
process: it starts ROS through :func:`~edgedrive.ros.context.ros_context`, spins until SIGINT
or SIGTERM, then calls :meth:`NodeAdapter.on_stop` while the context is still up (a node that
commands the robot publishes a zero Twist there), and exits 0. An exception in a callback
also ends in ``on_stop``, then exit 1: a crashed node stops the robot, it never leaves the
last command standing.

Parameters are checked before a node does anything with them (:func:`check_parameter`): the
type of the default is the parameter's type (an integer is taken for a float, ``-p
image_timeout:=5``), every float must be finite, and a parameter with a range (the node's
``ranges``, or by name for every node: :data:`NAME_RANGES`, since a huge or NaN timeout or
period switches off the stop that hangs on it) must lie inside it. A value outside refuses to
start the node with a :class:`~edgedrive.errors.UserError` naming the node, the parameter and
the range; a later ``ros2 param set`` outside it is refused the same way.
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from edgedrive.errors import UserError
from edgedrive.ros.context import ros_context
from edgedrive.ros.qos import command_qos
from edgedrive.ros.telemetry import Telemetry, diagnostic_status

DIAGNOSTICS_PERIOD_S = 1.0
#: Wall seconds between a node's status lines on stderr (and one at the end).
STATUS_PERIOD_S = 5.0
FLUSH_S = 0.2  # after the stop is published: time for reliable QoS to deliver it


@dataclass(frozen=True)
class Range:
    """The allowed values of a number parameter, both ends included, in ``unit``."""

    lo: float
    hi: float
    unit: str = ""

    def __str__(self) -> str:
        return f"[{self.lo:g}, {self.hi:g}]" + (f" {self.unit}" if self.unit else "")


#: Ranges by parameter name for every node that does not give its own: a timeout or a period
#: of 1e9 s (or NaN, which passes every comparison) disables the stop it drives.
NAME_RANGES: tuple[tuple[Callable[[str], bool], Range], ...] = (
    (lambda k: "timeout" in k, Range(0.001, 60.0, "s")),
    (lambda k: k == "period" or k.endswith("_period"), Range(0.001, 10.0, "s")),
)


def range_of(key: str, ranges: Mapping[str, Range]) -> Range | None:
    """The range of parameter ``key``: the node's own, else :data:`NAME_RANGES`'s, else none."""
    if key in ranges:
        return ranges[key]
    return next((r for match, r in NAME_RANGES if match(key)), None)


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    return f"a {type(value).__name__}"


def check_parameter(node: str, key: str, default: Any, value: Any, bound: Range | None) -> Any:
    """``value`` of parameter ``key`` of ``node`` checked against its default's type and its
    range, and converted (an integer for a float parameter becomes a float); UserError naming
    the node, the parameter, what was expected and what came."""
    where = f"{node}: parameter {key}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise UserError(f"{where} must be true or false, got {_kind(value)} {value!r}")
        return value
    if isinstance(default, (int, float)):
        want = "an integer" if isinstance(default, int) else "a number"
        if isinstance(default, int) and not isinstance(value, int) or isinstance(value, bool):
            raise UserError(f"{where} must be {want}, got {_kind(value)} {value!r}")
        if not isinstance(value, (int, float)):
            raise UserError(f"{where} must be {want}, got {_kind(value)} {value!r}")
        value = float(value) if isinstance(default, float) else value
        if not math.isfinite(value) or (bound is not None and not bound.lo <= value <= bound.hi):
            allowed = f"in {bound}" if bound is not None else "finite"
            raise UserError(f"{where} must be {want} {allowed}, got {value!r}")
        return value
    if isinstance(default, str) and not isinstance(value, str):
        raise UserError(f"{where} must be a string, got {_kind(value)} {value!r}")
    return value


class NodeAdapter:
    """Base of the edgedrive nodes: an rclpy node, its parameters and its telemetry.

    ``defaults``: parameter name -> default value (its type is the parameter's type). Values
    come from ``--ros-args -p name:=value`` or ``--params-file`` (``node_name: ros__parameters:``).
    ``ranges``: parameter name -> :class:`Range` (see the module docstring).
    """

    name = "edgedrive_node"
    defaults: Mapping[str, Any] = {}
    ranges: Mapping[str, Range] = {}

    def __init__(self, ctx: Any, name: str | None = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = rclpy.create_node(name or self.name, context=ctx)
        self.params = self._declare()
        self.node.add_on_set_parameters_callback(self._check_set)
        self.telemetry = Telemetry()
        # Inputs used but changed (a clamped command): /diagnostics' count.<reason> keys.
        self.counts: Counter[str] = Counter()
        # Motor command publishers and subscribers (ros/velocity_io.py): their type and any
        # type mismatch on their topics go into /diagnostics.
        self.velocity_ports: list[Any] = []
        self._diag = self.node.create_publisher(DiagnosticArray, "/diagnostics", command_qos())
        self.node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)

    def _declare(self) -> dict[str, Any]:
        """Declare ``defaults`` and check what came for each (UserError on the first bad one)."""
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.parameter import Parameter

        # Dynamic typing: a value of another type than the default's (an integer for a float)
        # is then ours to judge, not an rclpy exception that reads as a bug.
        any_type = ParameterDescriptor(dynamic_typing=True)
        node = self.node.get_name()
        params: dict[str, Any] = {}
        for key, default in self.defaults.items():
            value = self.node.declare_parameter(key, default, any_type).value
            checked = check_parameter(node, key, default, value, range_of(key, self.ranges))
            if type(checked) is not type(value):  # 5 -> 5.0: what `ros2 param get` shows
                self.node.set_parameters([Parameter(key, value=checked)])
            params[key] = checked
        return params

    def _check_set(self, params: list[Any]) -> Any:
        """A parameter set while running: refused when :func:`check_parameter` refuses it."""
        from rcl_interfaces.msg import SetParametersResult

        node = self.node.get_name()
        for prm in params:
            if prm.name not in self.defaults:
                continue
            try:
                check_parameter(
                    node, prm.name, self.defaults[prm.name], prm.value,
                    range_of(prm.name, self.ranges),
                )  # fmt: skip
            except UserError as err:
                return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def now(self) -> float:
        """This node's clock (sim time under ``use_sim_time``), s."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def health(self) -> tuple[bool, str]:
        """(ok, message) for the diagnostics; subclasses say what is wrong."""
        return True, ""

    def status_extra(self) -> str:
        """What this kind of node adds to its status line (the simulator: laps, cross-track)."""
        return ""

    def status_line(self) -> str:
        """One line of what the node is doing: inputs in, used, dropped by reason, its health
        (printed every :data:`STATUS_PERIOD_S` and at the end, so a run is never silent)."""
        snap = self.telemetry.snapshot()
        dropped = snap["dropped"]
        drops = sum(dropped.values())
        text = f"in {snap['received']}, used {snap['processed']} ({snap['rate_hz']:.1f} Hz)"
        if drops:
            text += (
                f", dropped {drops} ("
                + ", ".join(f"{k} {v}" for k, v in sorted(dropped.items()))
                + ")"
            )
        if snap.get("lost_in_transport"):
            text += f", lost in transport {snap['lost_in_transport']}"
        counted = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        if counted:
            text += f", {counted}"
        extra = self.status_extra()
        if extra:
            text += f"; {extra}"
        ok, message = self.health()
        return f"{text}; {'OK' if ok else 'WARN: ' + message}"

    def publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        ok, message = self.health()
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        snap = self.telemetry.snapshot()
        snap.update({f"count.{k}": v for k, v in sorted(self.counts.items())})
        warnings = []
        for port in self.velocity_ports:  # a wrong command type is a WARN, never silence
            warning = port.check()
            if warning:
                warnings.append(warning)
            snap.update(port.values())
        if warnings:
            ok, message = False, "; ".join([*warnings, message] if message else warnings)
        msg.status = [diagnostic_status(self.node.get_fully_qualified_name(), snap, ok, message)]
        self._diag.publish(msg)

    def on_stop(self) -> None:
        """Called once on the way out, ROS still up: publish the safe state (zero Twist)."""

    def close(self) -> None:
        self.node.destroy_node()


def node_help(name: str, cls: type[NodeAdapter]) -> str:
    """``edgedrive node NAME --help``: what the node is, and each parameter's type, default and
    range, from the class alone (no ROS started)."""
    doc = (cls.__doc__ or "").strip()
    if not doc or doc.startswith("See the module"):
        doc = (sys.modules[cls.__module__].__doc__ or "").strip()
    doc = doc.split("\n\n")[0]
    lines = [f"edgedrive node {name}: " + " ".join(doc.split())]
    lines.append("parameters (--ros-args -p NAME:=VALUE, or --params-file FILE):")
    width = max((len(k) for k in cls.defaults), default=0)
    for key, default in cls.defaults.items():
        bound = range_of(key, cls.ranges)
        kind = _kind(default).removeprefix("a ").removeprefix("an ")
        text = f"  {key:<{width}}  {kind:<7}  default {default!r}"
        lines.append(text + (f", range {bound}" if bound is not None else ""))
    if not cls.defaults:
        lines.append("  (none)")
    lines.append("topics are renamed with -r FROM:=TO (docs/ros.md lists each node's topics)")
    return "\n".join(lines)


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
    """Run one node until SIGINT/SIGTERM (or ``stop`` is set); 0, or 1 after a crash.

    A mistyped ROS argument (a remap without ``:=``, a missing params file) is a UserError
    naming it before rclpy starts; one rcl refuses anyway becomes the same kind of line.
    """
    return run_nodes([factory], argv, domain_id, stop)


def composition_problem(names: Sequence[str]) -> str | None:
    """What is wrong with running nodes ``names`` in one process, or None: each node once
    (two of a kind would share a name), and no motor driver beside others (a driver must
    outlive a crashed follower, stop its motors on its own watchdog and, under ``up``, get
    its board put to neutral when it ends)."""
    if not all(names):
        return "expected NODE or NODE+NODE+... (e.g. camera+line_follower)"
    if len(set(names)) < len(names):
        return "each node once (two nodes of one kind would share a name)"
    from edgedrive.hardware.motors.neutral import DRIVER_NODES

    drivers = [n for n in names if n in DRIVER_NODES]
    if drivers and len(names) > 1:
        return (
            f"run {', '.join(drivers)} as a process of its own, so that it outlives a crashed "
            "follower and stops the motors on its own watchdog"
        )
    return None


def run_nodes(
    factories: Sequence[Callable[[Any], NodeAdapter]],
    argv: Sequence[str] = (),
    domain_id: int | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run nodes composed into this process (one ROS context, one executor thread) as
    :func:`run_node` runs one: built in the order given, so that a camera node given before
    its consumers hands them its frames in process (:mod:`edgedrive.ros.intra`); ``-p``
    parameters reach every node that declares them, a params file's section its node, and
    ``-r NODE:from:=to`` remaps one node. A crash in any callback stops every node
    (each publishes its safe state, the consumers first), then exit 1."""
    from edgedrive.ros_args import check_ros_args, rcl_error_message

    check_ros_args(_ros_args(argv))
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    with contextlib.ExitStack() as stack:
        try:
            ctx = stack.enter_context(
                ros_context(_ros_args(argv), domain_id=domain_id, own_signals=True)
            )
        except Exception as err:  # rcl's own parse errors (RCLError) read as a bug otherwise
            message = rcl_error_message(err)
            if message is None:
                raise
            raise UserError(message) from None
        from rclpy.executors import SingleThreadedExecutor

        from edgedrive.ros.intra import handoff

        adapters: list[NodeAdapter] = []
        try:
            for factory in factories:
                adapters.append(factory(ctx))
        except BaseException:
            for adapter in reversed(adapters):  # a camera's pump thread must not outlive it
                adapter.on_stop()
                adapter.close()
            raise
        executor = SingleThreadedExecutor(context=ctx)
        for adapter in adapters:
            executor.add_node(adapter.node)
        status = 0
        names = [a.node.get_name() for a in adapters]
        next_status = time.monotonic() + STATUS_PERIOD_S
        try:
            while not stop.is_set() and ctx.ok():
                executor.spin_once(timeout_sec=0.05)
                if time.monotonic() >= next_status:  # wall time: lock-step sim time may crawl
                    next_status += STATUS_PERIOD_S
                    for name, adapter in zip(names, adapters, strict=True):
                        line = adapter.status_line()
                        print(f"[status] {name}: {line}", file=sys.stderr, flush=True)
        except Exception as err:  # a bug in a callback: stop the robot, then report it
            print(f"{', '.join(names)}: crashed: {err!r}", file=sys.stderr)
            import traceback

            traceback.print_exc()
            status = 1
        finally:
            # No input is answered after the stop: frames still arriving during the flush
            # below were answered with moving commands after it (tests/ros/test_ros_faults.py).
            handoff(ctx).close()  # and no frame handed over in process
            for adapter in adapters:
                for sub in list(adapter.node.subscriptions):
                    adapter.node.destroy_subscription(sub)
            for adapter in reversed(adapters):  # the consumers' stop before their camera's
                adapter.on_stop()
            t_end = time.monotonic() + FLUSH_S
            while time.monotonic() < t_end and ctx.ok():
                try:
                    executor.spin_once(timeout_sec=0.02)
                except Exception:  # the crashed callback again: the stop is out, keep flushing
                    status = 1
            executor.shutdown()
            for name, adapter in zip(names, adapters, strict=True):
                print(f"[final] {name}: {adapter.status_line()}", file=sys.stderr, flush=True)
                adapter.close()
    return status
