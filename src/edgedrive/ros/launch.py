"""``edgedrive up PROFILE``: start a set of nodes as processes from one YAML file, and watch them.

The ros2-launch replacement for an install without ``launch_ros``. A profile names nodes
(edgedrive's, or ``module:Class`` of your own), their parameters and remaps::

    # line: the simulator as a robot, and the line follower (comments describe the profile)
    nodes:
      - name: sim
        node: sim_bridge
        parameters: {world: oval, lockstep: true}
      - name: line_follower
        node: line_follower
        parameters: {model: runs/demo/models/line.int8.onnx}
        remap: {image_raw: /camera/image_raw}

Each node runs as ``python -m edgedrive.cli node NODE --ros-args ...`` with a parameter file
written for it. Ctrl-C (or SIGTERM) stops every node with SIGINT, so each publishes its safe
state, then waits ``grace_s`` before a kill. A node that exits on its own is reported, a zero
Twist goes to ``stop_topic``, and the others are stopped: the launcher exits 1.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TextIO

import yaml
from pydantic import Field, field_validator

from edgedrive.config import ConfigError, StrictModel, load_model

PROFILE_DIR = "profiles"
NAME_PATTERN = r"^[A-Za-z][A-Za-z0-9_]*$"


class NodeSpec(StrictModel):
    """One node of a profile."""

    name: str = Field(pattern=NAME_PATTERN)
    node: str  # an edgedrive node name (`edgedrive node --list`) or module:Class
    parameters: dict[str, bool | int | float | str | list[float] | list[str]] = {}
    remap: dict[str, str] = {}
    namespace: str = ""


class LaunchProfile(StrictModel):
    """A set of nodes started and stopped together."""

    nodes: list[NodeSpec] = Field(min_length=1)
    stop_topic: str = "/cmd_vel"  # where a zero Twist goes when a node dies
    grace_s: float = Field(default=5.0, gt=0, le=60)
    use_sim_time: bool = False  # given to every node (the sim bridge publishes /clock)

    @field_validator("nodes")
    @classmethod
    def _unique(cls, nodes: list[NodeSpec]) -> list[NodeSpec]:
        names = [n.name for n in nodes]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"node names must be unique; repeated: {', '.join(dup)}")
        return nodes


def builtin_profiles() -> dict[str, Path]:
    """Profile name -> file, for the profiles shipped with edgedrive."""
    root = resources.files("edgedrive.ros") / PROFILE_DIR
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith(".yaml")}


def load_profile(name_or_path: str | Path) -> tuple[str, LaunchProfile]:
    """(name, profile) of a built-in profile name or a YAML file; ConfigError names the file."""
    builtin = builtin_profiles()
    path = builtin.get(str(name_or_path)) or Path(name_or_path)
    if not path.is_file():
        raise ConfigError(
            f"{name_or_path}: no such launch profile; built in: {', '.join(sorted(builtin))}, "
            "or give a YAML file"
        )
    return path.stem, load_model(LaunchProfile, path)


def node_command(spec: NodeSpec, params_file: Path, use_sim_time: bool) -> list[str]:
    """The command line that runs ``spec`` (parameters from ``params_file``)."""
    args = ["--ros-args", "-r", f"__node:={spec.name}", "--params-file", str(params_file)]
    if spec.namespace:
        args += ["-r", f"__ns:={spec.namespace}"]
    for src, dst in spec.remap.items():
        args += ["-r", f"{src}:={dst}"]
    if use_sim_time:
        args += ["-p", "use_sim_time:=true"]
    return [sys.executable, "-m", "edgedrive.cli", "node", spec.node, *args]


def write_params(spec: NodeSpec, folder: Path) -> Path:
    """``<name>.yaml`` in ``folder``, in ROS 2's parameter file layout."""
    path = folder / f"{spec.name}.yaml"
    path.write_text(yaml.safe_dump({spec.name: {"ros__parameters": spec.parameters}}))
    return path


@dataclass
class Running:
    """A node process and what became of it."""

    spec: NodeSpec
    proc: subprocess.Popen
    started: float
    exit_code: int | None = None
    pumps: list[threading.Thread] = field(default_factory=list)


def _pump(stream: TextIO, prefix: str, out: TextIO, lock: threading.Lock) -> None:
    for line in stream:
        with lock:
            out.write(f"[{prefix}] {line}")
            out.flush()


