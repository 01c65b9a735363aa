"""``diff_driver``: a Twist (or TwistStamped) on ``cmd_vel`` to a JetBot's motor HAT.

A thin adapter over :class:`~edgedrive.hardware.motors.diff.DiffDriver` (wheel mapping, trims,
saturation, stop rules), with the car driver's parameters and stops (``calibration`` is a
``diff`` file of ``edgedrive calibrate diff``) and ``cmd_type``: ``twist`` or
``twist_stamped`` (what ``cmd_vel`` carries).
"""

from __future__ import annotations

from typing import Any

from edgedrive import messages as m
from edgedrive.errors import UserError
from edgedrive.ros.nodes.car_driver import CarDriverNode
from edgedrive.ros.qos import command_qos

CMD_TYPES = ("twist", "twist_stamped")


class DiffDriverNode(CarDriverNode):
    """See the module docstring. Parameters: ``defaults``."""

    name = "diff_driver"
    kind = "diff"
    defaults = {**CarDriverNode.defaults, "cmd_type": "twist"}

    def make_driver(self, cal: Any, board: Any, timeout_s: float) -> Any:
        from edgedrive.hardware.motors.diff import DiffDriver

        return DiffDriver(cal, board, timeout_s=timeout_s)

    def subscribe(self) -> None:
        kind = str(self.params["cmd_type"])
        if kind not in CMD_TYPES:
            raise UserError(
                f"diff_driver: cmd_type must be one of {', '.join(CMD_TYPES)}, got {kind!r}"
            )
        if kind == "twist":
            from geometry_msgs.msg import Twist as TwistMsg

            cls: Any = TwistMsg
        else:
            from geometry_msgs.msg import TwistStamped as cls
        self.node.create_subscription(
            cls,
            "cmd_vel",
            lambda msg: self.on_command(m.twist_from_msg(_twist(msg))),
            command_qos(),
        )

    def describe(self, cal: Any) -> str:
        return (
            f"{cal.board.frequency_hz:g} Hz, left motor {cal.left.motor}, right motor "
            f"{cal.right.motor}, wheel base {cal.wheel_base_m:g} m, "
            f"{cal.max_wheel_speed_mps:g} m/s at full duty"
        )


def _twist(msg: Any) -> Any:
    return getattr(msg, "twist", msg)
