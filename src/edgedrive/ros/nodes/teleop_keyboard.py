"""``teleop_keyboard``: teleop_twist_keyboard's keys on this terminal, published at a fixed rate.

Reads raw stdin (:class:`~edgedrive.teleop.terminal.RawTerminal`, restored when the node
ends), feeds :class:`~edgedrive.teleop.keyboard.KeyboardTeleop` and publishes, every
1/``rate`` s, the command on ``topic`` as ``cmd_type`` (:mod:`edgedrive.ros.velocity`):
``twist`` (default, topic ``cmd_vel``), ``twist_stamped`` (stamped with this node's clock in
``base_link``, topic ``cmd_vel``) or ``car`` (edgedrive_msgs/CarCommand, topic ``cmd_car``;
``car: true`` is the older form). Parameters: ``defaults`` (speeds in m/s and rad/s, timeout in
s), each number with its range (``ranges``). A listener on ``topic`` that wants another type is
a WARN in /diagnostics.

**Stopped** means no motion: before the first movement key, after ``k`` or any other key, the
key timeout, and quit (Ctrl-C, Ctrl-D, stdin closed). ``on_stop`` says what ``topic`` gets
meanwhile and on the way out (Ctrl-C, SIGINT, SIGTERM, a crash): ``zero``, zero commands (the
stop for a robot driven directly); ``silent``, nothing, for a pilot node, which takes every
message on its ``teleop`` input as a live human and in ``local`` would keep its own throttle;
``auto`` (default), silent when the topic's last name is ``teleop``
(:func:`~edgedrive.control.teleop.silent_on_stop`).

**The E-stop topic** (``estop_topic``, default ``/estop/keyboard``; ``none`` or ``""`` off):
std_msgs/Bool (:mod:`edgedrive.ros.estop`), True from the tick that finds the keyboard stopped
until the one that finds it moving, and True on the way out; published before that tick's
command, on each change, transient local. A pilot listening there (its ``estop_topics``) stops
at once rather than when its heartbeat lapses.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

from edgedrive.config import ConfigError
from edgedrive.control.teleop import ON_STOP_CHOICES, silent_on_stop
from edgedrive.ros.estop import EstopPublisher, optional_topic
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.velocity import VelocityType, resolve_cmd_type
from edgedrive.ros.velocity_io import VelocityPublisher
from edgedrive.teleop.keyboard import DEFAULT_KEY_TIMEOUT_S, KeyboardTeleop
from edgedrive.teleop.terminal import RawTerminal
from edgedrive.types import CarCommand, Twist


class TeleopKeyboardNode(NodeAdapter):
    """See the module docstring. ``stop``: set on quit (else the node raises SIGINT, which the
    runner turns into its stop)."""

    name = "teleop_keyboard"
    defaults = {
        "topic": "",  # "" = cmd_vel, or cmd_car for cmd_type car
        "cmd_type": "",  # twist | twist_stamped | car ("": twist, or car with car: true)
        "car": False,  # the older form of cmd_type: car
        "rate": 20.0,  # Hz
        "speed": 0.2,  # m/s
        "turn": 1.0,  # rad/s
        "max_speed": 1.0,  # m/s, throttle 1 for a car
        "max_turn": 2.0,  # rad/s, full steering for a car
        "key_timeout": DEFAULT_KEY_TIMEOUT_S,  # s
        "fd": 0,  # the terminal's file descriptor
        "on_stop": "auto",  # auto | zero | silent: what topic gets while stopped and on exit
        "estop_topic": "/estop/keyboard",  # std_msgs/Bool, True while stopped ("none": off)
    }
    ranges = {
        "rate": Range(1.0, 200.0, "Hz"),
        "speed": Range(0.0, 20.0, "m/s"),
        "turn": Range(0.0, 50.0, "rad/s"),
        "max_speed": Range(0.01, 20.0, "m/s"),
        "max_turn": Range(0.01, 50.0, "rad/s"),
        "fd": Range(0, 65535),
    }

    def __init__(self, ctx: Any, stop: threading.Event | None = None) -> None:
        super().__init__(ctx)
        p = self.params
        self.stop = stop
        self.kind = resolve_cmd_type(self.node.get_name(), p, VelocityType.TWIST)
        self.car = self.kind is VelocityType.CAR
        self.core = KeyboardTeleop(
            speed=float(p["speed"]),
            turn=float(p["turn"]),
            max_speed=float(p["max_speed"]),
            max_turn=float(p["max_turn"]),
            key_timeout_s=float(p["key_timeout"]),
        )
        self.classes = rclpy_classes()
        topic = str(p["topic"]) or ("cmd_car" if self.car else "cmd_vel")
        on_stop = str(p["on_stop"])
        if on_stop not in ON_STOP_CHOICES:
            raise ConfigError(
                f"teleop_keyboard: on_stop must be one of {', '.join(ON_STOP_CHOICES)}, "
                f"got {on_stop!r}"
            )
        self.silent = silent_on_stop(on_stop, topic)
        self.silent_ticks = 0  # ticks that sent nothing because the keyboard was stopped
        estop_topic = optional_topic(p["estop_topic"])
        self.estop = EstopPublisher(self.node, estop_topic) if estop_topic else None
        self.pub = VelocityPublisher(
            self, topic, self.kind, float(p["max_speed"]), float(p["max_turn"])
        )
        self.node.get_logger().info(
            f"{self.kind} commands on {topic}; while stopped and on exit: "
            f"{'nothing' if self.silent else 'zeros'} (on_stop {on_stop}); "
            + (f"the stop held on {estop_topic}" if estop_topic else "no E-stop topic")
        )
        self.term = RawTerminal(int(p["fd"]))
        self.term.__enter__()
        self.term.write(self.core.help_text() + self.core.status() + "\n")
        self._status = self.core.status()
        self.stopped = False
        self.node.create_timer(1.0 / float(p["rate"]), self._tick)

    def _tick(self) -> None:
        if self.stopped:  # the runner still spins to flush the stop: publish nothing else
            return
        now = self.now()
        n = self.core.drain(self.term.read_key, now)
        if n:
            self.telemetry.on_input()
        stopped = self.core.stopped(now)
        if self.estop is not None:  # before the command: a pilot hears the stop first
            self.estop.set(stopped)
        if self.silent and stopped:
            self.silent_ticks += 1
        else:
            self.publish_command(now)
        if self.core.status() != self._status:
            self._status = self.core.status()
            self.term.write(self._status + "\n")
        if self.core.quit:
            if self.stop is not None:
                self.stop.set()
            else:
                signal.raise_signal(signal.SIGINT)

    def publish_command(self, now: float) -> None:
        self.pub.publish(self.core.car_command(now) if self.car else self.core.twist(now))

    def on_stop(self) -> None:
        self.stopped = True
        if self.estop is not None:
            self.estop.set(True)  # nobody at the keys any more
        self.node.get_logger().info(
            f"stopped: {self.silent_ticks} ticks sent nothing while stopped"
            + (f", the stop held on {self.estop.topic}" if self.estop is not None else "")
        )
        if self.silent:  # a zero would be a live human to a pilot in local mode
            return
        self.pub.publish(CarCommand(0.0, 0.0) if self.car else Twist(0.0, 0.0))

    def close(self) -> None:
        self.term.restore()
        super().close()
