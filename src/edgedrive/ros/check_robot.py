"""``edgedrive check robot PROFILE``: is this robot ready for the profile, before it drives?

Run on the robot, or a PC on its network. What a launch profile (:mod:`edgedrive.ros.launch`)
needs from the robot's own drivers is worked out from its nodes (:data:`NODE_TOPICS`: the
topics each edgedrive node takes and sends, under the profile's remaps and namespaces): a topic
a node takes that no node of the profile sends is the robot's to publish; a motor command that
no node of the profile takes is the robot's to take. Then, one PASS/FAIL line each:

* **topics**: each is published (or, a command topic, taken) with its type (a Twist sent where
  the robot listens for TwistStamped is named, with the ``cmd_type`` to set), at its rate (half
  the camera profile's ``rate_hz`` for frames, ``1 / timeout`` of the node that stops without
  it), and with no gap longer than that node's timeout;
* **camera**: the frames have the size of the node's camera profile, and ``camera_info`` beside
  them is there with that size and intrinsics (fx, fy, cx, cy) within a tolerance;
* **stamps**: the header stamps are within tolerance of this machine's clock (the simulated
  ``/clock`` under ``use_sim_time``): behind by at most ``stamp_tolerance_s``, ahead by at
  most the consuming node's ``future_tolerance`` (it drops frames stamped further ahead);
* **models**: each node's ONNX model loads and its stored self-check
  (:mod:`edgedrive.perception.selfcheck`) passes on this CPU;
* **dry run**: the profile's nodes run with the motor drivers left out and every motor command
  topic remapped under :data:`DRY_RUN_NS`; a few commands are printed, and nothing of ours
  publishes on a motor topic.

:class:`RobotCheck` turns measured :class:`TopicStats` into :class:`Verdict` lines without ROS;
:class:`TopicProbe` and :func:`dry_run` measure over DDS (rclpy started through
:func:`edgedrive.ros.context.ros_context`).
"""

from __future__ import annotations

import contextlib
import io
import math
import statistics
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from edgedrive import messages as m
from edgedrive.camera import CameraSpec
from edgedrive.config import ConfigError
from edgedrive.ros.launch import LaunchProfile, NodeSpec
from edgedrive.ros.velocity import AUTO, TYPE_NAMES, VelocityType, parse_velocity_type

CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
LASER_SCAN = m.LASER_SCAN
ODOMETRY = m.ODOMETRY
HAZARDS = "irobot_create_msgs/msg/HazardDetectionVector"
SIGN_DETECTIONS = "edgedrive_msgs/msg/SignDetections"
TWISTS = (m.TWIST, m.TWIST_STAMPED)
#: The dry run's motor commands go under this namespace, where no motor listens.
DRY_RUN_NS = "/edgedrive_check"
#: The probe's graph has settled when no node came or went for GRAPH_SETTLE_S (s), and at
#: least GRAPH_MIN_S (s) after it started listening.
GRAPH_SETTLE_S = 1.0
GRAPH_MIN_S = 2.0
#: Nodes that drive motors: the dry run leaves them out.
DRIVER_NODES = ("car_driver", "diff_driver")
#: Who needs a robot-taken topic that only the launcher's ``stop_topics`` send.
STOP_TOPICS = "stop_topics"
#: The smallest number of messages a rate or a gap is judged on.
MIN_SAMPLES = 5

# --- what the profile needs ----------------------------------------------------------------


@dataclass(frozen=True)
class Port:
    """One topic of a node: its local name (before remaps), the types it carries, whether the
    node sends it, and for an input what the node needs of it."""

    name: str
    types: tuple[str, ...]
    sends: bool
    command: bool = False  # a motor command (Twist, TwistStamped or CarCommand)
    min_rate_hz: float | None = None
    max_gap_s: float | None = None
    gap_param: str = ""  # the node parameter that max_gap_s comes from
    camera: CameraSpec | None = None  # frames: the node's camera profile
    future_s: float | None = None  # how far ahead of the clock a stamp may be
    stamped: bool = False
    group: str = ""  # inputs of one group: any one of them is enough (image_raw or compressed)
    reliable: str = ""  # an input read reliably: the parameter that says so (none: best effort)


def _velocity_types(value: Any, where: str, default: VelocityType) -> tuple[str, ...]:
    text = str(value or "").strip().lower()
    if text == AUTO:
        return TWISTS
    kind = parse_velocity_type(text, where) if text else default
    return (kind.type_name,)


def _camera(params: Mapping[str, Any], default: str | None) -> CameraSpec | None:
    from edgedrive.camera import load_camera

    name = params.get("camera", default)
    return load_camera(str(name)) if name else None


def _image_ports(
    p: Mapping[str, Any], camera: CameraSpec | None, timeout: float | None, future: float
) -> list[Port]:
    # Half the camera's rate; without a camera profile, frames must at least flow (1 Hz).
    rate = camera.rate_hz / 2 if camera is not None else 1.0
    if timeout:
        rate = max(rate, 1.0 / timeout)
    common = dict(
        sends=False,
        min_rate_hz=rate,
        max_gap_s=timeout,
        gap_param="image_timeout" if timeout else "",
        camera=camera,
        future_s=future,
        stamped=True,
        group="image",
        # A reliable reader gets nothing from a best-effort writer (most camera drivers).
        reliable="image_qos: reliable" if str(p.get("image_qos", "sensor")) == "reliable" else "",
    )
    return [
        Port("image_raw", (m.IMAGE,), **common),  # type: ignore[arg-type]
        Port("image_raw/compressed", (m.COMPRESSED_IMAGE,), **common),  # type: ignore[arg-type]
    ]


