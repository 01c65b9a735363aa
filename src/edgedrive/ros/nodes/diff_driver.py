"""``diff_driver``: a Twist (or TwistStamped) on ``cmd_vel`` to a JetBot's motor HAT.

A thin adapter over :class:`~edgedrive.hardware.motors.diff.DiffDriver` (wheel mapping, trims,
saturation, stop rules), with the car driver's parameters and stops (``calibration`` is a
``diff`` file of ``edgedrive calibrate diff``) and ``cmd_type`` (what ``cmd_vel`` carries,
:mod:`edgedrive.ros.velocity`): ``auto`` (default: whichever of Twist and TwistStamped the
topic's publishers send, named in /diagnostics as ``velocity.<topic>``), ``twist`` or
``twist_stamped`` (that type only, subscribed at once; a publisher of the other type is a
WARN in /diagnostics).
"""

from __future__ import annotations

from typing import Any

from edgedrive.ros.nodes.car_driver import CarDriverNode
from edgedrive.ros.velocity import AUTO
from edgedrive.ros.velocity_io import VelocitySubscriber

CMD_TYPES = (AUTO, "twist", "twist_stamped")


class DiffDriverNode(CarDriverNode):
    """See the module docstring. Parameters: ``defaults``."""

    name = "diff_driver"
    kind = "diff"
    defaults = {**CarDriverNode.defaults, "cmd_type": AUTO}

    def make_driver(self, cal: Any, board: Any, timeout_s: float) -> Any:
        from edgedrive.hardware.motors.diff import DiffDriver

        return DiffDriver(cal, board, timeout_s=timeout_s)

    def subscribe(self) -> None:
        self.cmd_in = VelocitySubscriber(
            self, "cmd_vel", self.on_command, str(self.params["cmd_type"])
        )

    def describe(self, cal: Any) -> str:
        return (
            f"{cal.board.frequency_hz:g} Hz, left motor {cal.left.motor}, right motor "
            f"{cal.right.motor}, wheel base {cal.wheel_base_m:g} m, "
            f"{cal.max_wheel_speed_mps:g} m/s at full duty"
        )
