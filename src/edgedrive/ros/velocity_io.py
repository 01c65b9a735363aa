"""Motor command publishers and subscribers of the one velocity type choice (rclpy side).

:class:`VelocityPublisher` publishes a node's commands as its ``cmd_type``
(:mod:`edgedrive.ros.velocity`) and, at every diagnostics period, looks at who listens on its
topic: a node there that listens only for another type (a Twist published where the Create 3
takes TwistStamped) makes the node's /diagnostics status WARN with a ``TYPE MISMATCH`` line
naming the listener, its type and the ``cmd_type`` to set, and is logged once per change.

:class:`VelocitySubscriber` takes a command topic that the user may point at anything: with
``cmd_type: auto`` it subscribes with the type the topic's publishers send (Twist or
TwistStamped; DDS allows one type per topic in a process, so it cannot take both at once), and
switches when they change; /diagnostics says which type it got (``velocity.<topic>``). With a
type given it subscribes at once (no message is lost while discovery runs) and warns when the
topic's publishers send another.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from edgedrive.errors import UserError
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.qos import command_qos
from edgedrive.ros.velocity import (
    AUTO,
    VelocityType,
    kind_of_type_name,
    mismatch_warning,
    mismatched_listeners,
    parse_velocity_type,
    twist_of,
    velocity_to_msg,
)
from edgedrive.types import CarCommand, Twist

#: How often an ``auto`` subscriber looks at the topic's publishers, s.
DISCOVERY_PERIOD_S = 0.1


def message_class(kind: VelocityType) -> Any:
    """The rclpy class of a velocity type; UserError when edgedrive_msgs is not built (car)."""
    if kind is VelocityType.CAR:
        from edgedrive.ros.interfaces import import_msgs

        return import_msgs().msg.CarCommand
    return rclpy_classes()[kind.type_name]


def _endpoint_node(info: Any) -> str:
    ns = info.node_namespace.rstrip("/")
    return f"{ns}/{info.node_name}"


class VelocityPublisher:
    """A node's motor commands on ``topic`` as ``kind``; ``max_linear`` (m/s) and
    ``max_angular`` (rad/s) convert between a Twist and a car command."""

    def __init__(
        self,
        adapter: Any,
        topic: str,
        kind: VelocityType,
        max_linear: float = 1.0,
        max_angular: float = 1.0,
    ) -> None:
        self.adapter = adapter
        self.kind = kind
        self.scales = (float(max_linear), float(max_angular))
        self.classes = rclpy_classes()
        self.pub = adapter.node.create_publisher(message_class(kind), topic, command_qos())
        self.topic = self.pub.topic_name
        self.warning: str | None = None
        adapter.velocity_ports.append(self)

    def publish(self, cmd: Twist | CarCommand) -> None:
        """``cmd`` as this topic's type, stamped with the node's clock in base_link."""
        msg = velocity_to_msg(self.kind, self.adapter.now(), cmd, self.classes, *self.scales)
        self.pub.publish(msg)

    def subscription_count(self) -> int:
        return self.pub.get_subscription_count()

    def check(self) -> str | None:
        """The mismatch line for this topic now, or None (logged when it changes)."""
        node = self.adapter.node
        me = f"{node.get_namespace().rstrip('/')}/{node.get_name()}"
        subs = [
            (_endpoint_node(i), i.topic_type)
            for i in node.get_subscriptions_info_by_topic(self.topic)
            if _endpoint_node(i) != me
        ]
        others = mismatched_listeners(self.kind.type_name, subs)
        warning = mismatch_warning(self.topic, self.kind.type_name, others) if others else None
        if warning != self.warning and warning is not None:
            node.get_logger().warn(warning)
        self.warning = warning
        return warning

    def values(self) -> dict[str, str]:
        return {f"velocity.{self.topic}": f"publishes {self.kind.type_name}"}


class VelocitySubscriber:
    """Twist or TwistStamped commands on ``topic`` to ``callback(twist)``; ``cmd_type`` is
    ``auto`` (the publishers' type) or ``twist`` / ``twist_stamped`` (that type only)."""

    def __init__(
        self,
        adapter: Any,
        topic: str,
        callback: Callable[[Twist], None],
        cmd_type: str = AUTO,
        where: str = "",
    ) -> None:
        self.adapter = adapter
        self.callback = callback
        where = where or f"{adapter.node.get_name()}: parameter cmd_type"
        self.auto = str(cmd_type).strip().lower() == AUTO
        self.pinned: VelocityType | None = None
        if not self.auto:
            self.pinned = parse_velocity_type(
                cmd_type, where, (VelocityType.TWIST, VelocityType.TWIST_STAMPED)
            )
        self.topic = adapter.node.resolve_topic_name(topic)
        self.sub: Any = None
        self.kind: VelocityType | None = None
        self.got: str | None = None  # the type of the last message taken
        self.warning: str | None = None
        self.switches = 0
        if self.pinned is not None:
            self._subscribe(self.pinned)
        else:
            self._discover()
            from rclpy.clock import Clock, ClockType

            # A steady clock: under use_sim_time a node clock stands still until /clock runs,
            # and a lock-step simulator runs it only once its command is answered.
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            adapter.node.create_timer(DISCOVERY_PERIOD_S, self._discover, clock=steady)
        adapter.velocity_ports.append(self)

    def _subscribe(self, kind: VelocityType) -> None:
        node = self.adapter.node
        if self.sub is not None:
            node.destroy_subscription(self.sub)
            self.switches += 1
        self.kind = kind
        self.sub = node.create_subscription(
            message_class(kind), self.topic, self._on_msg, command_qos()
        )
        if self.auto:
            node.get_logger().info(f"{self.topic}: taking {kind.type_name} (its publishers' type)")

    def _on_msg(self, msg: Any) -> None:
        assert self.kind is not None
        self.got = self.kind.type_name
        self.callback(twist_of(msg))

    def publisher_types(self) -> set[str]:
        """The type names the topic's publishers send."""
        return {i.topic_type for i in self.adapter.node.get_publishers_info_by_topic(self.topic)}

    def _discover(self) -> None:
        kinds = {kind_of_type_name(t) for t in self.publisher_types()}
        twists = {k for k in kinds if k is not None and k.is_twist}
        if len(twists) == 1 and self.kind not in twists:
            self._subscribe(next(iter(twists)))

    def check(self) -> str | None:
        """A warning when publishers send a type this subscription does not take."""
        types = self.publisher_types()
        takes = {self.kind.type_name} if self.kind is not None else set()
        others = sorted(types - takes)
        warning = None
        if others:
            hint = (
                "set cmd_type: auto, or the publisher's type"
                if not self.auto
                else "publish one type on it"
            )
            taking = self.kind.type_name if self.kind is not None else "nothing yet"
            warning = (
                f"TYPE MISMATCH on {self.topic}: a publisher sends {', '.join(others)}; this "
                f"node takes {taking} ({hint})"
            )
        if warning != self.warning and warning is not None:
            self.adapter.node.get_logger().warn(warning)
        self.warning = warning
        return warning

    def values(self) -> dict[str, str]:
        if self.kind is None:
            state = "no publisher yet (cmd_type auto)"
        else:
            how = "detected" if self.auto else "cmd_type"
            got = f", last message {self.got}" if self.got else ", no message yet"
            state = f"takes {self.kind.type_name} ({how}){got}"
        return {f"velocity.{self.topic}": state}


def require_twist(kind: VelocityType, node: str) -> VelocityType:
    """``kind`` when it is a Twist type; UserError for a node whose output must be a Twist."""
    if not kind.is_twist:
        raise UserError(f"{node}: cmd_type car is not possible here; use twist or twist_stamped")
    return kind