def node_ports(spec: NodeSpec) -> list[Port] | None:
    """The topics of an edgedrive node as the profile configures it (defaults filled in from
    the node's class), or None for a node whose topics are not known here (``module:Class``)."""
    from edgedrive.ros.nodes import NODES, resolve

    if spec.node not in NODES:
        return None
    cls = resolve(spec.node)
    p = {**cls.defaults, **spec.parameters}
    where = f"node {spec.name}: parameter cmd_type"
    kind = spec.node
    future = float(p.get("future_tolerance", 0.2))
    if kind == "line_follower":
        out = _velocity_types(p.get("cmd_type"), where, VelocityType.TWIST)
        cam = _camera(p, "originbot_x3")
        ports = _image_ports(p, cam, float(p["image_timeout"]), future)
        return [*ports, Port("cmd_vel", out, sends=True, command=True)]
    if kind == "pilot":
        out = _velocity_types(p.get("cmd_type") or p.get("output"), where, VelocityType.TWIST)
        car = out == (m.CAR_COMMAND,)
        ports = _image_ports(p, None, float(p["image_timeout"]), future)
        ports.append(Port("cmd_car" if car else "cmd_vel_in", out, sends=True, command=True))
        if p.get("teleop_required", True):
            t = float(p["teleop_timeout"])
            ports.append(
                Port("teleop", (m.CAR_COMMAND,), False, False, 1.0 / t, t, "teleop_timeout")
            )
        if p.get("collision_profile"):
            ports.append(_scan_port(str(p["collision_profile"]), future))
        return ports
    if kind == "collision_monitor":
        out = _velocity_types(p.get("cmd_type"), where, VelocityType.TWIST)
        cin = _velocity_types(p.get("cmd_in_type"), where.replace("cmd_type", "cmd_in_type"),
                              VelocityType.TWIST)  # fmt: skip
        ports = [
            _scan_port(str(p["profile"]), future),
            Port("cmd_vel_in", cin, sends=False, command=True),
            Port("cmd_vel", out, sends=True, command=True),
        ]
        if p.get("hazard_topic"):
            ports.append(Port(str(p["hazard_topic"]), (HAZARDS,), sends=False, stamped=True))
        return ports
    if kind == "sign_detector":
        ports = _image_ports(p, None, None, future)
        return [*ports, Port("detections", (SIGN_DETECTIONS,), sends=True)]
    if kind == "sign_controller":
        out = _velocity_types(p.get("cmd_type"), where, VelocityType.TWIST)
        return [
            Port("detections", (SIGN_DETECTIONS,), sends=False),
            Port("odom", (ODOMETRY,), False, min_rate_hz=5.0, stamped=True, reliable="its QoS"),
            Port("cmd_vel_in", out, sends=True, command=True),
        ]
    if kind == "camera":
        jpeg = str(p.get("output", "raw")) == "compressed"
        image = ("image_raw/compressed", m.COMPRESSED_IMAGE) if jpeg else ("image_raw", m.IMAGE)
        return [Port(image[0], (image[1],), sends=True), Port("camera_info", (CAMERA_INFO,), True)]
    if kind in ("gamepad", "teleop_keyboard"):
        out = _velocity_types(p.get("cmd_type") or ("car" if p.get("car") else ""), where,
                              VelocityType.TWIST)  # fmt: skip
        topic = str(p.get("topic") or "") or ("cmd_car" if out == (m.CAR_COMMAND,) else "cmd_vel")
        ports = [Port(topic, out, sends=True, command=True)]
        if p.get("estop_topic"):
            ports.append(Port(str(p["estop_topic"]), ("std_msgs/msg/Bool",), sends=True))
        return ports
    if kind == "car_driver":
        return [Port("cmd_car", (m.CAR_COMMAND,), sends=False, command=True)]
    if kind == "diff_driver":
        cin = _velocity_types(p.get("cmd_type"), where, VelocityType.TWIST)
        return [Port("cmd_vel", cin, sends=False, command=True)]
    if kind == "sim_bridge":
        return [
            Port("image_raw", (m.IMAGE,), True),
            Port("image_raw/compressed", (m.COMPRESSED_IMAGE,), True),
            Port("camera_info", (CAMERA_INFO,), True),
            Port("scan", (LASER_SCAN,), True),
            Port("odom", (ODOMETRY,), True),
            Port("cmd_vel", TWISTS, sends=False, command=True),
            Port("cmd_car", (m.CAR_COMMAND,), sends=False, command=True),
        ]
    if kind in ("view_bridge", "predict_service"):
        return []  # no motor command, and nothing they need stops the robot
    return None  # a node added since: unknown here, so the dry run will not run it


def _scan_port(profile: str, future: float) -> Port:
    from edgedrive.control.collision import load_collision_config

    timeout = float(load_collision_config(profile).source_timeout_s)
    return Port(
        "scan", (LASER_SCAN,), False, False, 1.0 / timeout, timeout,
        f"source_timeout_s of collision profile {profile}", None, future, True,
    )  # fmt: skip


def resolve_topic(spec: NodeSpec, name: str) -> str:
    """The absolute topic a node's local ``name`` becomes under the profile's remaps and the
    node's namespace."""
    target = spec.remap.get(name, name)
    if target.startswith("/"):
        return target
    ns = spec.namespace.strip("/")
    return f"/{ns}/{target}" if ns else f"/{target}"


@dataclass(frozen=True)
class Expected:
    """A topic the robot must serve: ``publishes`` (the robot sends it; ``topic`` and the
    alternatives in ``group``) or takes (a motor command the profile sends). ``nodes``: the
    profile's nodes that need it."""

    topic: str
    types: tuple[str, ...]
    publishes: bool
    nodes: tuple[str, ...]
    port: Port
    sender_params: tuple[str, ...] = ()  # takes: the nodes whose cmd_type sets its type
    group: str = ""  # alternatives (raw or compressed frames): the raw topic of the group

    @property
    def camera_info(self) -> str:
        """The camera_info topic beside an image topic (beside the group's raw one)."""
        base = self.group or self.topic.removesuffix("/compressed")
        return base.rsplit("/", 1)[0] + "/camera_info"


