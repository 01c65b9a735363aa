"""The motors-off dry run: the profile's nodes without their drivers, commands moved under
:data:`~edgedrive.ros.check.needs.DRY_RUN_NS`."""

from __future__ import annotations

import contextlib
import io
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from edgedrive import messages as m
from edgedrive.ros.check.needs import (
    DRIVER_NODES,
    Needs,
    node_ports,
    profile_node_names,
    resolve_topic,
)
from edgedrive.ros.check.probe import endpoint_name, graph_node_names
from edgedrive.ros.check.verdicts import Verdict
from edgedrive.ros.launch import LaunchProfile

#: The dry run's motor commands go under this namespace, where no motor listens.
DRY_RUN_NS = "/edgedrive_check"


def dry_run_profile(profile: LaunchProfile, needs: Needs) -> tuple[LaunchProfile, dict[str, str]]:
    """``profile`` without its motor drivers, every node's motor commands remapped under
    :data:`DRY_RUN_NS`; and motor topic -> the topic its commands go to instead."""
    from edgedrive.config import validate

    motor = set(needs.motor_topics)
    moved: dict[str, str] = {}
    data = profile.model_dump()
    nodes = []
    for spec, node in zip(profile.nodes, data["nodes"], strict=True):
        if spec.node in DRIVER_NODES:
            continue
        for local, topic in needs.commands.get(spec.name, []):
            if topic in motor:
                moved[topic] = DRY_RUN_NS + topic
                node["remap"][local] = moved[topic]
        nodes.append(node)
    data["nodes"] = nodes
    data["stop_topics"] = [
        {**s, "topic": moved.get(s["topic"], DRY_RUN_NS + s["topic"])} for s in data["stop_topics"]
    ]
    return validate(LaunchProfile, data, source="the dry run's profile"), moved


@dataclass
class DryRunResult:
    """What the dry run saw: commands per probe topic (printed lines), nodes that ended,
    publishers of ours found on a real motor topic, and (``doubled``) those of the profile's
    node names that were on the graph twice: one ran before the dry run began, found late."""

    commands: dict[str, list[str]]
    ended: list[str]
    leaks: list[str]
    skipped: list[str]
    log: str
    doubled: list[str] = field(default_factory=list)


def _describe_command(msg: Any) -> str:
    if hasattr(msg, "throttle"):
        return f"steering {msg.steering:+.3f}, throttle {msg.throttle:+.3f}"
    tw = getattr(msg, "twist", msg)
    stamp = f" (stamped {m.stamp_of(msg.header):.3f})" if hasattr(msg, "header") else ""
    return f"linear.x {tw.linear.x:+.3f} m/s, angular.z {tw.angular.z:+.3f} rad/s{stamp}"


