"""``collision_monitor``: the last stage before the motors, around the core CollisionMonitor.

The Nav2 layout: subscribes ``scan`` (LaserScan) and ``cmd_vel_in`` (Twist), publishes
``cmd_vel`` (every incoming command, made safe) and ``~/state`` (std_msgs/String holding JSON:
``action``, ``zone``, ``ratio``, ``reason``, ``min_range_m`` of the last scan's points in the base
frame, ``stamp``, ``clamped``). ``profile``: a collision profile name (``front_sector``, ``zones``) or
YAML file.

Safety: a command is judged against the newest scan on this node's clock (the scans' stamps'
clock: simulated time under ``use_sim_time``). A scan older than the profile's
``source_timeout_s`` stops every command; and when no command has come for ``cmd_timeout`` s, or
the scan went stale, a zero Twist goes out every ``watchdog_period`` s, so that a dead planner or
a dead lidar never leaves the last command standing. ``cmd_timeout`` is on the node's clock
too, so that a lock-step simulator slowed down by a loaded machine is not taken for a dead
planner. A scan or command that cannot be read is counted by reason and never crashes the
node. A scan whose stamp is older than the newest one (``out_of_order``,
:class:`~edgedrive.ros.stamps.StampGuard`) is counted and not used; once the newest is stale,
the next scan is used whatever its stamp. A scan stamped more than ``future_tolerance`` s
ahead of this node's clock (``future_stamp``) is counted and never used, and a scan is stale
when either its stamp or its arrival on this node's clock is older than ``source_timeout_s``:
a lidar whose clock runs ahead stops the robot when it dies like any other. A scan whose
geometry cannot be placed (``bad_scan``: see :mod:`edgedrive.control.collision`) stops every
command until the next good one. Every command is clamped to ``max_linear`` (m/s) and
``max_angular`` (rad/s), the arc kept, and counted (``count.clamped`` in /diagnostics); the defaults
are the OriginBot's limits (the simulator's default robot), each launch profile sets its
robot's. Every timing and speed parameter has a bounded range (``ranges``): a value outside it,
or NaN, refuses to start the node. On shutdown: a zero command.

Command types (:mod:`edgedrive.ros.velocity`): ``cmd_type`` is what ``cmd_vel`` carries
(``twist``, ``twist_stamped`` stamped with this node's clock in ``base_link``, or ``car``:
CarCommand at ``max_linear`` / ``max_angular`` per unit); ``cmd_in_type`` is what
``cmd_vel_in`` takes: ``auto`` (default: whichever of Twist and TwistStamped its publishers
send, named in /diagnostics), ``twist`` or ``twist_stamped``. A listener on ``cmd_vel`` that
wants another type, or a publisher on ``cmd_vel_in`` that sends one, is a WARN in /diagnostics.

The base's hazards (``hazard_topic``, "" off; a TurtleBot 4's ``/hazard_detection``,
irobot_create_msgs/HazardDetectionVector): a report holding one of ``hazard_stop`` (default
``bump,cliff,wheel_drop``) publishes the zero command at once and stops every command until
``hazard_hold`` s after the last such report, or until a report without one
(:class:`~edgedrive.control.collision.HazardStop`). A report stamped more than
``future_tolerance`` s ahead is counted (``dropped.hazard_future_stamp``) and not used; the
hazards seen are counted in /diagnostics (``count.hazard.<type>``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from typing import Any

import numpy as np

from edgedrive import messages as m
from edgedrive.control.collision import HAZARD_TYPES
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.qos import command_qos, sensor_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.stamps import StampGuard
from edgedrive.ros.velocity import VelocityType, resolve_cmd_type
from edgedrive.ros.velocity_io import VelocityPublisher, VelocitySubscriber
from edgedrive.types import STOP, Twist

#: The OriginBot's limits (sim/robots/originbot.yaml: 0.6 m/s wheels 0.11 m apart, so at most
#: 2 * 0.6 / 0.11 = 10.9 rad/s): the simulator's default robot.
DEFAULT_MAX_LINEAR = 0.6  # m/s
DEFAULT_MAX_ANGULAR = 10.9  # rad/s


class CollisionMonitorNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "collision_monitor"
    defaults = {
        "profile": "front_sector",
        "cmd_timeout": 0.5,  # s without a command -> zero Twist
        "watchdog_period": 0.05,  # s
        "future_tolerance": 0.2,  # s a scan's stamp may be ahead of this node's clock
        "max_linear": DEFAULT_MAX_LINEAR,  # m/s: |linear.x| clamp
        "max_angular": DEFAULT_MAX_ANGULAR,  # rad/s: |angular.z| clamp
        "cmd_type": "twist",  # cmd_vel: twist | twist_stamped | car
        "cmd_in_type": "auto",  # cmd_vel_in: auto | twist | twist_stamped
        "hazard_topic": "",  # irobot_create_msgs/HazardDetectionVector ("": none)
        "hazard_stop": "bump,cliff,wheel_drop",  # the hazard types that stop the robot
        "hazard_hold": 0.5,  # s a stopping hazard report holds the stop
    }
    ranges = {
        "cmd_timeout": Range(0.01, 10.0, "s"),
        "watchdog_period": Range(0.005, 1.0, "s"),
        "future_tolerance": Range(0.0, 5.0, "s"),
        "max_linear": Range(0.01, 20.0, "m/s"),
        "max_angular": Range(0.01, 50.0, "rad/s"),
        "hazard_hold": Range(0.0, 10.0, "s"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from sensor_msgs.msg import LaserScan
        from std_msgs.msg import String

        from edgedrive.control.collision import (
            CollisionMonitor,
            HazardStop,
            load_collision_config,
            parse_hazard_types,
        )

        p = self.params
        self.monitor = CollisionMonitor(
            load_collision_config(str(p["profile"])),
            max_linear=float(p["max_linear"]),
            max_angular=float(p["max_angular"]),
            future_tolerance_s=float(p["future_tolerance"]),
        )
        self.classes = rclpy_classes()
        kind = resolve_cmd_type(self.node.get_name(), p, VelocityType.TWIST)
        self.cmd_pub = VelocityPublisher(
            self, "cmd_vel", kind, float(p["max_linear"]), float(p["max_angular"])
        )
        self.state_pub = self.node.create_publisher(String, "~/state", command_qos())
        self.node.create_subscription(LaserScan, "scan", self._on_scan, sensor_qos())
        self.cmd_in = VelocitySubscriber(
            self,
            "cmd_vel_in",
            self._on_twist,
            str(p["cmd_in_type"]),
            where=f"{self.node.get_name()}: parameter cmd_in_type",
        )
        self.hazards: HazardStop | None = None
        if p["hazard_topic"]:
            from irobot_create_msgs.msg import HazardDetectionVector

            where = f"{self.node.get_name()}: parameter hazard_stop"
            self.hazards = HazardStop(
                parse_hazard_types(str(p["hazard_stop"]), where), float(p["hazard_hold"])
            )
            # The Create 3 publishes its hazards best effort (sensor data QoS).
            self.node.create_subscription(
                HazardDetectionVector, str(p["hazard_topic"]), self._on_hazards, sensor_qos()
            )
        self.node.create_timer(float(p["watchdog_period"]), self._watchdog)
        self.stamps = StampGuard(
            rearm_after_s=self.monitor.config.source_timeout_s,
            future_tolerance_s=float(p["future_tolerance"]),
        )
        self.last_cmd: float | None = None
        self.last_verdict: Any = None
        self.watchdog_stops = 0
        self.hazard_stops = 0

    def publish(self, cmd: Twist) -> None:
        self.cmd_pub.publish(cmd)

    def _on_hazards(self, msg: Any) -> None:
        now = self.now()
        stamp = m.stamp_of(msg.header)
        if stamp - now > float(self.params["future_tolerance"]):
            self.telemetry.on_drop("hazard_future_stamp")
            self.node.get_logger().warn(
                f"hazard report dropped (future_stamp): stamp {stamp:.3f} s, this node's "
                f"clock {now:.3f} s",
                throttle_duration_sec=2,
            )
            return
        types = [int(d.type) for d in msg.detections]
        assert self.hazards is not None
        for name in {n for n, v in HAZARD_TYPES.items() if v in types}:
            self.counts[f"hazard.{name}"] += 1
        if self.hazards.update(types, now):
            self.hazard_stops += 1
            self.publish(STOP)  # now, not at the next command
            self.node.get_logger().warn(
                f"stopped: {self.hazards.stop_reason(now)}", throttle_duration_sec=1
            )

    def _on_scan(self, msg: Any) -> None:
        from edgedrive.control.collision import ScanRejected

        now = self.now()
        stamp = m.stamp_of(msg.header)
        why = self.stamps.check(stamp, now)
        if why is not None:  # never used: the stale rule stops the robot if only such come
            self.telemetry.on_drop(why)
            if why == "out_of_order":
                detail = f"stamp {self.stamps.behind_s(stamp):.3f} s behind the newest"
            else:
                detail = f"stamp {stamp:.3f} s, this node's clock {now:.3f} s"
            self.node.get_logger().warn(f"scan dropped ({why}): {detail}", throttle_duration_sec=2)
            return
        try:
            self.monitor.update_scan(m.scan_from_msg(msg), now)
        except ScanRejected as err:  # counted; a bad scan stops every command until a good one
            self.telemetry.on_drop(err.reason)
            self.node.get_logger().warn(
                f"scan dropped ({err.reason}): {err}", throttle_duration_sec=2
            )
            if err.reason == "bad_scan" and self.last_cmd is not None:
                self.publish(STOP)

    def _on_twist(self, cmd: Twist) -> None:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        self.last_cmd = self.now()
        verdict = self.monitor.step(cmd, self.now())
        hazard = self.hazards.stop_reason(self.now()) if self.hazards is not None else None
        if hazard is not None:
            verdict = dataclasses.replace(
                verdict, cmd=STOP, action="hazard", ratio=0.0, reason=hazard
            )
        if verdict.clamped:
            self.counts["clamped"] += 1
            self.node.get_logger().warn(
                f"command clamped: {verdict.reason}", throttle_duration_sec=2
            )
        self.publish(verdict.cmd)
        self._publish_state(verdict)
        self.telemetry.on_processed(time.perf_counter() - t0)

    def _publish_state(self, verdict: Any) -> None:
        from std_msgs.msg import String

        self.last_verdict = verdict
        pts = self.monitor.points
        nearest = float(np.hypot(pts[:, 0], pts[:, 1]).min()) if len(pts) else math.inf
        state = {
            "stamp": self.now(),
            "action": verdict.action,
            "zone": verdict.zone,
            "ratio": verdict.ratio,
            "reason": verdict.reason,
            "min_range_m": nearest if math.isfinite(nearest) else None,
            "clamped": verdict.clamped,
        }
        self.state_pub.publish(String(data=json.dumps(state)))

    def _watchdog(self) -> None:
        # The monitor answers commands; when they stop coming, or the scan goes stale, it must
        # still stop the robot. Before the first command it has commanded nothing.
        if self.last_cmd is None:
            return
        now = self.now()
        idle = not now - self.last_cmd <= float(self.params["cmd_timeout"])
        hazard = self.hazards is not None and self.hazards.stop_reason(now) is not None
        if idle or hazard or self.monitor.stop_reason(now) is not None:  # stale, bad or no scan
            self.watchdog_stops += 1
            self.publish(STOP)

    def health(self) -> tuple[bool, str]:
        v = self.last_verdict
        if v is None:
            return False, "no command yet"
        clamped = self.monitor.totals.clamped
        reason = f"{v.reason}; {clamped} commands clamped since start" if clamped else v.reason
        return v.action in ("none", "slowdown", "limit", "approach", "stop"), reason

    def on_stop(self) -> None:
        self.publish(STOP)