@dataclass(frozen=True)
class ModelUse:
    """A node's ONNX model: the file and its kind (line, pilot, signs)."""

    node: str
    path: str
    kind: str
    threads: int | None = None  # the node's ONNX Runtime threads, if its profile sets them


@dataclass
class Needs:
    """What a profile needs of the robot (:func:`profile_needs`)."""

    expected: list[Expected]
    models: list[ModelUse]
    motor_topics: list[str]  # every motor command topic a driver (ours or the robot's) takes
    unknown_nodes: list[str]  # nodes whose topics are not known here
    commands: dict[str, list[tuple[str, str]]]  # node -> (local name, topic) of its commands


MODEL_KINDS = {"line_follower": "line", "pilot": "pilot", "sign_detector": "signs"}


def profile_needs(profile: LaunchProfile) -> Needs:
    """What ``profile``'s nodes need of the robot (see the module docstring)."""
    sent: dict[str, str] = {}  # topic -> the node sending it
    taken: set[str] = set()
    ports: dict[str, list[Port]] = {}
    unknown = []
    for spec in profile.nodes:
        known = node_ports(spec)
        if known is None:
            unknown.append(spec.name)
            continue
        ports[spec.name] = known
        for port in known:
            topic = resolve_topic(spec, port.name)
            if port.sends:
                sent.setdefault(topic, spec.name)
            else:
                taken.add(topic)
    by_name = {s.name: s for s in profile.nodes}
    needed: dict[str, Expected] = {}
    commands: dict[str, list[tuple[str, str]]] = {}
    motor: list[str] = []
    for name, known in ports.items():
        spec = by_name[name]
        if spec.node == "sim_bridge":
            continue  # the simulator is the robot: it needs nothing of one
        # Alternatives (a raw or a compressed frame): none needed when a node sends one.
        groups: dict[str, list[str]] = {}
        for port in known:
            if port.group and not port.sends:
                groups.setdefault(port.group, []).append(resolve_topic(spec, port.name))
        for port in known:
            topic = resolve_topic(spec, port.name)
            if port.command and port.sends:
                commands.setdefault(name, []).append((port.name, topic))
            if port.command and not port.sends and spec.node in DRIVER_NODES:
                motor.append(topic)
            if not port.sends and topic not in sent:
                alternatives = groups.get(port.group, []) if port.group else []
                if any(t in sent for t in alternatives):
                    continue
                key = f"in:{topic}"
                old = needed.get(key)
                nodes = (*old.nodes, name) if old else (name,)
                group = alternatives[0] if alternatives else ""
                needed[key] = Expected(topic, port.types, True, nodes, port, group=group)
            elif port.sends and port.command and topic not in taken:
                key = f"out:{topic}"
                old = needed.get(key)
                nodes = (*old.nodes, name) if old else (name,)
                params = (*(old.sender_params if old else ()), name)
                needed[key] = Expected(topic, port.types, False, nodes, port, params)
                motor.append(topic)
    for spec in profile.nodes:  # the simulator's command topics are motor topics too
        if spec.node == "sim_bridge":
            motor += [resolve_topic(spec, p.name) for p in ports[spec.name] if p.command]
    for stop in profile.stop_topics:
        topic = stop.topic if stop.topic.startswith("/") else f"/{stop.topic}"
        motor.append(topic)
        kind = TYPE_NAMES[VelocityType(stop.type)]
        if topic in taken:
            continue
        node_out = needed.get(f"out:{topic}")
        if node_out is None or kind not in node_out.types:
            # The launcher's zero goes out as this type: the robot must take it too, or a
            # node that dies leaves the last command standing.
            port = Port(topic, (kind,), sends=True, command=True)
            needed[f"stop:{topic}"] = Expected(topic, (kind,), False, (STOP_TOPICS,), port)
    models = []
    for spec in profile.nodes:
        kind = MODEL_KINDS.get(spec.node)
        path = str(spec.parameters.get("model", ""))
        if kind and path and path != "threshold":
            threads = spec.parameters.get("threads")
            models.append(ModelUse(spec.name, path, kind, int(threads) if threads else None))
    return Needs(
        expected=list(needed.values()),
        models=models,
        motor_topics=sorted(set(motor)),
        unknown_nodes=unknown,
        commands=commands,
    )


def rename_topics(profile: LaunchProfile, renames: Mapping[str, str]) -> LaunchProfile:
    """``profile`` with each topic ``OLD`` its nodes (or its stop topics) resolve to moved to
    ``NEW`` (``--topic OLD:=NEW``), by a remap added to each node using it."""
    if not renames:
        return profile
    data = profile.model_dump()
    for spec, node in zip(profile.nodes, data["nodes"], strict=True):
        for port in node_ports(spec) or []:
            topic = resolve_topic(spec, port.name)
            if topic in renames:
                node["remap"][port.name] = renames[topic]
    for stop in data["stop_topics"]:
        stop["topic"] = renames.get(stop["topic"], stop["topic"])
    from edgedrive.config import validate

    return validate(LaunchProfile, data, source="the profile with its --topic renames")


def parse_renames(texts: Iterable[str]) -> dict[str, str]:
    """``OLD:=NEW`` pairs of absolute topics; ConfigError naming a malformed one."""
    out = {}
    for text in texts:
        old, sep, new = text.partition(":=")
        if not (sep and old.startswith("/") and new.startswith("/")):
            raise ConfigError(
                f"--topic {text!r}: expected /OLD:=/NEW, two absolute topic names "
                "(e.g. --topic /image_raw:=/camera/image_raw)"
            )
        out[old] = new
    return out


# --- measurements and verdicts (no ROS) ----------------------------------------------------


