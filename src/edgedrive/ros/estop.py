"""The explicit E-stop input over ROS 2: std_msgs/Bool, True = stop now and stay stopped.

One topic per source (the gamepad's, the drive page's, a button box's), as twist_mux's lock
topics: a consumer (the pilot node) holds the stop while any of its topics' last value is True,
so one source's release never lifts another's stop (``TeleopMux.hold_estop``).

QoS (:func:`estop_qos`): reliable, transient local, keep last 1. A late-joining consumer gets
each live publisher's current state at once; a publisher that is not transient local is not
heard by it (rclpy logs the incompatible QoS), so publish by hand with
``ros2 topic pub --once --qos-durability transient_local --qos-reliability reliable
/estop std_msgs/msg/Bool '{data: true}'``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

#: s a consumer waits, from its first input and from an E-stop topic's first publisher, for
#: that topic's latched state before it drives without it (the ``estop_wait`` parameter).
ESTOP_WAIT_S = 1.0


def estop_qos() -> Any:
    """Reliable, transient local, depth 1: the current E-stop state, kept for late joiners."""
    from edgedrive.ros.qos import latched_qos

    return latched_qos()


def topic_list(value: Any) -> list[str]:
    """A node parameter naming E-stop topics: comma-separated ("" = none), each once."""
    names = [t.strip() for t in str(value).split(",")]
    out: list[str] = []
    for t in names:
        if t and t not in out:
            out.append(t)
    return out


def optional_topic(value: Any) -> str:
    """A node parameter naming one E-stop topic: ``""`` when it is off (``""`` or ``none``)."""
    name = str(value).strip()
    return "" if name.lower() == "none" else name


class UnheardEstops:
    """Which E-stop topics may still hold a stop that has not reached this node.

    A stop held before a consumer starts reaches it only once DDS has discovered the
    publisher and sent its history, and frames (best effort, no history) can arrive first:
    until then an unheard topic is not a released one. :meth:`waiting` names the topics to
    wait for: every unheard one for ``wait_s`` after the first call (the first input; the
    publisher may not be discovered yet), and one whose publisher is discovered but has sent
    nothing for ``wait_s`` after it was first seen. After that the topic counts as released,
    with one warning (``warn``): its publisher is not reliable and transient local, so it is
    never heard, or has not published. ``publishers(topic)`` is the graph's publisher count.
    Times are :func:`time.monotonic`'s (s): discovery runs on the wall clock, also in a sim.
    """

    def __init__(
        self,
        topics: list[str],
        publishers: Callable[[str], int],
        warn: Callable[[str], None],
        wait_s: float = ESTOP_WAIT_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.unheard = list(topics)
        self.publishers = publishers
        self.warn = warn
        self.wait_s = float(wait_s)
        self.clock = clock
        self.start: float | None = None
        self.seen: dict[str, float] = {}
        self.gave_up: set[str] = set()

    def heard(self, topic: str) -> None:
        """``topic`` delivered a state: from now on its own value holds or releases."""
        if topic in self.unheard:
            self.unheard.remove(topic)

    def waiting(self) -> list[str]:
        """The topics whose state this node must wait for before it drives."""
        if not self.unheard:
            return []
        now = self.clock()
        if self.start is None:
            self.start = now
        out = []
        for topic in self.unheard:
            if topic not in self.seen and self.publishers(topic) > 0:
                self.seen[topic] = now
            if now - self.seen.get(topic, self.start) < self.wait_s:
                out.append(topic)
            elif topic in self.seen and topic not in self.gave_up:
                self.gave_up.add(topic)
                self.warn(
                    f"E-stop topic {topic} has a publisher but no state came in "
                    f"{self.wait_s:g} s: it is not reliable and transient local (so it is never "
                    "heard) or has not published; driving without it"
                )
        return out


def subscribe_estops(
    node: Any, topics: list[str], callback: Callable[[str, Any], None], wait_s: float
) -> UnheardEstops:
    """Subscribes each of ``topics`` (std_msgs/Bool, :func:`estop_qos`) on the rclpy ``node``
    with ``callback(topic, msg)``; returns their :class:`UnheardEstops` (names resolved), each
    topic marked heard by its first message."""
    from std_msgs.msg import Bool

    resolved = [node.resolve_topic_name(t) for t in topics]
    gate = UnheardEstops(resolved, node.count_publishers, node.get_logger().warn, wait_s)

    def on_message(topic: str, name: str, msg: Any) -> None:
        gate.heard(name)
        callback(topic, msg)

    for topic, name in zip(topics, resolved, strict=True):
        node.create_subscription(
            Bool, topic, lambda msg, t=topic, r=name: on_message(t, r, msg), estop_qos()
        )
    return gate


class EstopPublisher:
    """Publishes one source's E-stop state on ``topic``: the first :meth:`set`, then each
    change (the transient-local history keeps the current state for late joiners)."""

    def __init__(self, node: Any, topic: str) -> None:
        from std_msgs.msg import Bool

        self._bool = Bool
        self.topic = topic
        self.pub = node.create_publisher(Bool, topic, estop_qos())
        self.held: bool | None = None
        self.sent = 0

    def set(self, held: bool) -> bool:
        """Publish ``held`` if it differs from the last state sent; True when it published."""
        held = bool(held)
        if held == self.held:
            return False
        self.pub.publish(self._bool(data=held))
        self.held = held
        self.sent += 1
        return True
