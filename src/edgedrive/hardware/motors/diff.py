"""A JetBot-class differential drive: a Twist to two DC motors on TB6612 H-bridges.

The PCA9685 drives each motor as the Adafruit Motor HAT wires it: a PWM channel to the
bridge's PWMx input (the duty) and two channels used as logic levels (full on / full off) on
IN1 and IN2: IN1 high and IN2 low is forward, the reverse is backward, both low lets the motor
coast. Direction pins change low-side first, so the bridge never sees both high (a short
brake) between two writes.

:class:`DiffDriver` maps a :class:`~edgedrive.types.Twist` (``linear_x`` m/s forward,
``angular_z`` rad/s counter-clockwise, base_link) to wheel speeds ``v -+ w * wheel_base / 2``
(m/s, left and right), then to duty ``speed / max_wheel_speed_mps * trim`` (sign flipped for
an inverted motor). When either duty exceeds ``limits.max_duty`` both are scaled by the same
factor (the turn's curvature stays), counted as ``saturated``. The stop rules are the car
driver's: stale input after ``timeout_s``, E-stop, a non-finite command refused and counted,
:meth:`stop`; a stop is both motors coasting at duty 0. Times come from the caller (s).
"""

from __future__ import annotations

import math
from collections import Counter

from edgedrive.hardware.motors.calibration import DiffCalibration, Motor
from edgedrive.hardware.motors.pca9685 import PCA9685, TICKS
from edgedrive.types import Twist


def wheel_duties(cal: DiffCalibration, twist: Twist) -> tuple[float, float, bool]:
    """(left, right) duty in [-max_duty, max_duty] (> 0 drives the robot forward), and
    whether they were scaled down to fit."""
    half = 0.5 * cal.wheel_base_m * twist.angular_z
    speeds = (twist.linear_x - half, twist.linear_x + half)
    duties = [
        v / cal.max_wheel_speed_mps * m.trim
        for v, m in zip(speeds, (cal.left, cal.right), strict=True)
    ]
    peak = max(abs(d) for d in duties)
    limit = cal.limits.max_duty
    if peak > limit:
        return duties[0] * limit / peak, duties[1] * limit / peak, True
    return duties[0], duties[1], False


class DiffDriver:
    """See the module docstring. ``timeout_s``: stale-command timeout (s)."""

    def __init__(self, cal: DiffCalibration, board: PCA9685, timeout_s: float = 0.25) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.cal = cal
        self.board = board
        self.timeout_s = float(timeout_s)
        self.counts: Counter[str] = Counter()
        self.last_cmd: float | None = None
        self.estop = False
        self.started = False
        self.stopped = "not started"
        self.duties: tuple[float, float] = (0.0, 0.0)

    def _motor(self, motor: Motor, duty: float) -> None:
        pwm, in1, in2 = motor.channels
        if motor.invert:
            duty = -duty
        ticks = min(round(abs(duty) * TICKS), TICKS)
        if ticks == 0:
            self.board.set_ticks(pwm, 0)
            self.board.set_ticks(in1, 0)
            self.board.set_ticks(in2, 0)
            return
        high, low = (in1, in2) if duty > 0 else (in2, in1)
        self.board.set_ticks(low, 0)
        self.board.set_ticks(high, TICKS)
        self.board.set_ticks(pwm, ticks)

    def _write(self, left: float, right: float) -> None:
        self._motor(self.cal.left, left)
        self._motor(self.cal.right, right)
        self.duties = (left, right)

    def _neutral(self, why: str) -> None:
        self.stopped = why
        self._write(0.0, 0.0)

    def start(self, now: float) -> None:
        """Set the board's frequency; both motors coast."""
        self.board.configure(self.cal.board.frequency_hz)
        self.started = True
        self._neutral("no command yet")

    def command(self, twist: Twist, now: float) -> bool:
        """Apply one Twist; False when refused or held (and counted)."""
        if not self.started:
            raise RuntimeError("DiffDriver.start() first")
        if not (math.isfinite(twist.linear_x) and math.isfinite(twist.angular_z)):
            self.counts["nonfinite"] += 1
            self._neutral("non-finite command")
            return False
        if self.estop:
            self.counts["estop"] += 1
            return False
        left, right, saturated = wheel_duties(self.cal, twist)
        if saturated:
            self.counts["saturated"] += 1
        self.counts["applied"] += 1
        self.last_cmd = now
        self.stopped = ""
        self._write(left, right)
        return True

    def set_estop(self, held: bool, now: float) -> None:
        """Hold or release the E-stop; held stops at once."""
        if held and not self.estop:
            self.counts["estops"] += 1
        self.estop = bool(held)
        if held:
            self.last_cmd = None
            self._neutral("E-stop")

    def tick(self, now: float) -> None:
        """The periodic stale-input check."""
        if self.stopped or self.last_cmd is None:
            return
        if now - self.last_cmd > self.timeout_s:
            self.counts["stale_stops"] += 1
            self.last_cmd = None
            self._neutral(f"no command for {self.timeout_s:g} s")

    def stop(self, why: str = "stopped") -> None:
        self.last_cmd = None
        self._neutral(why)

    def close(self) -> None:
        try:
            self.stop("closed")
        finally:
            self.board.close()

    def state(self) -> dict[str, object]:
        return {
            "stopped": self.stopped,
            "estop": self.estop,
            "duty_left": self.duties[0],
            "duty_right": self.duties[1],
            **{f"count.{k}": v for k, v in sorted(self.counts.items())},
        }