@dataclass
class TopicStats:
    """What was seen of one topic while listening. Times on the check's clock, s.

    ``publishers`` / ``subscribers``: (node, type name) of the other endpoints; ``arrivals``:
    when each message came; ``offsets``: header stamp minus the clock at arrival, s;
    ``size``: (width, height) of the first frame; ``info``: the first camera_info's
    (width, height, fx, fy, cx, cy)."""

    topic: str
    publishers: list[tuple[str, str]] = field(default_factory=list)
    subscribers: list[tuple[str, str]] = field(default_factory=list)
    arrivals: list[float] = field(default_factory=list)
    offsets: list[float] = field(default_factory=list)
    size: tuple[int, int] | None = None
    encoding: str = ""
    info: tuple[float, ...] | None = None
    note: str = ""  # why its messages could not be read here
    best_effort: list[str] = field(default_factory=list)  # publishers that offer best effort

    @property
    def count(self) -> int:
        return len(self.arrivals)

    def rate_hz(self) -> float | None:
        """Messages per s over the span they came in (None below :data:`MIN_SAMPLES`)."""
        if len(self.arrivals) < MIN_SAMPLES:
            return None
        span = self.arrivals[-1] - self.arrivals[0]
        return (len(self.arrivals) - 1) / span if span > 0 else math.inf

    def max_gap_s(self) -> float | None:
        if len(self.arrivals) < 2:
            return None
        return max(b - a for a, b in zip(self.arrivals, self.arrivals[1:], strict=False))


@dataclass(frozen=True)
class Verdict:
    """One line of the report: what was checked, PASS or FAIL, the finding and the fix."""

    check: str
    passed: bool
    detail: str
    fix: str = ""

    def line(self) -> str:
        text = f"{'PASS' if self.passed else 'FAIL'}  {self.check}: {self.detail}"
        return text if self.passed or not self.fix else f"{text}\n      -> {self.fix}"


def _short(type_name: str) -> str:
    return type_name.replace("/msg/", "/")


def _names(types: Iterable[str]) -> str:
    return " or ".join(_short(t) for t in types)


@dataclass
class Tolerances:
    """How far a measurement may be from what the profile says."""

    stamp_behind_s: float = 0.5  # a stamp this much behind the clock at arrival is stale
    rate_fraction: float = 1.0  # x the expected minimum rate (a slower robot: lower it)
    intrinsics: float = 0.05  # relative, of fx, fy; of the width / height for cx, cy


