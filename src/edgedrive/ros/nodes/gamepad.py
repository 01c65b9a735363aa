"""``gamepad``: a Linux gamepad (or a replayed recording of one) driving the robot through the mux.

Every 1/``rate`` s the node reads the device (:class:`~edgedrive.teleop.gamepad.GamepadReader`),
hands the reading to :class:`~edgedrive.control.teleop.TeleopMux` (user mode) and publishes:

- ``joy`` (sensor_msgs/Joy): the pad in the canonical SDL order (teleop/gamepad.py);
- ``topic``: the mux's command as ``cmd_type`` (:mod:`edgedrive.ros.velocity`): ``twist``
  (default ``cmd_vel``: throttle x ``max_speed`` m/s, steering x ``max_turn`` rad/s),
  ``twist_stamped`` (the same, stamped with this node's clock in ``base_link``) or ``car``
  (edgedrive_msgs/CarCommand, default ``cmd_car``; ``car: true`` is the older form). A
  listener there that wants another type is a WARN in /diagnostics;
- ``~/actions`` (std_msgs/String): the recording buttons' actions (record_start, record_stop,
  record_toggle, new_session) for a recorder to carry out.

Parameters: ``defaults``. ``device``: /dev/input/eventN; ``replay``: a recorded event file
instead (tests, demos). ``preset`` and ``mapping`` as for ``edgedrive teleop gamepad``;
``deadman`` and ``mode_buttons`` replace the mapping's deadman control and bind three buttons
to DonkeyCar's modes (user, local_angle, local), checked as a mapping file is. A device that
disconnects (or a replay that ends) gives zero commands from then on; E-stop, deadman and
brake are the mux's rules. On the way out: a zero command.

**In front of a pilot** (the ``pilot-robot`` profile: ``car``, ``topic: teleop``): the pilot
node takes every message on ``teleop`` as a live, enabled human, so in ``local`` mode a zero
command would not stop its own throttle. With ``silent_on_stop`` this node therefore publishes
nothing on ``topic`` while its mux stops (E-stop, deadman released, brake, device gone) and
nothing on the way out: the pilot's heartbeat (``teleop_timeout``) then stops the car in every
mode, as it does when this node dies. ``pilot_node`` names the pilot whose ``mode`` parameter
the mode buttons set (SetParameters; the answer is logged). This node's own mux stays in
``user``: it forwards the human, the pilot decides.

**The E-stop topic** (``estop_topic``, "" off; the profile's ``/estop/gamepad``): std_msgs/Bool
(:mod:`edgedrive.ros.estop`), True from the tick that reads the E-stop until the one that reads
its release, so the pilot stops at once instead of when its heartbeat lapses. With
``estop_any_stop`` every stop of this node's mux is held there too (deadman released, brake,
device gone), and so is the way out. Published on each change; transient local, so a pilot
started later sees the current state.
"""

from __future__ import annotations

from typing import Any

from edgedrive import messages as m
from edgedrive.config import ConfigError, validate
from edgedrive.control.teleop import TeleopMux, device_stop_held
from edgedrive.control.teleop_input import DriveMode, TeleopAction
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.qos import command_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.velocity import VelocityType, resolve_cmd_type
from edgedrive.ros.velocity_io import VelocityPublisher
from edgedrive.teleop.events import EvdevSource, ReplaySource
from edgedrive.teleop.gamepad import GamepadMapping, GamepadReader, load_mapping
from edgedrive.types import CarCommand

#: The mode buttons' actions, in ``mode_buttons`` order.
MODE_ACTIONS = (TeleopAction.MODE_USER, TeleopAction.MODE_LOCAL_ANGLE, TeleopAction.MODE_LOCAL)
_MODE_OF = dict(zip(MODE_ACTIONS, (DriveMode.USER, DriveMode.LOCAL_ANGLE, DriveMode.LOCAL),
                    strict=True))  # fmt: skip


