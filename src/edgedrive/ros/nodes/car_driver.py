"""``car_driver``: edgedrive_msgs/CarCommand on ``cmd_car`` to a Donkey car's PCA9685.

A thin adapter over :class:`~edgedrive.hardware.motors.car.CarDriver` (see it for the pulse
mapping, arming, limits, reverse and the stop rules). Parameters: ``calibration`` (the car
YAML of ``edgedrive calibrate car``), ``bus`` ("" for the file's; a number or ``sim:PATH``),
``cmd_timeout`` (s without a command -> neutral; 0.25), ``tick_period`` (s between stale
checks), ``estop_topics`` (std_msgs/Bool, comma-separated, :mod:`edgedrive.ros.estop`'s QoS;
True on any holds neutral; commands are refused, counted as ``estop_waiting``, while a topic's
state may still be on its way: ``estop_wait`` s from the first command and from a topic's
first publisher, :class:`~edgedrive.ros.estop.UnheardEstops`). SIGINT, SIGTERM and a crash in a callback end in ``on_stop``:
neutral. A SIGKILL cannot be answered here: the board keeps its last pulse, so the launcher
writes neutral itself (:func:`edgedrive.hardware.motors.neutral.neutral_for_node`).
Times are this node's clock. Refused and held commands are counted in /diagnostics.
"""

from __future__ import annotations

import time
from typing import Any

from edgedrive import messages as m
from edgedrive.ros.estop import ESTOP_WAIT_S
from edgedrive.ros.interfaces import import_msgs
from edgedrive.ros.qos import command_qos
from edgedrive.ros.runner import NodeAdapter, Range


class CarDriverNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "car_driver"
    kind = "car"
    defaults = {
        "calibration": "",  # the car calibration YAML (`edgedrive calibrate car`)
        "bus": "",  # "" = the file's board.bus; a number (/dev/i2c-N) or sim:PATH
        "cmd_timeout": 0.25,  # s without a command -> neutral
        "tick_period": 0.02,  # s between stale-input checks
        "estop_topics": "estop",  # std_msgs/Bool stop inputs, comma-separated ("": none)
        "estop_wait": ESTOP_WAIT_S,  # s to wait for an E-stop topic's latched state at start
    }
    ranges = {"estop_wait": Range(0.0, 10.0, "s")}

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from edgedrive.hardware.motors.node_support import EstopHolders, open_driver_board
        from edgedrive.ros.estop import subscribe_estops, topic_list

        p = self.params
        cal, board = open_driver_board(self.name, p["calibration"], self.kind, p["bus"])
        self.driver = self.make_driver(cal, board, float(p["cmd_timeout"]))
        self.driver.start(self.now())
        self.estops = EstopHolders()
        self.subscribe()
        self.unheard = subscribe_estops(
            self.node, topic_list(p["estop_topics"]), self._on_estop, float(p["estop_wait"])
        )
        self.node.create_timer(float(p["tick_period"]), lambda: self.driver.tick(self.now()))
        self.node.get_logger().info(f"{board.name}: {self.describe(cal)}")

    # --- what the diff driver changes -----------------------------------------------------

    def make_driver(self, cal: Any, board: Any, timeout_s: float) -> Any:
        from edgedrive.hardware.motors.car import CarDriver

        return CarDriver(cal, board, timeout_s=timeout_s)

    def subscribe(self) -> None:
        msgs = import_msgs().msg
        self.node.create_subscription(
            msgs.CarCommand,
            "cmd_car",
            lambda msg: self.on_command(m.car_from_msg(msg)),
            command_qos(),
        )

    def describe(self, cal: Any) -> str:
        return (
            f"{cal.board.frequency_hz:g} Hz, steering ch {cal.steering.channel}, throttle ch "
            f"{cal.throttle.channel}, arming {cal.esc.arm_s:g} s, reverse {cal.esc.reverse}"
        )

    # --- inputs ---------------------------------------------------------------------------

    def on_command(self, cmd: Any) -> None:
        from edgedrive.hardware.motors.node_support import new_refusals

        t0 = time.perf_counter()
        self.telemetry.on_input()
        if self.unheard.waiting():  # a stop held before this node started may be on its way
            self.telemetry.on_drop("estop_waiting")
            return
        before = self.driver.counts.copy()
        if self.driver.command(cmd, self.now()):
            self.telemetry.on_processed(time.perf_counter() - t0)
            return
        for reason in new_refusals(before, self.driver.counts):
            self.telemetry.on_drop(reason)

    def _on_estop(self, topic: str, msg: Any) -> None:
        was = self.estops.held
        held = self.estops.update(topic, bool(msg.data))
        self.driver.set_estop(held, self.now())
        if held != was:
            log = self.node.get_logger()
            if held:
                log.warn(f"E-stop held by {', '.join(self.estops.holders())}: neutral")
            else:
                log.info(f"E-stop released by {topic}")

    def health(self) -> tuple[bool, str]:
        from edgedrive.hardware.motors.node_support import health

        return health(self.driver.stopped, self.driver.counts)

    def on_stop(self) -> None:
        try:
            self.driver.stop("node stopping")
        except Exception as err:  # noqa: BLE001 - say it: the board may be holding a pulse
            self.node.get_logger().error(f"could not write neutral: {err!r}")

    def close(self) -> None:
        try:
            self.driver.close()
        except Exception as err:  # noqa: BLE001
            self.node.get_logger().error(f"could not write neutral on close: {err!r}")
        super().close()