class RobotCheck:
    """The verdicts on a profile's needs from measured topics (ROS-free).

    ``clock`` names the clock the stamps were compared with, for the messages."""

    def __init__(
        self,
        needs: Needs,
        tolerances: Tolerances | None = None,
        clock: str = "this machine's clock",
        discovery: str = "",
    ) -> None:
        """``discovery``: a hint for a topic not found (discovery kept on this host)."""
        self.needs = needs
        self.tol = tolerances or Tolerances()
        self.clock = clock
        self.discovery = discovery

    def groups(self) -> list[list[Expected]]:
        """The robot's topics, alternatives (raw or compressed frames) together."""
        out: dict[str, list[Expected]] = {}
        for e in self.needs.expected:
            who = "" if e.publishes else ",".join(e.nodes)  # a node's and the stop's apart
            out.setdefault(f"{e.group or e.topic}:{e.publishes}:{who}", []).append(e)
        return list(out.values())

    def verdicts(self, stats: Mapping[str, TopicStats]) -> list[Verdict]:
        """Every topic, camera and stamp verdict (models and the dry run are separate)."""
        out: list[Verdict] = []
        for name in self.needs.unknown_nodes:
            out.append(
                Verdict(
                    f"node {name}",
                    False,
                    "its topics are not known to the check (not an edgedrive node)",
                    "check its topics yourself (ros2 topic info -v), or leave it out of the "
                    "profile for the check",
                )
            )
        for group in self.groups():
            out.extend(self.group_verdicts(group, stats))
        return out

    def group_verdicts(
        self, group: Sequence[Expected], stats: Mapping[str, TopicStats]
    ) -> list[Verdict]:
        first = group[0]
        empty = TopicStats(first.topic)
        if not first.publishes:
            return [self.taken_verdict(first, stats.get(first.topic, empty))]
        # Of alternatives, the one published (with messages, if any has).
        seen = [e for e in group if stats.get(e.topic, TopicStats(e.topic)).publishers]
        live = [e for e in seen if stats[e.topic].count]
        chosen = (live or seen or [first])[0]
        st = stats.get(chosen.topic, TopicStats(chosen.topic))
        out = [self.published_verdict(chosen, group, st)]
        if not out[0].passed or chosen.port.min_rate_hz is None and not st.count:
            return out
        if chosen.port.stamped and st.offsets:
            out.append(self.stamp_verdict(chosen, st))
        elif chosen.port.stamped and st.count:
            out.append(
                Verdict(
                    f"stamps {chosen.topic}",
                    False,
                    f"none of {st.count} messages is stamped (header stamp 0): "
                    f"{', '.join(chosen.nodes)} cannot tell a stale one",
                    "make the driver stamp each message with its capture time",
                )
            )
        if chosen.port.group == "image":
            out.extend(self.camera_verdicts(chosen, st, stats.get(chosen.camera_info)))
        return out

    def published_verdict(self, e: Expected, group: Sequence[Expected], st: TopicStats) -> Verdict:
        who = ", ".join(e.nodes)
        names = " or ".join(f"{g.topic} ({_names(g.types)})" for g in group)
        check = f"topic {e.topic}"
        if not st.publishers:
            return Verdict(
                check if len(group) == 1 else f"topic {names}",
                False,
                f"nobody publishes it ({who} needs {_names(e.types)})",
                "start the robot's driver for it, check ROS_DOMAIN_ID and discovery "
                '(docs/robots.md, "check robot"), or point the profile\'s remap at the topic '
                "the driver uses (`ros2 topic list -t`; here: --topic OLD:=NEW)" + self.discovery,
            )
        types = sorted({t for _, t in st.publishers})
        wrong = [t for t in types if t not in e.types]
        if wrong:
            pubs = ", ".join(f"{n} sends {_short(t)}" for n, t in st.publishers if t in wrong)
            fix = "make the driver publish the type named, or remap to a topic that carries it"
            if all(t in TWISTS for t in (*wrong, *e.types)):
                fix = "Twist and TwistStamped do not match over DDS: " + fix
            return Verdict(
                check,
                False,
                f"TYPE MISMATCH: {pubs}; {who} takes {_names(e.types)}",
                fix,
            )
        if e.port.reliable and st.best_effort:
            return Verdict(
                check,
                False,
                f"QoS MISMATCH: {', '.join(st.best_effort)} publishes best effort; {who} reads "
                f"it reliably ({e.port.reliable}) and gets nothing",
                "set image_qos: sensor on the node (best effort, as camera drivers publish)"
                if e.port.reliable.startswith("image_qos")
                else "make the driver publish reliably",
            )
        rate, gap = st.rate_hz(), st.max_gap_s()
        want = e.port.min_rate_hz
        if want is None:
            got = f", {st.count} messages" if st.count else ", no message while listening"
            return Verdict(
                check, True, f"{_names(types)} published{got} (no rate required){st.note}"
            )
        want *= self.tol.rate_fraction
        if rate is None:
            return Verdict(
                check,
                False,
                f"{_names(types)} has a publisher but only {st.count} messages arrived "
                f"(at least {MIN_SAMPLES} needed at >= {want:.1f} Hz){st.note}",
                f"the driver is stalled, or publishes only now and then (ros2 topic hz "
                f"{e.topic}); listen longer with --timeout",
            )
        if rate < want:
            return Verdict(
                check,
                False,
                f"{_names(types)} at {rate:.1f} Hz, below the {want:.1f} Hz {who} needs",
                "raise the driver's rate (or the camera's fps), lower its resolution, or check "
                "the link to the robot (Wi-Fi); a slower robot: --rate-fraction",
            )
        limit = e.port.max_gap_s
        if limit is not None and gap is not None and gap > limit:
            return Verdict(
                check,
                False,
                f"{_names(types)} at {rate:.1f} Hz, but a gap of {gap:.2f} s between messages "
                f"exceeds {who}'s {e.port.gap_param} {limit:g} s: its watchdog would stop the "
                "robot",
                f"find what stalls the driver, or raise {e.port.gap_param}",
            )
        return Verdict(
            check, True, f"{_names(types)} at {rate:.1f} Hz (>= {want:.1f} Hz needed by {who})"
        )

    def taken_verdict(self, e: Expected, st: TopicStats) -> Verdict:
        stop = e.nodes == (STOP_TOPICS,)
        check = f"stop topic {e.topic}" if stop else f"topic {e.topic}"
        sends = _names(e.types)
        who = "the launcher's zero" if stop else f"{', '.join(e.nodes)}'s"
        if not st.subscribers:
            return Verdict(
                check,
                False,
                f"nobody takes {who} {sends} commands: no motor driver listens",
                "start the robot's base driver (the Create 3, originbot_base, ...), check "
                "ROS_DOMAIN_ID and discovery, or remap the command to the topic it takes"
                + self.discovery,
            )
        by_node: dict[str, set[str]] = {}
        for node, type_name in st.subscribers:
            by_node.setdefault(node, set()).add(type_name)
        wrong = {n: ts for n, ts in by_node.items() if not ts & set(e.types)}
        if wrong:
            takes = "; ".join(f"{n} takes {_names(sorted(ts))}" for n, ts in wrong.items())
            want = {t for ts in wrong.values() for t in ts}
            fix = "make the two types agree"
            from edgedrive.ros.velocity import kind_of_type_name

            kinds = {kind_of_type_name(t) for t in want}
            if len(kinds) == 1 and None not in kinds:
                kind = next(iter(kinds))
                params = ", ".join(e.sender_params) or "the node sending it"
                fix = f"set cmd_type: {kind} on {params}"
                if stop:
                    fix = (
                        f"set type: {kind} on {e.topic} in the profile's stop_topics: the zero "
                        "sent when a node dies must reach the robot"
                    )
            return Verdict(
                check,
                False,
                f"TYPE MISMATCH: the profile sends {sends}, but {takes}",
                fix,
            )
        listeners = ", ".join(sorted(by_node))
        return Verdict(check, True, f"{sends} taken by {listeners}")

    def stamp_verdict(self, e: Expected, st: TopicStats) -> Verdict:
        offset = statistics.median(st.offsets)
        ahead = e.port.future_s
        check = f"stamps {e.topic}"
        where = f"median of {len(st.offsets)}, against {self.clock}"
        if offset < -self.tol.stamp_behind_s:
            never = ""
            if -offset > 86400:  # days: the robot's clock was never set (no NTP, no RTC)
                never = f", {-offset / 86400:.0f} days: the robot's clock was never set"
            return Verdict(
                check,
                False,
                f"{-offset:.3f} s behind{never} ({where}; tolerance {self.tol.stamp_behind_s:g} s)",
                "sync the clocks of the robot and this machine (chrony or NTP on both; a "
                "Raspberry Pi has no battery clock), or find the latency (ros2 topic delay)",
            )
        if ahead is not None and offset > ahead:
            return Verdict(
                check,
                False,
                f"{offset:.3f} s ahead ({where}); {', '.join(e.nodes)} drop frames stamped "
                f"more than future_tolerance {ahead:g} s ahead",
                "sync the clocks of the robot and this machine (chrony or NTP on both)",
            )
        return Verdict(check, True, f"{offset:+.3f} s from the clock ({where})")

    def camera_verdicts(
        self, e: Expected, st: TopicStats, info: TopicStats | None
    ) -> list[Verdict]:
        spec = e.port.camera
        out = []
        if spec is not None and st.size is not None:
            w, h = st.size
            if (w, h) != (spec.width, spec.height):
                out.append(
                    Verdict(
                        f"camera {e.topic}",
                        False,
                        f"frames are {w}x{h} px; camera profile {spec.name} of "
                        f"{', '.join(e.nodes)} expects {spec.width}x{spec.height} px",
                        f"set the camera driver to {spec.width}x{spec.height}, or the node's "
                        "camera parameter to a profile of this camera (and a model trained "
                        "on it)",
                    )
                )
            else:
                out.append(
                    Verdict(f"camera {e.topic}", True, f"{w}x{h} px, as profile {spec.name}")
                )
        out.append(self.info_verdict(e, st, info))
        return out

    def info_verdict(self, e: Expected, st: TopicStats, info: TopicStats | None) -> Verdict:
        check = f"camera_info {e.camera_info}"
        if info is None or info.info is None:
            pubs = info.publishers if info is not None else []
            said = "published, but no message arrived" if pubs else "nobody publishes it"
            return Verdict(
                check,
                False,
                said,
                "start the camera driver with its calibration (camera_info_url), or publish "
                "the camera profile's camera_info (edgedrive node camera does)",
            )
        w, h, fx, fy, cx, cy = info.info
        spec = e.port.camera
        want = (spec.width, spec.height) if spec is not None else st.size
        if want is not None and (int(w), int(h)) != tuple(want):
            whose = f"camera profile {spec.name}" if spec is not None else "the frames"
            return Verdict(
                check,
                False,
                f"says {int(w)}x{int(h)} px; {whose}: {want[0]}x{want[1]} px",
                "calibrate the camera at the size it streams, or set the driver's size",
            )
        if fx <= 0 or fy <= 0:
            return Verdict(
                check,
                False,
                "no intrinsics (K is zero: an uncalibrated camera)",
                "calibrate the camera (`edgedrive calibrate camera`, or ros2 run "
                "camera_calibration cameracalibrator) and give the driver the file",
            )
        if spec is None:
            return Verdict(check, True, f"{int(w)}x{int(h)} px, fx {fx:.1f} fy {fy:.1f} px")
        pcx, pcy = spec.principal_point
        tol = self.tol.intrinsics
        errors = {
            "fx": (fx, spec.fx, abs(fx - spec.fx) / spec.fx),
            "fy": (fy, spec.fy, abs(fy - spec.fy) / spec.fy),
            "cx": (cx, pcx, abs(cx - pcx) / spec.width),
            "cy": (cy, pcy, abs(cy - pcy) / spec.height),
        }
        bad = {k: v for k, v in errors.items() if v[2] > tol}
        if bad:
            said = ", ".join(f"{k} {got:.1f} px (profile {ref:.1f})" for k, (got, ref, _) in
                             bad.items())  # fmt: skip
            return Verdict(
                check,
                False,
                f"intrinsics differ from camera profile {spec.name} by more than "
                f"{100 * tol:g} %: {said}",
                "put this camera's calibration into a copy of the camera profile and give "
                "that file as the node's camera parameter (pursuit back-projects through it)",
            )
        return Verdict(
            check,
            True,
            f"{int(w)}x{int(h)} px, fx {fx:.1f} fy {fy:.1f} cx {cx:.1f} cy {cy:.1f} px within "
            f"{100 * tol:g} % of profile {spec.name}",
        )


