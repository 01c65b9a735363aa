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
        parameters: {model: runs/demo/model/model.int8.onnx}
        remap: {image_raw: /camera/image_raw}

Each node runs as ``python -c NODE_ENTRY node NODE --ros-args ...`` with a parameter file
written for it: :data:`NODE_ENTRY` drops the current folder from ``sys.path`` before edgedrive
is imported, so that a ``yaml.py`` (or any module) beside the user's profile never runs in a
node (``python -m`` puts the current folder first; ``-I`` would ignore ``PYTHONPATH``, through
which a sourced ROS provides rclpy, and ``-P`` is missing on Python 3.10). A ``module:Class``
node of your own is found through an explicit ``PYTHONPATH``. Each node has a session and a
process group of its own. Ctrl-C (or SIGTERM) stops every node with SIGINT, so each publishes
its safe state, then waits ``grace_s`` before a kill of the node's whole process group: its
children go with it; what is left of a group once its node has ended is killed too. A node that exits on its own is reported, the zero
command goes to each of ``stop_topics``, the others are stopped, and the zero goes out once more
(a node that had to be killed may have published after the first): the launcher exits 1. A
clean stop that had to kill a node sends the zero too. ``stop_topics`` names each topic's type,
the nodes' ``cmd_type`` choice (:mod:`edgedrive.ros.velocity`): ``twist`` (geometry_msgs/Twist,
a differential drive), ``twist_stamped`` (geometry_msgs/TwistStamped stamped now in
``base_link``: a Create 3 on Jazzy) or ``car`` (edgedrive_msgs/CarCommand, steering 0 and
throttle 0: the Donkey car's ``cmd_car``)::

    stop_topics:
      - {topic: /cmd_car, type: car}

A board whose driver died keeps its last pulse (a PCA9685 does): for every node that ended or
was killed, the launcher then calls
:func:`edgedrive.hardware.motors.neutral.neutral_for_node`, which writes neutral to the board
of a ``car_driver`` or ``diff_driver`` from its calibration file (and does nothing for other
nodes); its line is reported, and a failure there is reported and never skips the other stops.

Built-in profiles are named ``<robot>-<task>`` (``tb4-line``, ``donkey-pilot``); the older
names in :data:`PROFILE_ALIASES` still load, and ``up --list`` shows them.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal, TextIO

import yaml
from pydantic import Field, field_validator, model_validator

from edgedrive.config import ConfigError, StrictModel, load_model, validate
from edgedrive.errors import UserError
from edgedrive.profile_source import is_object_url, local_file

PROFILE_DIR = "profiles"
#: Older built-in profile names -> the profile they now are.
PROFILE_ALIASES: dict[str, str] = {"robot-line": "originbot-line", "pilot-robot": "donkey-pilot"}
#: The node processes' program (``python -c``): the current folder, sys.path[0] under -c, goes
#: before anything is imported (unless -P or PYTHONSAFEPATH already kept it out); so does the
#: current folder that an empty or ``.`` entry of PYTHONPATH (``export PYTHONPATH=$PYTHONPATH:x``
#: with none set before) puts first. An absolute PYTHONPATH entry, the current folder's too,
#: stays: that is how a ``module:Class`` node of your own is found.
NODE_ENTRY = (
    "import os, sys\n"
    "if sys.path[:1] == [''] and not getattr(sys.flags, 'safe_path', False):\n"
    "    del sys.path[0]\n"
    "_parts = os.environ.get('PYTHONPATH', '').split(os.pathsep)\n"
    "if os.environ.get('PYTHONPATH') and any(p in ('', '.') for p in _parts):\n"
    "    if os.getcwd() in sys.path and os.getcwd() not in _parts:\n"
    "        sys.path.remove(os.getcwd())\n"
    "from edgedrive.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)
NAME_PATTERN = r"^[A-Za-z][A-Za-z0-9_]*$"
# A ROS 2 topic name, relative or absolute (the stop node sits in the root namespace).
TOPIC_PATTERN = r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$"


class NodeSpec(StrictModel):
    """One node of a profile: one process. ``node: camera+line_follower`` composes nodes into
    that process (the camera hands its frames over with no DDS; ``edgedrive node``'s help):
    they keep their own node names, and ``parameters`` and ``remap`` reach each of them."""

    name: str = Field(pattern=NAME_PATTERN)
    node: str  # an edgedrive node name (`edgedrive node --list`) or module:Class, or A+B+...
    parameters: dict[str, bool | int | float | str | list[float] | list[str]] = {}
    remap: dict[str, str] = {}
    namespace: str = ""

    @field_validator("node")
    @classmethod
    def _composable(cls, node: str) -> str:
        from edgedrive.ros.runner import composition_problem

        problem = composition_problem(node.split("+"))
        if problem:
            raise ValueError(f"{node!r}: {problem}")
        return node

    @property
    def members(self) -> list[str]:
        """The nodes this process runs (one, unless composed)."""
        return self.node.split("+")


class StopTopic(StrictModel):
    """A motor command topic that gets the zero command when a node dies."""

    topic: str = Field(pattern=TOPIC_PATTERN)
    # twist: geometry_msgs/Twist; twist_stamped: geometry_msgs/TwistStamped (stamped now, in
    # base_link); car: edgedrive_msgs/CarCommand (throttle 0 is stopped).
    type: Literal["twist", "twist_stamped", "car"] = "twist"

    @field_validator("type", mode="before")
    @classmethod
    def _type_alias(cls, value: Any) -> Any:
        # The spellings the nodes' cmd_type accepts (stamped, geometry_msgs/msg/TwistStamped).
        from edgedrive.ros.velocity import ALIASES

        return str(ALIASES.get(str(value).lower(), value)) if isinstance(value, str) else value


class LaunchProfile(StrictModel):
    """A set of nodes started and stopped together."""

    nodes: list[NodeSpec] = Field(min_length=1)
    # Where the zero command goes when a node dies: every motor command consumer's topic.
    stop_topics: list[StopTopic] = Field(default=[StopTopic(topic="/cmd_vel")], min_length=1)
    grace_s: float = Field(default=5.0, gt=0, le=60)
    use_sim_time: bool = False  # given to every node (the sim bridge publishes /clock)

    @model_validator(mode="before")
    @classmethod
    def _one_stop_topic(cls, data: Any) -> Any:
        # `stop_topic: T`, the older form, is one Twist topic.
        if not isinstance(data, dict) or "stop_topic" not in data:
            return data
        data = dict(data)
        topic = data.pop("stop_topic")
        if "stop_topics" in data:
            raise ValueError("give stop_topic (one Twist topic) or stop_topics, not both")
        data["stop_topics"] = [{"topic": topic, "type": "twist"}]
        return data

    @field_validator("stop_topics")
    @classmethod
    def _unique_stops(cls, stops: list[StopTopic]) -> list[StopTopic]:
        dup = _repeated([s.topic for s in stops])
        if dup:
            raise ValueError(f"each stop topic once, with one type; repeated: {', '.join(dup)}")
        return stops

    @field_validator("nodes")
    @classmethod
    def _unique(cls, nodes: list[NodeSpec]) -> list[NodeSpec]:
        dup = _repeated([n.name for n in nodes])
        if dup:
            raise ValueError(f"node names must be unique; repeated: {', '.join(dup)}")
        return nodes


def _repeated(names: list[str]) -> list[str]:
    """The names that occur more than once, sorted."""
    return sorted({n for n in names if names.count(n) > 1})


def builtin_profiles() -> dict[str, Path]:
    """Profile name -> file, for the profiles shipped with edgedrive (the older names of
    :data:`PROFILE_ALIASES` included, each to its profile's file)."""
    root = resources.files("edgedrive.ros") / PROFILE_DIR
    found = {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith(".yaml")}
    found.update({old: found[new] for old, new in PROFILE_ALIASES.items() if new in found})
    return found


def load_profile(name_or_path: str | Path) -> tuple[str, LaunchProfile]:
    """(name, profile) of a built-in profile name, a YAML file, or an ``s3://``/``gs://`` URL
    of a YAML file in an uploaded folder (fetched and hash-checked into the local cache; its
    name is the object's stem). ConfigError or StorageError names the file or URL."""
    builtin = builtin_profiles()
    source = str(name_or_path)
    path = builtin.get(source)
    if path is not None and source in PROFILE_ALIASES:
        print(
            f"[up] profile {source} is now called {PROFILE_ALIASES[source]}: loading that",
            file=sys.stderr,
        )
    if path is None and is_object_url(source):  # fetched; errors name the URL
        return Path(source).stem, load_model(LaunchProfile, local_file(source), source=source)
    path = path or Path(name_or_path)
    if not path.is_file():
        raise ConfigError(
            f"{name_or_path}: no such launch profile; built in: "
            f"{', '.join(sorted(set(builtin) - set(PROFILE_ALIASES)))}, "
            "or give a YAML file or an s3://, gs:// URL"
        )
    return path.stem, load_model(LaunchProfile, path)


def node_command(spec: NodeSpec, params_file: Path, use_sim_time: bool) -> list[str]:
    """The command line that runs ``spec`` (parameters from ``params_file``)."""
    # A composed process's nodes keep their own names: one __node for all would clash.
    rename = ["-r", f"__node:={spec.name}"] if len(spec.members) == 1 else []
    args = ["--ros-args", *rename, "--params-file", str(params_file)]
    if spec.namespace:
        args += ["-r", f"__ns:={spec.namespace}"]
    for src, dst in spec.remap.items():
        args += ["-r", f"{src}:={dst}"]
    if use_sim_time:
        args += ["-p", "use_sim_time:=true"]
    return [sys.executable, "-c", NODE_ENTRY, "node", spec.node, *args]


def write_params(spec: NodeSpec, folder: Path) -> Path:
    """``<name>.yaml`` in ``folder``, in ROS 2's parameter file layout (for every node of a
    composed process: ``/**``)."""
    path = folder / f"{spec.name}.yaml"
    key = spec.name if len(spec.members) == 1 else "/**"
    path.write_text(yaml.safe_dump({key: {"ros__parameters": spec.parameters}}))
    return path


@dataclass
class Running:
    """A node process and what became of it."""

    spec: NodeSpec
    proc: subprocess.Popen
    started: float
    exit_code: int | None = None
    pumps: list[threading.Thread] = field(default_factory=list)


def _kill_group(pgid: int) -> bool:
    """SIGKILL to process group ``pgid`` (a node's: its own session); whether it had any
    process left."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        return False
    return True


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
        stop_robot: Callable[[Sequence[StopTopic]], Any] | None = None,
        write_neutral: Callable[[str, Mapping[str, Any]], str | None] | None = None,
    ) -> None:
        """``stop_robot(stop_topics)`` sends the zero commands (default: a :class:`ZeroPublisher`
        made before the nodes start, in their domain); the lines it returns are reported.
        ``write_neutral(node, parameters)``: a gone node's board to neutral (default
        :func:`~edgedrive.hardware.motors.neutral.neutral_for_node`)."""
        self.profile = profile
        self.env = dict(os.environ if env is None else env)
        self.out = out
        self.lock = threading.Lock()
        self.zero: ZeroPublisher | None = None
        self.stop_robot = stop_robot or self._send_zero
        self.running: list[Running] = []
        self.neutralised: list[Running] = []  # the nodes whose boards got neutral
        self.write_neutral = write_neutral or _neutral_for_node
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

    def stop(self, reason: str) -> list[Running]:
        """SIGINT every live node (each publishes its stop), then kill what is left after grace;
        the nodes killed."""
        killed = []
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
                _kill_group(run.proc.pid)  # the node and every process it started
                run.proc.wait()
                killed.append(run)
        for run in self.running:
            if run.exit_code is None:
                run.exit_code = run.proc.returncode
            if run not in killed and _kill_group(run.proc.pid):  # a gone node's children
                self.say(f"{run.spec.name}: killed the processes it left behind")
            for pump in run.pumps:
                pump.join(timeout=1.0)
        return killed

    def send_stop(self, why: str) -> None:
        """The zero command on every stop topic; a failure is reported, never raised, so the
        nodes are still stopped after it."""
        topics = ", ".join(f"{s.topic} ({s.type})" for s in self.profile.stop_topics)
        self.say(f"zero command on {topics}: {why}")
        try:
            lines = self.stop_robot(self.profile.stop_topics)
        except Exception as err:  # noqa: BLE001 - any failure here must not skip the node stops
            self.say(f"ERROR: the zero command was not sent ({type(err).__name__}: {err})")
            return
        for line in lines if isinstance(lines, list) else []:
            self.say(line)

    def neutral(self, runs: Sequence[Running]) -> None:
        """Neutral on the board of each of ``runs`` that drives one
        (:func:`~edgedrive.hardware.motors.neutral.neutral_for_node`); each line reported, a
        failure reported and never raised, so the other boards still get theirs."""
        for run in runs:
            self.neutralised.append(run)
            try:
                line = self.write_neutral(run.spec.node, run.spec.parameters)
            except Exception as err:  # noqa: BLE001 - one board must not keep the others going
                self.say(
                    f"ERROR: {run.spec.name}: neutral not written to its board "
                    f"({type(err).__name__}: {err}); set the ESC's own failsafe (docs/hardware.md)"
                )
                continue
            if line:
                self.say(f"{run.spec.name}: {line}")

    def _send_zero(self, stops: Sequence[StopTopic]) -> list[str]:
        if self.zero is None:  # the launcher did not run: nobody was driving
            return ["no stop publisher: the nodes were never started"]
        return self.zero.send()

    def table(self) -> str:
        """Each node's state: running, or its exit code."""
        rows = []
        for r in self.running:
            state = "running" if r.exit_code is None else f"exited {r.exit_code}"
            rows.append(f"  {r.spec.name:18s} {r.spec.node:18s} pid {r.proc.pid:<8d} {state}")
        return "\n".join(rows)

    def run(self, stop_event: threading.Event, poll_s: float = 0.1) -> int:
        """Start everything, then watch until ``stop_event`` or a node ends; the exit code."""
        status = 0
        killed: list[Running] = []
        try:
            if self.stop_robot == self._send_zero:
                # Up before any node: discovered by the time one dies, and a stop type that
                # cannot be built is an error now, not at the first crash.
                self.zero = ZeroPublisher(self.profile.stop_topics, self.env)
            self.start()
            while not stop_event.is_set():
                ended = self.poll()
                if ended:
                    for r in ended:
                        self.say(f"{r.spec.name} exited with {r.exit_code}: stopping the robot")
                    self.send_stop("a node ended")
                    self.neutral(ended)
                    status = 1
                    break
                time.sleep(poll_s)
        finally:
            killed = self.stop("a node ended" if status else "asked to stop")
            # A killed node published no stop of its own, and may have published after ours.
            if status or killed:
                names = ", ".join(r.spec.name for r in killed)
                self.send_stop(f"{names} killed" if killed else "the others stopped")
            # Every driver that is gone now (ended, stopped or killed) gets neutral written
            # to its board: a crashed or killed one could not, and one that stopped cleanly
            # has already, so writing it again costs nothing.
            self.neutral([r for r in self.running if r not in self.neutralised])
            self.say("nodes:\n" + self.table())
            self._tmp.cleanup()
            if self.zero is not None:
                self.zero.close()
        return status


def _neutral_for_node(node: str, parameters: Mapping[str, Any]) -> str | None:
    from edgedrive.hardware.motors.neutral import neutral_for_node

    return neutral_for_node(node, parameters)


def zero_message(kind: str) -> Any:
    """The zero command of a stop type: a zero Twist, a zero TwistStamped or a CarCommand of
    steering 0 and throttle 0 (stopped in edgedrive's [-1, 1] units), the stamped ones stamped
    now on the system clock, in base_link."""
    if kind == "twist":
        from geometry_msgs.msg import Twist

        return Twist()
    if kind == "twist_stamped":
        from edgedrive.ros.msgs import rclpy_classes
        from edgedrive.ros.velocity import twist_stamped_to_msg
        from edgedrive.types import STOP

        return twist_stamped_to_msg(time.time(), STOP, rclpy_classes())
    from edgedrive import messages as m
    from edgedrive.ros.msgs import rclpy_classes
    from edgedrive.types import CarCommand

    classes = rclpy_classes()
    if m.CAR_COMMAND not in classes:
        raise UserError(
            "stop_topics: type car needs edgedrive_msgs/CarCommand, which is not built: "
            "run tools/build-msgs (docs/ros.md)"
        )
    return m.car_to_msg(time.time(), CarCommand(0.0, 0.0), classes)


class ZeroPublisher:
    """Publishers of the zero command on each stop topic (reliable QoS), in the domain of
    ``env`` (default this process's).

    Made when the launcher starts, not when a node dies: a DDS participant made at that moment
    was not heard by anyone within 1 s in some runs of the launcher's test, while one made
    beforehand matched at once.
    """

    def __init__(self, stops: Sequence[StopTopic], env: Mapping[str, str] | None = None) -> None:
        from edgedrive.ros.context import ros_context
        from edgedrive.ros.qos import command_qos

        self.stops = list(stops)
        zeros = [zero_message(s.type) for s in self.stops]  # UserError before any DDS
        domain = (os.environ if env is None else env).get("ROS_DOMAIN_ID")
        self._exit = contextlib.ExitStack()
        ctx = self._exit.enter_context(
            ros_context(domain_id=int(domain) if domain else None, own_signals=True)
        )
        import rclpy

        self.node = rclpy.create_node("edgedrive_up_stop", context=ctx)
        self._exit.callback(self.node.destroy_node)
        self.pubs = [
            self.node.create_publisher(type(z), s.topic, command_qos())
            for s, z in zip(self.stops, zeros, strict=True)
        ]

    def send(self, repeats: int = 5, match_s: float = 1.0) -> list[str]:
        """The zeros at 20 Hz; one line per topic saying what was sent and who heard it.

        A message sent before a subscriber matches reaches nobody, so each topic gets
        ``repeats`` zeros while matched, for up to ``match_s`` s (at least ``repeats`` in
        all), then up to 1 s for the acknowledgements. No topic waits for another.
        """
        from rclpy.duration import Duration

        n = len(self.pubs)
        sent, matched = [0] * n, [0] * n
        end = time.monotonic() + match_s
        while True:
            for i, (stop, pub) in enumerate(zip(self.stops, self.pubs, strict=True)):
                pub.publish(zero_message(stop.type))  # stamped now
                sent[i] += 1
                matched[i] += pub.get_subscription_count() > 0
            if all(k >= repeats for k in matched) or (
                time.monotonic() >= end and min(sent) >= repeats
            ):
                break
            time.sleep(0.05)
        lines = []
        for i, (stop, pub) in enumerate(zip(self.stops, self.pubs, strict=True)):
            acked = pub.wait_for_all_acked(Duration(seconds=1.0))
            heard = pub.get_subscription_count()
            to = f"{matched[i]} of them to {heard} subscriber(s)" if heard else "nobody heard them"
            ack = "" if acked else "; not all acknowledged within 1 s"
            lines.append(f"{stop.topic}: {sent[i]} zero {stop.type} commands, {to}{ack}")
        return lines

    def close(self) -> None:
        self._exit.close()


def with_overrides(profile: LaunchProfile, overrides: Sequence[str]) -> LaunchProfile:
    """``profile`` with ``NODE.PARAM:=VALUE`` parameter overrides (VALUE read as YAML: 45,
    0.5, true, a string); a node the profile lacks or a malformed override is a ConfigError
    naming it and the profile's nodes."""
    if not overrides:
        return profile
    names = [n.name for n in profile.nodes]
    data = profile.model_dump()
    for text in overrides:
        key, sep, value = text.partition(":=")
        node, dot, param = key.partition(".")
        if not (sep and dot and node and param):
            raise ConfigError(
                f"-p {text!r}: expected NODE.PARAM:=VALUE (e.g. -p line_follower.threshold:=45)"
            )
        if node not in names:
            raise ConfigError(
                f"-p {text!r}: no node {node!r} in the profile (nodes: {', '.join(names)})"
            )
        try:
            parsed = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError:
            parsed = value
        data["nodes"][names.index(node)]["parameters"][param] = parsed
    return validate(LaunchProfile, data, source="the profile with its -p overrides")


#: The node ``up --view`` adds, and the topics it reads that a profile may remap: each takes
#: the remap of the first node that has one (a collision monitor's first for the commands and
#: the scan: ``cmd_vel`` is what leaves the monitor, not what goes in).
VIEW_NODE = "view_bridge"
_VIEW_TOPICS = ("image_raw", "image_raw/compressed", "detections", "sim/ground_truth",
                "line/estimate", "line/crop", "scan", "odom", "cmd_vel_in", "cmd_vel",
                "collision_monitor/state")  # fmt: skip
_MONITOR_TOPICS = ("scan", "cmd_vel_in", "cmd_vel")


def with_view(profile: LaunchProfile, host: str, port: int) -> LaunchProfile:
    """``profile`` and a ``view_bridge`` node serving ``host:port``
    (:mod:`edgedrive.ros.nodes.view_bridge`), set from the profile's own nodes: the camera
    of the first node with a ``camera`` parameter (the crop until the line follower's
    ``line/crop`` comes), a sim bridge's world as the map, a collision monitor's profile for
    the zones, and the remaps of the topics it reads (:data:`_VIEW_TOPICS`). A profile that
    already runs a view_bridge is a ConfigError (two would want one port)."""
    have = [n.name for n in profile.nodes if VIEW_NODE in (n.node, n.name)]
    if have:
        raise ConfigError(
            f"--view: the profile already runs {VIEW_NODE} (node {have[0]}): drop --view, or "
            f"set its port with -p {have[0]}.port:=N"
        )
    params: dict[str, Any] = {"host": host, "port": int(port)}
    camera = next((n.parameters["camera"] for n in profile.nodes
                   if isinstance(n.parameters.get("camera"), str)), None)  # fmt: skip
    if camera:
        params["camera"] = camera
    sim = next((n.parameters for n in profile.nodes if n.node == "sim_bridge"), None)
    if sim is not None:  # the map: the world it drives (sim_bridge's default oval)
        scenario = sim.get("scenario")
        if isinstance(scenario, str) and scenario:
            params["scenario"] = scenario
        elif isinstance(sim.get("world", "oval"), str):
            params["world"] = sim.get("world", "oval")
    monitors = [n for n in profile.nodes if n.node == "collision_monitor"]
    if monitors and isinstance(monitors[0].parameters.get("profile"), str):
        params["collision_profile"] = monitors[0].parameters["profile"]
    remap = {}
    for topic in _VIEW_TOPICS:
        nodes = monitors if monitors and topic in _MONITOR_TOPICS else profile.nodes
        target = next((n.remap[topic] for n in nodes if topic in n.remap), topic)
        if target != topic:
            remap[topic] = target
    node = NodeSpec(name=VIEW_NODE, node=VIEW_NODE, parameters=params, remap=remap)
    return profile.model_copy(update={"nodes": [*profile.nodes, node]})


def show(
    profile_name: str, overrides: Sequence[str] = (), view: tuple[str, int] | None = None
) -> str:
    """The YAML text of a profile, to copy and edit (a built-in one, or a file); with
    ``view`` (host, port: ``up --view``), the profile with the view node added, as YAML
    written from the parsed profile (the file's comments are not in it)."""
    builtin = builtin_profiles()
    path = builtin.get(str(profile_name)) or Path(profile_name)
    name, profile = load_profile(profile_name)  # up's errors: an unknown name lists them
    if view is None:
        return path.read_text(encoding="utf-8")
    profile = with_overrides(with_view(profile, *view), overrides)
    data = profile.model_dump(mode="json", exclude_defaults=True)
    head = (
        f"# profile {name} as `up --view` runs it, {VIEW_NODE} added (docs/view.md).\n"
        "# Written from the parsed profile, without the file's comments\n"
        f"# (`edgedrive up --show {profile_name}` prints the file).\n"
    )
    return head + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def up(
    profile_name: str, overrides: Sequence[str] = (), view: tuple[str, int] | None = None
) -> int:
    """Run a profile until Ctrl-C or SIGTERM; 0 on a clean stop, 1 when a node died.
    ``overrides``: ``NODE.PARAM:=VALUE`` parameters (:func:`with_overrides`); ``view``:
    (host, port) of a view_bridge node added to the set (:func:`with_view`), before the
    overrides, so that ``-p view_bridge.max_image_rate:=10`` reaches it."""
    name, profile = load_profile(profile_name)
    if view is not None:
        profile = with_view(profile, *view)
    profile = with_overrides(profile, overrides)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    launcher = Launcher(profile)
    launcher.say(f"profile {name}: {len(profile.nodes)} nodes; Ctrl-C stops them all")
    return launcher.run(stop)


def describe(profiles: Sequence[str] | None = None) -> list[tuple[str, str]]:
    """(name, first comment line) of the built-in profiles; an older name (an alias) says
    which profile it now is."""
    rows = []
    for name, path in sorted(builtin_profiles().items()):
        if profiles and name not in profiles:
            continue
        if name in PROFILE_ALIASES:
            rows.append((name, f"alias of {PROFILE_ALIASES[name]} (its older name)"))
            continue
        first = next((ln for ln in path.read_text().splitlines() if ln.startswith("#")), "#")
        aliases = [old for old, new in PROFILE_ALIASES.items() if new == name]
        also = f" [also: {', '.join(aliases)}]" if aliases else ""
        rows.append((name, first.lstrip("# ").strip() + also))
    return rows