def with_controls(mapping: GamepadMapping, deadman: str, mode_buttons: str) -> GamepadMapping:
    """``mapping`` with ``deadman`` (a control name; "" keeps the mapping's) and
    ``mode_buttons`` ("user,local_angle,local" controls, e.g. ``dpdown,dpleft,dpup``; "" keeps
    the mapping's actions); ConfigError names the parameter and the clash or bad name."""
    data = mapping.model_dump()
    if deadman:
        data["deadman"] = deadman
    if mode_buttons:
        names = [b.strip() for b in mode_buttons.split(",")]
        if len(names) != 3 or not all(names):
            raise ConfigError(
                f"gamepad: mode_buttons must name 3 controls (user, local_angle, local), "
                f"comma-separated, got {mode_buttons!r}"
            )
        actions = {c: a for c, a in data["actions"].items() if a not in MODE_ACTIONS}
        taken = [f"{c} ({actions[c]})" for c in names if c in actions]
        if taken:
            raise ConfigError(
                f"gamepad: mode_buttons: {', '.join(taken)} already bound in the mapping; "
                "choose other buttons"
            )
        actions.update(zip(names, MODE_ACTIONS, strict=True))
        data["actions"] = actions
    return validate(GamepadMapping, data, source="gamepad node parameters (deadman, mode_buttons)")