def model_verdict(use: ModelUse, threads: int = 1) -> Verdict:
    """Load ``use``'s model as its node would (with the node's ``threads``, else
    ``threads``) and run its stored self-check on this CPU."""
    threads = use.threads or threads
    from edgedrive.errors import UserError
    from edgedrive.perception.onnx import check_model_file, open_session
    from edgedrive.perception.selfcheck import cpu_description, run_reference, stored_reference

    check = f"model {use.node}"
    try:
        check_model_file(use.path, flag=f"{use.node}.model", expect=use.kind)  # type: ignore[arg-type]
        session = open_session(use.path, threads=threads, expect=use.kind)  # type: ignore[arg-type]
        ref = stored_reference(session, use.path)
    except (UserError, OSError) as err:
        return Verdict(
            check,
            False,
            str(err),
            "copy the exported .onnx file to this path on the robot, or set the node's model "
            "parameter (-p NODE.model:=PATH)",
        )
    if ref is None:
        return Verdict(
            check,
            True,
            f"{use.path} loads; no self-check reference stored, nothing to compare on "
            f"{cpu_description()}",
        )
    result = run_reference(session, ref)
    return Verdict(
        check,
        result.passed,
        " ".join(result.describe(use.path).split()),
        ""
        if result.passed
        else "use the FP32 model on this CPU, or export the INT8 model "
        "again on a machine with this CPU's kernels (docs/models.md)",
    )


def verdict_line(verdicts: Sequence[Verdict]) -> str:
    """The final line: how many checks passed, and which failed."""
    failed = [v.check for v in verdicts if not v.passed]
    if not failed:
        return f"VERDICT: PASS, all {len(verdicts)} checks passed: ready to drive"
    return (
        f"VERDICT: FAIL, {len(failed)} of {len(verdicts)} checks failed "
        f"({'; '.join(failed)}): do not drive yet"
    )


# --- over DDS ------------------------------------------------------------------------------


def _endpoint(info: Any) -> str:
    ns = info.node_namespace.rstrip("/")
    return f"{ns}/{info.node_name}"


