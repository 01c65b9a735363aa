"""Tiny nodes for the launcher and runner tests (run as ``edgedrive node ros_test_nodes:Talker``)."""

from __future__ import annotations

from geometry_msgs.msg import Twist

from edgedrive.ros.qos import command_qos
from edgedrive.ros.runner import NodeAdapter


class Talker(NodeAdapter):
    """Publishes a forward Twist at 20 Hz on ``cmd_vel``; a zero Twist when stopped."""

    name = "talker"
    defaults = {"speed": 0.2}

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.pub = self.node.create_publisher(Twist, "cmd_vel", command_qos())
        self.node.create_timer(0.05, self._tick)
        print(f"talker up, speed {self.params['speed']}", flush=True)

    def _tick(self) -> None:
        msg = Twist()
        msg.linear.x = float(self.params["speed"])
        self.pub.publish(msg)

    def on_stop(self) -> None:
        self.pub.publish(Twist())


class Crasher(NodeAdapter):
    """Raises in a timer callback after ``after_s``: a node with a bug."""

    name = "crasher"
    defaults = {"after_s": 0.5}

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self.node.create_timer(float(self.params["after_s"]), self._boom)

    def _boom(self) -> None:
        raise RuntimeError("a bug in a callback")
