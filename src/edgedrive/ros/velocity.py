"""The one velocity type choice of every node that publishes or takes a motor command.

ROS-free: the choice, its old spellings, the conversions between a Twist and a car command,
the message of each type, and the rule that finds a type mismatch on a topic. The nodes use
it through :mod:`edgedrive.ros.velocity_io`.

``cmd_type`` (the parameter of every such node; the launcher's ``stop_topics`` say ``type``):

* ``twist``: geometry_msgs/Twist (Humble's TurtleBot 4, the OriginBot, ROS 1 habits);
* ``twist_stamped``: geometry_msgs/TwistStamped, the header stamped with the node's clock and
  ``frame_id`` ``base_link`` (the Create 3 on Jazzy, Nav2 and TurtleBot 3 on Jazzy);
* ``car``: edgedrive_msgs/CarCommand, steering and throttle in [-1, 1] (a Donkey car).

Between a Twist and a car command the scales are ``max_linear`` (m/s at throttle 1) and
``max_angular`` (rad/s at steering 1): ``linear.x = throttle * max_linear``, ``angular.z =
steering * max_angular``; the other way the result is clipped to [-1, 1] (a NaN stays NaN, for
the consumer's refusal to count it).

Old names still accepted: the pilot's ``output: twist|car``, teleop's ``car: true``, and the
values ``stamped``, ``twiststamped`` and the full type names (``geometry_msgs/msg/Twist``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from edgedrive import messages as m
from edgedrive.compat import StrEnum
from edgedrive.errors import UserError
from edgedrive.types import CarCommand, Twist

#: The frame of every stamped command: the robot's base (REP 105).
COMMAND_FRAME = "base_link"


class VelocityType(StrEnum):
    """What a motor command topic carries (see the module docstring)."""

    TWIST = "twist"
    TWIST_STAMPED = "twist_stamped"
    CAR = "car"

    @property
    def type_name(self) -> str:
        """The full ROS type name (``geometry_msgs/msg/TwistStamped``)."""
        return TYPE_NAMES[self]

    @property
    def is_twist(self) -> bool:
        return self is not VelocityType.CAR


TYPE_NAMES: Mapping[VelocityType, str] = {
    VelocityType.TWIST: m.TWIST,
    VelocityType.TWIST_STAMPED: m.TWIST_STAMPED,
    VelocityType.CAR: m.CAR_COMMAND,
}
#: Other spellings of the values, folded to lower case before the look-up.
ALIASES: Mapping[str, VelocityType] = {
    "stamped": VelocityType.TWIST_STAMPED,
    "twiststamped": VelocityType.TWIST_STAMPED,
    "twist-stamped": VelocityType.TWIST_STAMPED,
    "carcommand": VelocityType.CAR,
    **{name.lower(): kind for kind, name in TYPE_NAMES.items()},
    **{name.lower().replace("/msg/", "/"): kind for kind, name in TYPE_NAMES.items()},
}
#: ``cmd_type`` of a subscriber that takes whichever of Twist and TwistStamped is published.
AUTO = "auto"


def parse_velocity_type(
    value: Any, where: str, allowed: Iterable[VelocityType] = tuple(VelocityType)
) -> VelocityType:
    """``value`` as a :class:`VelocityType`; UserError naming ``where`` (``pilot: parameter
    cmd_type``) and the allowed values when it is none of them (or not one ``allowed``)."""
    allowed = tuple(allowed)
    text = str(value).strip().lower()
    try:
        kind = VelocityType(text)
    except ValueError:
        kind = ALIASES.get(text)  # type: ignore[assignment]
    if kind is None or kind not in allowed:
        choices = ", ".join(str(a) for a in allowed)
        raise UserError(f"{where} must be one of {choices}, got {value!r}")
    return kind


def resolve_cmd_type(
    node: str,
    params: Mapping[str, Any],
    default: VelocityType,
    allowed: Iterable[VelocityType] = tuple(VelocityType),
) -> VelocityType:
    """A node's velocity type from ``cmd_type``, else from the old names (``output``, ``car``),
    else ``default``. Two of them that disagree are an error naming both."""
    given: list[tuple[str, VelocityType]] = []
    if params.get("cmd_type"):
        given.append(
            (
                "cmd_type",
                parse_velocity_type(params["cmd_type"], f"{node}: parameter cmd_type", allowed),
            )
        )
    if params.get("output"):
        given.append(
            ("output", parse_velocity_type(params["output"], f"{node}: parameter output", allowed))
        )
    if params.get("car") is True:
        given.append(("car", parse_velocity_type("car", f"{node}: parameter car", allowed)))
    kinds = {k for _, k in given}
    if len(kinds) > 1:
        said = ", ".join(f"{name}: {kind}" for name, kind in given)
        raise UserError(f"{node}: {said} disagree; give cmd_type only")
    return given[0][1] if given else default


# --- conversions ---------------------------------------------------------------------------


def _clip(v: float) -> float:
    return v if math.isnan(v) else min(1.0, max(-1.0, v))


def car_to_twist(cmd: CarCommand, max_linear: float, max_angular: float) -> Twist:
    """A car command as a Twist: throttle x ``max_linear`` (m/s), steering x ``max_angular``
    (rad/s)."""
    return Twist(linear_x=cmd.throttle * max_linear, angular_z=cmd.steering * max_angular)


def twist_to_car(twist: Twist, max_linear: float, max_angular: float) -> CarCommand:
    """A Twist as a car command: linear.x / ``max_linear`` and angular.z / ``max_angular``,
    clipped to [-1, 1]."""
    return CarCommand(
        steering=_clip(twist.angular_z / max_angular), throttle=_clip(twist.linear_x / max_linear)
    )


def twist_stamped_to_msg(
    stamp_s: float, cmd: Twist, classes: m.MessageClasses, frame_id: str = COMMAND_FRAME
) -> Any:
    """An edgedrive Twist as geometry_msgs/TwistStamped stamped ``stamp_s`` (s) in ``frame_id``."""
    return classes[m.TWIST_STAMPED](
        header=m.header(max(stamp_s, 0.0), frame_id, classes), twist=m.twist_to_msg(cmd, classes)
    )


def velocity_to_msg(
    kind: VelocityType,
    stamp_s: float,
    cmd: Twist | CarCommand,
    classes: m.MessageClasses,
    max_linear: float = 1.0,
    max_angular: float = 1.0,
) -> Any:
    """The message of ``kind`` for ``cmd`` (a Twist or a CarCommand, converted with the scales
    when it is the other kind), stamped ``stamp_s`` in ``base_link`` where the type has a
    header."""
    if kind is VelocityType.CAR:
        car = cmd if isinstance(cmd, CarCommand) else twist_to_car(cmd, max_linear, max_angular)
        return m.car_to_msg(max(stamp_s, 0.0), car, classes)
    twist = cmd if isinstance(cmd, Twist) else car_to_twist(cmd, max_linear, max_angular)
    if kind is VelocityType.TWIST_STAMPED:
        return twist_stamped_to_msg(stamp_s, twist, classes)
    return m.twist_to_msg(twist, classes)


def twist_of(msg: Any) -> Twist:
    """geometry_msgs/Twist or TwistStamped to an edgedrive Twist."""
    return m.twist_from_msg(getattr(msg, "twist", msg))


def kind_of_type_name(type_name: str) -> VelocityType | None:
    """The velocity type of a full ROS type name, or None for another type."""
    return ALIASES.get(type_name.lower())


def mismatched_listeners(ours: str, subscribers: Iterable[tuple[str, str]]) -> dict[str, list[str]]:
    """Of a topic's subscribers, ``(node, type name)`` pairs, the nodes that listen only for
    other types than ``ours``: node -> their type names. A node that takes ours too (one that
    switches to what it finds) is no mismatch."""
    by_node: dict[str, set[str]] = {}
    for node, type_name in subscribers:
        by_node.setdefault(node, set()).add(type_name)
    return {node: sorted(types) for node, types in by_node.items() if ours not in types}


def mismatch_warning(topic: str, ours: str, others: Mapping[str, list[str]]) -> str:
    """The /diagnostics line for a publisher whose topic's listeners want another type."""

    def name(node: str) -> str:  # DDS names a node only once its discovery has finished
        return "a subscriber (node not yet known)" if "_NODE_NAME_UNKNOWN_" in node else node

    who = "; ".join(f"{name(n)} listens for {', '.join(types)}" for n, types in others.items())
    want = {t for types in others.values() for t in types}
    fix = ""
    if len(want) == 1 and (kind := kind_of_type_name(next(iter(want)))) is not None:
        fix = f": set cmd_type: {kind}"
    return f"TYPE MISMATCH on {topic}: this node publishes {ours}, but {who}{fix}"
