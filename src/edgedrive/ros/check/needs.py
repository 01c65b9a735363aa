"""What a launch profile needs from the robot's own drivers: the topics each edgedrive node
takes and sends (:func:`node_ports`), under the profile's remaps and namespaces (no ROS)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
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
#: Nodes that drive motors: the dry run leaves them out.
DRIVER_NODES = ("car_driver", "diff_driver")
#: Who needs a robot-taken topic that only the launcher's ``stop_topics`` send.
STOP_TOPICS = "stop_topics"
#: The smallest number of messages a rate or a gap is judged on.
MIN_SAMPLES = 5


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

    if len(spec.members) > 1:  # a composed process: its nodes' topics together
        parts = [node_ports(spec.model_copy(update={"node": n})) for n in spec.members]
        return None if any(p is None for p in parts) else [x for p in parts for x in p or ()]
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


def profile_node_names(profile: LaunchProfile) -> set[str]:
    """The fully qualified names the profile's nodes get (``/ns/name``)."""
    return {f"/{s.namespace.strip('/')}/{s.name}".replace("//", "/") for s in profile.nodes}