class GamepadNode(NodeAdapter):
    """See the module docstring."""

    name = "gamepad"
    defaults = {
        "preset": "ps3",
        "mapping": "",  # a mapping YAML file ("" = the preset)
        "device": "",  # /dev/input/eventN
        "replay": "",  # a recorded event file instead of a device
        "topic": "",  # "" = cmd_vel, or cmd_car for cmd_type car
        "cmd_type": "",  # twist | twist_stamped | car ("": twist, or car with car: true)
        "car": False,  # the older form of cmd_type: car
        "rate": 50.0,  # Hz
        "max_speed": 0.5,  # m/s at full throttle (Twist output)
        "max_turn": 1.5,  # rad/s at full steering (Twist output)
        "heartbeat_timeout": 0.5,  # s, the mux's
        "deadman": "",  # a control held to drive ("": the mapping's; give one before a pilot)
        "mode_buttons": "",  # controls for user,local_angle,local ("": the mapping's actions)
        "pilot_node": "",  # the pilot node whose mode the mode buttons set ("": none)
        "silent_on_stop": False,  # nothing on topic while stopped (in front of a pilot)
        "estop_topic": "",  # std_msgs/Bool, True while E-stopped ("": none)
        "estop_any_stop": False,  # also hold it for the deadman, brake, a gone device, exit
    }
    ranges = {
        "rate": Range(1.0, 500.0, "Hz"),
        "max_speed": Range(0.01, 20.0, "m/s"),
        "max_turn": Range(0.01, 50.0, "rad/s"),
        "heartbeat_timeout": Range(0.01, 10.0, "s"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from sensor_msgs.msg import Joy
        from std_msgs.msg import String

        p = self.params
        mapping = load_mapping(str(p["preset"]), str(p["mapping"]) or None)
        mapping = with_controls(mapping, str(p["deadman"]), str(p["mode_buttons"]))
        if p["replay"]:
            source: Any = ReplaySource.from_file(str(p["replay"]))
        elif p["device"]:
            source = EvdevSource(str(p["device"]))
        else:
            raise RuntimeError("gamepad: give device:=/dev/input/eventN or replay:=FILE")
        self.reader = GamepadReader(source, mapping)
        self.mux = TeleopMux(heartbeat_timeout_s=float(p["heartbeat_timeout"]))
        self.period = 1.0 / float(p["rate"])
        self.kind = resolve_cmd_type(self.node.get_name(), p, VelocityType.TWIST)
        self.car = self.kind is VelocityType.CAR
        self.classes = rclpy_classes()
        topic = str(p["topic"]) or ("cmd_car" if self.car else "cmd_vel")
        # A Twist type: throttle x max_speed m/s, steering x max_turn rad/s.
        self.cmd_pub = VelocityPublisher(
            self, topic, self.kind, float(p["max_speed"]), float(p["max_turn"])
        )
        self.joy_pub = self.node.create_publisher(Joy, "joy", command_qos())
        self.action_pub = self.node.create_publisher(String, "~/actions", command_qos())
        self._joy_cls, self._str_cls = Joy, String
        self._gone_logged = False
        self.stopped = False
        self.silent = bool(p["silent_on_stop"])
        self.estop = None
        self.estop_any_stop = bool(p["estop_any_stop"])
        if p["estop_topic"]:
            from edgedrive.ros.estop import EstopPublisher

            self.estop = EstopPublisher(self.node, str(p["estop_topic"]))
        self.pilot_params = None
        if p["pilot_node"]:
            from rclpy.parameter_client import AsyncParameterClient

            self.pilot_params = AsyncParameterClient(self.node, str(p["pilot_node"]))
        self.node.create_timer(self.period, self._tick)

    def health(self) -> tuple[bool, str]:
        r = self.reader
        if r.gone or r.ended:
            return False, f"device gone: {r.gone or 'end of the replay'}"
        return True, str(self.mux.reason)

    def _tick(self) -> None:
        if self.stopped:  # the runner still spins to flush the stop: publish nothing else
            return
        # A replay's clock moves by the period per read; a live device's by the wait.
        inp = self.reader.poll(
            0.0 if not isinstance(self.reader.source, ReplaySource) else self.period, now=self.now()
        )
        self.telemetry.on_input()
        if (self.reader.gone or self.reader.ended) and not self._gone_logged:
            self._gone_logged = True
            self.node.get_logger().error(
                f"gamepad gone ({self.reader.gone or 'end of the replay'}): stopping"
            )
        for action in self.mux.human(inp):
            self.action_pub.publish(self._str_cls(data=str(action)))
        modes = [_MODE_OF[a] for a in inp.actions if a in _MODE_OF]
        self.mux.set_mode(DriveMode.USER)  # this mux forwards the human; a pilot's mux decides
        if modes:
            self._ask_mode(modes[-1])
        cmd = self.mux.step(None, self.now())
        if self.estop is not None:  # before the command: the pilot hears the stop first
            self.estop.set(device_stop_held(self.mux, self.estop_any_stop))
        if not (self.silent and self.mux.reason):
            self.publish(cmd)
        joy = self._joy_cls()
        joy.header = m.header(self.now(), "gamepad", self.classes)
        joy.axes, joy.buttons = self.reader.pad.joy()
        self.joy_pub.publish(joy)

    def _ask_mode(self, mode: DriveMode) -> None:
        log = self.node.get_logger()
        if self.pilot_params is None:
            log.warn(f"mode button {mode}: no pilot_node set", throttle_duration_sec=2)
            return
        from rclpy.parameter import Parameter

        log.info(f"mode {mode}: asking {self.params['pilot_node']}")
        future = self.pilot_params.set_parameters([Parameter("mode", value=str(mode))])
        future.add_done_callback(lambda f: self._mode_answer(mode, f))

    def _mode_answer(self, mode: DriveMode, future: Any) -> None:
        log = self.node.get_logger()
        try:
            result = future.result().results[0]
        except Exception as err:  # no answer: the pilot is gone or not up yet
            log.error(f"mode {mode}: {self.params['pilot_node']} did not answer ({err!r})")
            return
        if result.successful:
            log.info(f"mode {mode}: set on {self.params['pilot_node']}")
        else:
            log.error(f"mode {mode}: refused by {self.params['pilot_node']}: {result.reason}")

    def publish(self, cmd: CarCommand) -> None:
        self.cmd_pub.publish(cmd)

    def on_stop(self) -> None:
        self.stopped = True
        if self.estop is not None and self.estop_any_stop:
            self.estop.set(True)  # this pad is going: nobody holds a deadman any more
        if not self.silent:  # silent: a zero would be a live human to a pilot in local mode
            self.publish(CarCommand(0.0, 0.0))

    def close(self) -> None:
        self.reader.source.close()
        super().close()