class TopicProbe:
    """Listens to the robot's topics: who publishes and takes each, and its messages.

    ``ctx``: a context from :func:`edgedrive.ros.context.ros_context`. ``use_sim_time``: the
    stamps are compared with ``/clock`` (the simulator's), else with this machine's clock.
    """

    def __init__(self, ctx: Any, needs: Needs, use_sim_time: bool = False) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        self.needs = needs
        self.node = rclpy.create_node(
            "edgedrive_check_robot",
            context=ctx,
            parameter_overrides=[Parameter("use_sim_time", value=bool(use_sim_time))],
        )
        self.sim_time = use_sim_time
        self.me = _endpoint_node_of(self.node)
        self.stats: dict[str, TopicStats] = {}
        self.subscribed: dict[str, str] = {}  # topic -> the type subscribed with
        self.watch = {e.topic: e for e in needs.expected}
        for e in needs.expected:
            self.stats[e.topic] = TopicStats(e.topic)
            if e.publishes and e.port.group == "image":
                self.stats[e.camera_info] = TopicStats(e.camera_info)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def now(self) -> float:
        """The check's clock, s (``/clock`` under sim time: 0 until it first arrives)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _graph(self) -> None:
        for topic, st in self.stats.items():
            from rclpy.qos import ReliabilityPolicy

            pubs = [
                i for i in self.node.get_publishers_info_by_topic(topic) if _endpoint(i) != self.me
            ]
            st.publishers = [(_endpoint(i), i.topic_type) for i in pubs]
            st.best_effort = [
                _endpoint(i)
                for i in pubs
                if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
            ]
            st.subscribers = [
                (_endpoint(i), i.topic_type)
                for i in self.node.get_subscriptions_info_by_topic(topic)
                if _endpoint(i) != self.me
            ]
            if topic in self.subscribed:
                continue
            e = self.watch.get(topic)
            wanted = e.types if e is not None and e.publishes else (CAMERA_INFO,)
            if e is not None and not e.publishes:
                continue  # a command topic: only its listeners count
            types = [t for _, t in st.publishers if t in wanted]
            if types:
                self._subscribe(topic, types[0])

    def _subscribe(self, topic: str, type_name: str) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from edgedrive.ros.msgs import message_class

        # Best effort matches reliable and best-effort writers alike; a depth of 10 keeps a
        # burst while this process is busy, so the rate is not underestimated.
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        self.subscribed[topic] = type_name
        try:
            cls = message_class(type_name)
        except ImportError as err:  # a robot's own type not built here (irobot_create_msgs)
            self.stats[topic].note = (
                f"; its messages are not read here: {_short(type_name)} does not import "
                f"({err}); tools/build-msgs builds edgedrive's copy"
            )
            return
        self.node.create_subscription(cls, topic, lambda msg, t=topic: self._on(t, msg), qos)

    def _on(self, topic: str, msg: Any) -> None:
        now = self.now()
        st = self.stats[topic]
        if self.sim_time and now == 0.0:
            return  # no /clock yet: nothing to compare a stamp with
        st.arrivals.append(time.monotonic() if not self.sim_time else now)
        header = getattr(msg, "header", None)
        if header is not None and hasattr(header, "stamp"):
            stamp = m.stamp_of(header)
            if stamp > 0.0:
                st.offsets.append(stamp - now)
        if st.size is None and hasattr(msg, "width") and hasattr(msg, "encoding"):
            st.size, st.encoding = (int(msg.width), int(msg.height)), str(msg.encoding)
        if st.size is None and hasattr(msg, "format") and hasattr(msg, "data"):
            st.size = _jpeg_size(bytes(msg.data))
            st.encoding = str(msg.format)
        if st.info is None and hasattr(msg, "k") and hasattr(msg, "width"):
            k = list(msg.k)
            st.info = (float(msg.width), float(msg.height), k[0], k[4], k[2], k[5])

    def done(self, samples: int) -> bool:
        """Every topic seen enough: each expected one with a publisher (or listener) and,
        where a rate is wanted, ``samples`` messages; each camera_info with one."""
        for e in self.needs.expected:
            st = self.stats[e.topic]
            if not e.publishes:
                if not st.subscribers:
                    return False
                continue
            group = [g for g in self.needs.expected if e.group and g.group == e.group]
            if group and any(self.stats[g.topic].count >= samples for g in group):
                cams = [self.stats[g.camera_info] for g in group]
                if not any(c.info is not None for c in cams):
                    return False
                continue
            if st.publishers and not any(t in e.types for _, t in st.publishers):
                continue  # only publishers of another type: a mismatch, nothing to wait for
            if e.port.min_rate_hz is None:
                if not st.publishers:
                    return False
            elif st.count < samples:
                return False
        return True

    def listen(self, timeout_s: float, samples: int = 30) -> dict[str, TopicStats]:
        """Spin until :meth:`done` and the graph has settled, or ``timeout_s`` wall s; the
        stats by topic. Settled: no node came or went for :data:`GRAPH_SETTLE_S`, and at least
        :data:`GRAPH_MIN_S` since the start; the dry run's "already running" guard reads the
        nodes, and a loaded machine discovers a participant after its topics are measured."""
        t0 = time.monotonic()
        end = t0 + timeout_s
        next_graph = 0.0
        names, changed = self._node_names(), t0
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_graph:
                self._graph()
                next_graph = now + 0.1
                if (seen := self._node_names()) != names:
                    names, changed = seen, now
                settled = now - changed >= GRAPH_SETTLE_S and now - t0 >= GRAPH_MIN_S
                if settled and self.done(samples):
                    break
            self.ex.spin_once(timeout_sec=0.01)
        self._graph()
        self.nodes = self._node_names()
        return self.stats

    def _node_names(self) -> set[str]:
        return {f"{ns.rstrip('/')}/{n}" for n, ns in self.node.get_node_names_and_namespaces()}

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _endpoint_node_of(node: Any) -> str:
    return f"{node.get_namespace().rstrip('/')}/{node.get_name()}"


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    return (int(img.shape[1]), int(img.shape[0])) if img is not None else None


# --- the motors-off dry run ----------------------------------------------------------------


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
    """What the dry run saw: commands per probe topic (printed lines), nodes that ended, and
    publishers of ours found on a real motor topic."""

    commands: dict[str, list[str]]
    ended: list[str]
    leaks: list[str]
    skipped: list[str]
    log: str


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
    names = _node_names(run_profile)
    leaks: set[str] = set()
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
                    if _endpoint(info) in names:
                        leaks.add(f"{_endpoint(info)} on {real}")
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
    return DryRunResult(seen, ended, sorted(leaks), skipped, log or out.getvalue())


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
    out.append(
        Verdict(
            "dry run motors off",
            not result.leaks,
            f"ours on a motor topic: {', '.join(result.leaks)}"
            if result.leaks
            else "no node of the dry run published on a motor topic",
            "" if not result.leaks else "a bug in the check (report it): stop the robot",
        )
    )
    return out


# --- the whole check -----------------------------------------------------------------------


def _node_names(profile: LaunchProfile) -> set[str]:
    """The fully qualified names the profile's nodes get (``/ns/name``)."""
    return {f"/{s.namespace.strip('/')}/{s.name}".replace("//", "/") for s in profile.nodes}


