"""``sign_controller``: detections and odometry in, ``cmd_vel_in`` out, around the core SignController.

Subscribes ``detections`` (edgedrive_msgs/SignDetections), ``odom`` (nav_msgs/Odometry), the
collision monitor's ``collision_monitor/state`` (std_msgs/String, JSON) and, optionally,
``base_cmd`` (Twist: a line follower's command, whose arc the controller keeps). Each
detections message is one step of :meth:`~edgedrive.control.sign_controller.SignController.step`
at this node's clock, with the frame's stamp; the command goes to ``cmd_vel_in``, the collision
monitor's input, never to the motors directly. The monitor's verdict on it comes back on its
state topic and is passed on with ``safety_feedback`` (a stopped command holds the state
machine). ``profile``: a sign controller profile (``turtlebot4_yolo``) or YAML file.

Each sign acted on and each state change is published on ``~/events`` (std_msgs/String, JSON:
``{"kind": "sign", "time", "sign", "action", "detail"}`` or ``{"kind": "transition", "time",
"from", "to", "reason"}``; times on this node's clock, s). With ``summary_file``, all of them
(``events``, ``transitions``, the controller's ``stats``) are written there as JSON on the way
out.

Under ``use_sim_time`` the step's time is the newest of this node's clock and the frame's
stamp: ``/clock`` and the detections are two topics, and the frame may arrive first.

Safety: stale odometry or no detections for the profile's timeouts put the controller in
SAFE_STOP (zero); if the detector dies altogether no step runs, and the collision monitor's
command watchdog stops the robot. On shutdown: a zero command.

Command types (:mod:`edgedrive.ros.velocity`): ``cmd_type`` is what ``cmd_vel_in`` carries
(``twist``, ``twist_stamped``, or ``car`` at ``max_linear`` m/s and ``max_angular`` rad/s per
unit); ``base_cmd`` takes Twist or TwistStamped, whichever its publisher sends
(``base_cmd_type: auto``), named in /diagnostics. Number parameters have ranges (``ranges``).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from edgedrive import messages as m
from edgedrive.ros.interfaces import import_msgs
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.nodes.sign_detector import detections_from_msg
from edgedrive.ros.qos import command_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.velocity import VelocityType, resolve_cmd_type
from edgedrive.ros.velocity_io import VelocityPublisher, VelocitySubscriber
from edgedrive.types import STOP, Odometry, Twist


class SignControllerNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "sign_controller"
    defaults = {
        "profile": "turtlebot4_yolo",
        "summary_file": "",
        "cmd_type": "twist",  # cmd_vel_in: twist | twist_stamped | car
        "base_cmd_type": "auto",  # base_cmd: auto | twist | twist_stamped
        "max_linear": 0.306,  # m/s at throttle 1 (cmd_type car): the TurtleBot 4's top speed
        "max_angular": 2.62,  # rad/s at steering 1 (cmd_type car)
    }
    ranges = {
        "max_linear": Range(0.01, 20.0, "m/s"),
        "max_angular": Range(0.01, 50.0, "rad/s"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from nav_msgs.msg import Odometry as OdomMsg
        from std_msgs.msg import String

        from edgedrive.control.sign_config import load_sign_config
        from edgedrive.control.sign_controller import SignController

        self.controller = SignController(load_sign_config(str(self.params["profile"])))
        self.classes = rclpy_classes()
        msgs = import_msgs().msg
        p = self.params
        kind = resolve_cmd_type(self.node.get_name(), p, VelocityType.TWIST)
        self.pub = VelocityPublisher(
            self, "cmd_vel_in", kind, float(p["max_linear"]), float(p["max_angular"])
        )
        self.events_pub = self.node.create_publisher(String, "~/events", command_qos())
        self._sim_time = bool(self.node.get_parameter("use_sim_time").value)
        self._n_events = self._n_transitions = 0
        self.node.create_subscription(
            msgs.SignDetections, "detections", self._on_detections, command_qos()
        )
        self.node.create_subscription(OdomMsg, "odom", self._on_odom, command_qos())
        self.base_in = VelocitySubscriber(
            self,
            "base_cmd",
            self._on_base,
            str(p["base_cmd_type"]),
            where=f"{self.node.get_name()}: parameter base_cmd_type",
        )
        self.node.create_subscription(
            String, "collision_monitor/state", self._on_state, command_qos()
        )
        self.odom: Odometry | None = None
        self.base: Twist | None = None

    def _on_odom(self, msg: Any) -> None:
        try:
            self.odom = m.odom_from_msg(msg)
        except ValueError:
            self.telemetry.on_drop("bad_odom")

    def _on_base(self, cmd: Twist) -> None:
        self.base = cmd

    def _on_state(self, msg: Any) -> None:
        try:
            state = json.loads(msg.data)
            stopped = float(state["ratio"]) == 0.0
        except (ValueError, KeyError, TypeError):
            self.telemetry.on_drop("bad_monitor_state")
            return
        self.controller.safety_feedback(stopped, self.now())

    def _on_detections(self, msg: Any) -> None:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        odom, self.odom = self.odom, None  # each odometry message is used once, when new
        stamp = m.stamp_of(msg.header)
        now = max(self.now(), stamp) if self._sim_time else self.now()
        cmd = self.controller.step(
            detections_from_msg(msg), odom, self.base, now=now, detections_stamp=stamp
        )
        self.pub.publish(cmd)
        self._publish_events()
        self.telemetry.on_processed(time.perf_counter() - t0)

    def _publish_events(self) -> None:
        from std_msgs.msg import String

        ctrl = self.controller
        for ev in ctrl.events[self._n_events :]:
            self.events_pub.publish(String(data=json.dumps({"kind": "sign", **asdict(ev)})))
        for tr in ctrl.transitions[self._n_transitions :]:
            self.events_pub.publish(
                String(data=json.dumps({"kind": "transition", **_transition(tr)}))
            )
        self._n_events, self._n_transitions = len(ctrl.events), len(ctrl.transitions)

    def summary(self) -> dict[str, Any]:
        """The sign events, state transitions and counters so far."""
        ctrl = self.controller
        return {
            "events": [asdict(e) for e in ctrl.events],
            "transitions": [_transition(t) for t in ctrl.transitions],
            "stats": dict(ctrl.stats),
            "state": str(ctrl.state),
        }

    def health(self) -> tuple[bool, str]:
        from edgedrive.control.sign_controller import SignState

        state = self.controller.state
        return state != SignState.SAFE_STOP, str(state)

    def on_stop(self) -> None:
        self.pub.publish(STOP)
        path = str(self.params["summary_file"])
        if path:
            tmp = Path(path).with_suffix(".partial")
            tmp.write_text(json.dumps(self.summary(), indent=2))
            tmp.replace(path)


def _transition(t: Any) -> dict[str, Any]:
    return {"time": t.time, "from": t.from_state.value, "to": t.to_state.value, "reason": t.reason}