class Launcher:
    """Starts, watches and stops a profile's nodes (see the module docstring)."""

    def __init__(
        self,
        profile: LaunchProfile,
        env: dict[str, str] | None = None,
        out: TextIO = sys.stdout,
        stop_robot: Callable[[str], None] | None = None,
    ) -> None:
        self.profile = profile
        self.env = dict(os.environ if env is None else env)
        self.out = out
        self.lock = threading.Lock()
        self.stop_robot = stop_robot or publish_zero_twist
        self.running: list[Running] = []
        self._tmp = tempfile.TemporaryDirectory(prefix="edgedrive-up-")

    def say(self, text: str) -> None:
        with self.lock:
            self.out.write(f"[up] {text}\n")
            self.out.flush()

    def start(self) -> None:
        from edgedrive.ros.context import discovery_environment

        discovery_environment(self.env)  # every node inherits the launcher's discovery range
        folder = Path(self._tmp.name)
        for spec in self.profile.nodes:
            cmd = node_command(spec, write_params(spec, folder), self.profile.use_sim_time)
            proc = subprocess.Popen(
                cmd,
                env=self.env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,  # Ctrl-C reaches the launcher only; it stops them in order
            )
            run = Running(spec, proc, time.monotonic())
            pump = threading.Thread(
                target=_pump, args=(proc.stdout, spec.name, self.out, self.lock), daemon=True
            )
            pump.start()
            run.pumps.append(pump)
            self.running.append(run)
            self.say(f"started {spec.name} ({spec.node}), pid {proc.pid}")

    def poll(self) -> list[Running]:
        """Nodes that exited since the last poll."""
        ended = []
        for run in self.running:
            if run.exit_code is None and run.proc.poll() is not None:
                run.exit_code = run.proc.returncode
                ended.append(run)
        return ended

    def stop(self, reason: str) -> None:
        """SIGINT every live node (each publishes its stop), then kill what is left after grace."""
        live = [r for r in self.running if r.exit_code is None and r.proc.poll() is None]
        if live:
            self.say(f"stopping {', '.join(r.spec.name for r in live)} ({reason})")
        for run in reversed(live):
            run.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + self.profile.grace_s
        for run in live:
            try:
                run.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f"{run.spec.name} did not stop within {self.profile.grace_s:g} s: killed")
                run.proc.kill()
                run.proc.wait()
        for run in self.running:
            if run.exit_code is None:
                run.exit_code = run.proc.returncode
            for pump in run.pumps:
                pump.join(timeout=1.0)

    def table(self) -> str:
        """Each node's state: running, or its exit code."""
        rows = []
        for r in self.running:
            state = "running" if r.exit_code is None else f"exited {r.exit_code}"
            rows.append(f"  {r.spec.name:18s} {r.spec.node:18s} pid {r.proc.pid:<8d} {state}")
        return "\n".join(rows)

    def run(self, stop_event: threading.Event, poll_s: float = 0.1) -> int:
        """Start everything, then watch until ``stop_event`` or a node ends; the exit code."""
        self.start()
        status = 0
        try:
            while not stop_event.is_set():
                ended = self.poll()
                if ended:
                    for r in ended:
                        self.say(f"{r.spec.name} exited with {r.exit_code}: stopping the robot")
                    self.stop_robot(self.profile.stop_topic)
                    status = 1
                    break
                time.sleep(poll_s)
        finally:
            self.stop("a node ended" if status else "asked to stop")
            self.say("nodes:\n" + self.table())
            self._tmp.cleanup()
        return status


def publish_zero_twist(topic: str, repeats: int = 5) -> None:
    """Publish a zero Twist on ``topic`` a few times (reliable QoS): the robot stops."""
    from geometry_msgs.msg import Twist

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.qos import command_qos

    with ros_context(own_signals=True) as ctx:
        import rclpy

        node = rclpy.create_node("edgedrive_up_stop", context=ctx)
        pub = node.create_publisher(Twist, topic, command_qos())
        for _ in range(repeats):
            pub.publish(Twist())
            time.sleep(0.05)
        node.destroy_node()


def up(profile_name: str) -> int:
    """Run a profile until Ctrl-C or SIGTERM; 0 on a clean stop, 1 when a node died."""
    name, profile = load_profile(profile_name)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    launcher = Launcher(profile)
    launcher.say(f"profile {name}: {len(profile.nodes)} nodes; Ctrl-C stops them all")
    return launcher.run(stop)


def describe(profiles: Sequence[str] | None = None) -> list[tuple[str, str]]:
    """(name, first comment line) of the built-in profiles."""
    rows = []
    for name, path in sorted(builtin_profiles().items()):
        if profiles and name not in profiles:
            continue
        first = next((ln for ln in path.read_text().splitlines() if ln.startswith("#")), "#")
        rows.append((name, first.lstrip("# ").strip()))
    return rows