def dry_run(
    ctx: Any,
    profile: LaunchProfile,
    needs: Needs,
    timeout_s: float,
    env: Mapping[str, str] | None = None,
    commands: int = 3,
    say: Callable[[str], None] = lambda _: None,
) -> DryRunResult:
    """Run ``profile``'s nodes motors-off (:func:`dry_run_profile`) until each moved command
    topic has ``commands`` commands or ``timeout_s`` wall s; what was seen."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from edgedrive.ros.launch import Launcher
    from edgedrive.ros.msgs import message_class

    run_profile, moved = dry_run_profile(profile, needs)
    skipped = [s.name for s in profile.nodes if s.node in DRIVER_NODES]
    types: dict[str, str] = {}  # what the nodes send on each motor topic
    for spec in profile.nodes:
        for port in node_ports(spec) or []:
            topic = resolve_topic(spec, port.name)
            if port.command and port.sends:
                types.setdefault(topic, port.types[0])
    node = rclpy.create_node("edgedrive_check_dry_run", context=ctx)
    seen: dict[str, list[str]] = {t: [] for t in moved.values()}
    from edgedrive.ros.qos import command_qos

    for real, probe in moved.items():
        cls = message_class(types.get(real, m.TWIST))
        node.create_subscription(
            cls, probe, lambda msg, t=probe: seen[t].append(_describe_command(msg)), command_qos()
        )
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    out = io.StringIO()
    launcher = Launcher(run_profile, env=dict(env) if env is not None else None, out=out,
                        stop_robot=lambda _stops: [])  # fmt: skip
    stop = threading.Event()
    status: list[int] = []
    runner = threading.Thread(target=lambda: status.append(launcher.run(stop)), daemon=True)
    names = profile_node_names(run_profile)
    leaks: set[str] = set()
    doubled: set[str] = set()
    runner.start()
    say(
        f"dry run: {', '.join(s.name for s in run_profile.nodes)} started, their commands to "
        f"{', '.join(moved.values())} (no motor listens there)"
    )
    try:
        end = time.monotonic() + timeout_s
        next_graph = 0.0
        while time.monotonic() < end and runner.is_alive():
            ex.spin_once(timeout_sec=0.02)
            if time.monotonic() < next_graph:
                continue
            next_graph = time.monotonic() + 0.1
            for real in needs.motor_topics:
                for info in node.get_publishers_info_by_topic(real):
                    if endpoint_name(info) in names:
                        leaks.add(f"{endpoint_name(info)} on {real}")
            on_graph = graph_node_names(node)
            doubled.update(n for n in names if on_graph.count(n) > 1)
            if seen and all(len(v) >= commands for v in seen.values()):
                break
    finally:
        stop.set()
        runner.join(timeout=run_profile.grace_s + 10)
        with contextlib.suppress(Exception):
            ex.shutdown()
            node.destroy_node()
    gone = [r for r in launcher.running if r.exit_code not in (None, 0) and status == [1]]
    ended = [f"{r.spec.name} exited with {r.exit_code}" for r in gone]
    # Their own last lines (the launcher prefixes each node's output with its name).
    prefixes = tuple(f"[{r.spec.name}] " for r in gone)
    log = "\n".join(
        ln
        for ln in out.getvalue().splitlines()
        if ln.startswith(prefixes) and "] edgedrive ros: " not in ln  # not the DDS set-up lines
    )
    return DryRunResult(seen, ended, sorted(leaks), skipped, log or out.getvalue(), sorted(doubled))


def dry_run_verdicts(result: DryRunResult, commands: int = 3) -> list[Verdict]:
    """The dry run's lines: commands seen on each probe topic, nodes that died, leaks."""
    out = []
    skipped = f" (left out: {', '.join(result.skipped)})" if result.skipped else ""
    if result.ended:
        tail = " | ".join(result.log.strip().splitlines()[-3:])
        out.append(
            Verdict(
                "dry run nodes",
                False,
                f"{'; '.join(result.ended)}{skipped}; last lines: {tail}",
                "run the profile with `edgedrive up` to see the node's error in full",
            )
        )
    for topic, cmds in result.commands.items():
        if len(cmds) >= 1:
            shown = "; ".join(cmds[:commands])
            out.append(Verdict(f"dry run {topic}", True, f"{len(cmds)} commands{skipped}: {shown}"))
        else:
            out.append(
                Verdict(
                    f"dry run {topic}",
                    False,
                    f"no command from the profile's nodes{skipped}",
                    "a node is waiting for an input the robot does not send (see the topic "
                    "lines above), or it failed to start (`edgedrive up` shows why)",
                )
            )
    if not result.commands:
        out.append(Verdict("dry run", False, "the profile sends no motor command to watch", ""))
    if result.leaks and result.doubled:
        # The dry run's own nodes publish under DRY_RUN_NS: a second node of the same name
        # on the motor topic was running before the check, and discovery found it late.
        said = (
            f"{', '.join(result.leaks)}: {', '.join(result.doubled)} already on the DDS graph "
            "beside the dry run's (is `edgedrive up` running this profile?)"
        )
        hint = "stop it, then run the check again (or --no-dry-run)"
    elif result.leaks:
        said = f"ours on a motor topic: {', '.join(result.leaks)}"
        hint = "a bug in the check (report it): stop the robot"
    else:
        said, hint = "no node of the dry run published on a motor topic", ""
    out.append(Verdict("dry run motors off", not result.leaks, said, hint))
    return out
