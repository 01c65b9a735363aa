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

from typing import Any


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