def _needs_lines(needs: Needs) -> list[str]:
    lines = []
    for group in RobotCheck(needs).groups():
        first = group[0]
        what = "publish" if first.publishes else "take"
        topics = " or ".join(f"{e.topic} ({_names(e.types)})" for e in group)
        who = (
            "the launcher's zero command"
            if first.nodes == (STOP_TOPICS,)
            else ", ".join(first.nodes)
        )
        lines.append(f"  the robot must {what} {topics} for {who}")
    return lines


def check_robot(
    profile_name: str,
    overrides: Sequence[str] = (),
    renames: Sequence[str] = (),
    timeout_s: float = 5.0,
    use_sim_time: bool | None = None,
    tolerances: Tolerances | None = None,
    dry: bool = True,
    dry_timeout_s: float = 30.0,
    threads: int = 1,
    domain_id: int | None = None,
    env: Mapping[str, str] | None = None,
    say: Callable[[str], None] | None = None,
) -> int:
    """Every check of the module docstring on ``profile_name`` (a built-in profile, a file or
    URL, with ``-p`` ``overrides`` and ``--topic`` ``renames``); each line to ``say``; 0 when
    all pass, 1 otherwise. ``use_sim_time``: None takes the profile's."""
    from edgedrive.ros.context import describe_discovery, ros_context
    from edgedrive.ros.launch import load_profile, with_overrides

    say = say or (lambda text: print(text, flush=True))
    name, profile = load_profile(profile_name)
    profile = rename_topics(with_overrides(profile, overrides), parse_renames(renames))
    needs = profile_needs(profile)
    sim = profile.use_sim_time if use_sim_time is None else use_sim_time
    if sim and not profile.use_sim_time:  # a simulator as the robot: its nodes follow /clock too
        profile = profile.model_copy(update={"use_sim_time": True})
    clock = "the simulated /clock" if sim else "this machine's clock"
    checker = RobotCheck(needs, tolerances, clock=clock)
    n = len(profile.nodes)
    say(f"check robot: profile {name}, {n} node{'s' * (n != 1)}; listening up to {timeout_s:g} s")
    for line in _needs_lines(needs):
        say(line)
    verdicts: list[Verdict] = []

    def report(found: Iterable[Verdict]) -> None:
        for v in found:
            verdicts.append(v)
            say(v.line())

    with ros_context(domain_id=domain_id) as ctx:
        found = describe_discovery()
        say(f"  DDS discovery: {found}")
        if found.endswith("this host only"):
            checker.discovery = (
                "; discovery is kept on this host: from a PC, export "
                "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (Humble: ROS_LOCALHOST_ONLY=0), or "
                "ROS_DISCOVERY_SERVER as the robot uses"
            )
        probe = TopicProbe(ctx, needs, use_sim_time=sim)
        try:
            t0 = time.monotonic()
            stats = probe.listen(timeout_s)
            say(f"  listened {time.monotonic() - t0:.1f} s")
            clock_seen = probe.now() > 0.0
            on_graph = set(getattr(probe, "nodes", set()))
        finally:
            probe.close()
        if sim and not clock_seen:
            report(
                [
                    Verdict(
                        "clock /clock",
                        False,
                        "use_sim_time, but no /clock arrived: no stamp or rate could be measured",
                        "start the simulator, or on a real robot drop use_sim_time from the "
                        "profile (and --use-sim-time)",
                    )
                ]
            )
        report(checker.verdicts(stats))
        report(model_verdict(use, threads) for use in needs.models)
        if dry:
            if needs.unknown_nodes:
                report(
                    [
                        Verdict(
                            "dry run",
                            False,
                            f"not run: the topics of {', '.join(needs.unknown_nodes)} are not "
                            "known, so their commands cannot be kept off the motors",
                            "leave those nodes out of a copy of the profile for the check",
                        )
                    ]
                )
            elif running := sorted(on_graph & _node_names(profile)):
                report(
                    [
                        Verdict(
                            "dry run",
                            False,
                            f"not run: {', '.join(running)} already on the DDS graph (is "
                            "`edgedrive up` running this profile?)",
                            "stop it, then run the check again (or --no-dry-run)",
                        )
                    ]
                )
            else:
                result = dry_run(ctx, profile, needs, dry_timeout_s, env=env, say=say)
                report(dry_run_verdicts(result))
    say(verdict_line(verdicts))
    return 0 if all(v.passed for v in verdicts) else 1
