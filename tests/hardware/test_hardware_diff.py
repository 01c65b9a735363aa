"""The diff drive's H-bridge channels and stop rules on the simulated PCA9685 (fake clock)."""

from __future__ import annotations

import math

import pytest

from edgedrive.hardware.motors.calibration import MOTOR_CHANNELS, default_calibration, with_values
from edgedrive.hardware.motors.diff import DiffDriver
from edgedrive.hardware.motors.pca9685 import PCA9685
from edgedrive.hardware.motors.sim_board import SimBus
from edgedrive.types import Twist

ADDR = 0x60
FULL = 4096


def armed(*sets: str):
    cal = with_values(
        default_calibration("diff"),
        ["wheel_base_m=0.2", "max_wheel_speed_mps=0.5", *sets],
    )
    sim = SimBus(addresses=[ADDR])
    drv = DiffDriver(cal, PCA9685(sim, ADDR, sleep=lambda s: None))
    drv.start(0.0)
    return drv, sim


def motor(sim: SimBus, number: int) -> float:
    """The signed duty the H-bridge of motor ``number`` gets, from its three channels."""
    pwm, in1, in2 = MOTOR_CHANNELS[number]
    p, a, b = sim.pulse(ADDR, pwm), sim.pulse(ADDR, in1), sim.pulse(ADDR, in2)
    assert {a, b} <= {0, FULL} and not (a == FULL and b == FULL)  # never both high (brake)
    sign = 1 if a == FULL else -1 if b == FULL else 0
    return sign * p / FULL


def test_board_frequency_and_coasting_at_start():
    drv, sim = armed()
    # 1600 Hz asks for more than the chip makes: the Motor HAT's own choice, prescale 3.
    assert sim.registers(ADDR)[0xFE] == 3
    assert motor(sim, 1) == 0 and motor(sim, 2) == 0


@pytest.mark.parametrize(
    ("v", "w", "left", "right"),
    [
        (0.25, 0.0, 0.5, 0.5),
        (-0.25, 0.0, -0.5, -0.5),
        (0.0, 1.0, -0.2, 0.2),  # counter-clockwise: right wheel forward
        (0.25, 1.0, 0.3, 0.7),
    ],
)
def test_twist_to_wheel_duty(v, w, left, right):
    drv, sim = armed()
    drv.command(Twist(v, w), 1.0)
    assert motor(sim, 1) == pytest.approx(left, abs=1 / FULL)
    assert motor(sim, 2) == pytest.approx(right, abs=1 / FULL)


def test_trim_invert_and_other_motors():
    drv, sim = armed("left.motor=3", "right.motor=4", "right.invert=true", "left.trim=0.8")
    drv.command(Twist(0.25, 0.0), 1.0)
    assert motor(sim, 3) == pytest.approx(0.4, abs=1 / FULL)
    assert motor(sim, 4) == pytest.approx(-0.5, abs=1 / FULL)  # wired backwards
    assert sim.pulse(ADDR, MOTOR_CHANNELS[1][0]) == 0


def test_saturation_keeps_the_curvature():
    drv, sim = armed("limits.max_duty=0.8")
    drv.command(Twist(0.5, 2.5), 1.0)  # wheels 0.25 and 0.75 m/s: duty 0.5 and 1.5
    assert motor(sim, 2) == pytest.approx(0.8, abs=1 / FULL)
    assert motor(sim, 1) == pytest.approx(0.8 / 3, abs=1 / FULL)
    assert drv.counts["saturated"] == 1


def test_stop_rules():
    drv, sim = armed()
    drv.command(Twist(0.25, 0.0), 1.0)
    drv.tick(1.2)
    assert motor(sim, 1) > 0
    drv.tick(1.26)
    assert motor(sim, 1) == 0 and motor(sim, 2) == 0
    assert drv.counts["stale_stops"] == 1
    drv.command(Twist(0.25, 0.0), 2.0)
    assert drv.command(Twist(math.nan, 0.0), 2.01) is False
    assert drv.counts["nonfinite"] == 1
    assert motor(sim, 1) == 0
    drv.command(Twist(0.25, 0.0), 2.02)
    drv.set_estop(True, 2.03)
    assert motor(sim, 1) == 0
    assert drv.command(Twist(0.25, 0.0), 2.04) is False
    assert drv.counts["estop"] == 1
    drv.set_estop(False, 2.05)
    drv.command(Twist(0.25, 0.0), 2.06)
    assert motor(sim, 1) > 0
    drv.stop("SIGTERM")
    assert motor(sim, 1) == 0 and motor(sim, 2) == 0


def test_same_motor_twice_is_an_error():
    from edgedrive.config import ConfigError

    with pytest.raises(ConfigError, match="both 1"):
        with_values(default_calibration("diff"), ["right.motor=1"])
