"""The car driver's pulses and stop rules on the simulated PCA9685, time from a fake clock."""

from __future__ import annotations

import math

import pytest

from edgedrive.config import ConfigError
from edgedrive.hardware.motors.calibration import (
    default_calibration,
    dump_calibration,
    load_calibration,
    save_calibration,
    with_values,
)
from edgedrive.hardware.motors.car import CarDriver
from edgedrive.hardware.motors.pca9685 import PCA9685, ticks_to_us
from edgedrive.hardware.motors.sim_board import SimBus
from edgedrive.types import CarCommand

ADDR = 0x40
# A calibration unlike the defaults, so a driver ignoring the file shows it.
SETS = [
    "steering.channel=5",
    "steering.left=300",
    "steering.center=350",
    "steering.right=420",  # this servo's left is the shorter pulse
    "throttle.channel=2",
    "throttle.forward=480",
    "throttle.stopped=380",
    "throttle.reverse=260",
    "esc.arm_s=1.0",
]


def make(*extra: str, timeout_s: float = 0.25):
    cal = with_values(default_calibration("car"), [*SETS, *extra])
    sim = SimBus(addresses=[ADDR])
    drv = CarDriver(cal, PCA9685(sim, ADDR, sleep=lambda s: None), timeout_s=timeout_s)
    return drv, sim


def pulses(sim: SimBus) -> tuple[int | None, int | None]:
    return sim.pulse(ADDR, 5), sim.pulse(ADDR, 2)


def armed(*extra: str, **kw):
    drv, sim = make(*extra, **kw)
    drv.start(0.0)
    return drv, sim


def test_arming_holds_neutral_then_drives():
    drv, sim = make()
    drv.start(10.0)
    assert sim.frequency_hz(ADDR) == pytest.approx(59.84, abs=0.01)  # prescale 101
    assert pulses(sim) == (350, 380)
    assert drv.command(CarCommand(0.0, 1.0), 10.5) is False  # still arming
    assert pulses(sim) == (350, 380)
    assert drv.counts["arming"] == 1
    assert drv.command(CarCommand(0.0, 1.0), 11.0) is True
    assert pulses(sim) == (350, 480)


@pytest.mark.parametrize(
    ("steering", "throttle", "want"),
    [
        (1.0, 1.0, (300, 480)),  # full left, full forward
        (-1.0, 0.0, (420, 380)),  # full right, stopped
        (0.5, 0.5, (325, 430)),  # halfway on each side of centre / stopped
        (-0.5, 0.25, (385, 405)),
        (0.0, 0.0, (350, 380)),
    ],
)
def test_pulse_registers_for_commands(steering, throttle, want):
    drv, sim = armed()
    drv.command(CarCommand(steering, throttle), 2.0)
    assert pulses(sim) == want


def test_limits_clamp_and_count():
    drv, sim = armed("limits.max_throttle=0.5", "limits.max_steering=0.5", "limits.max_reverse=0.2")
    drv.command(CarCommand(1.0, 1.0), 2.0)
    assert pulses(sim) == (325, 430)
    assert drv.counts["clamped"] == 1
    drv.command(CarCommand(0.2, 0.3), 2.1)
    assert pulses(sim) == (340, 410)
    assert drv.counts["clamped"] == 1
    drv, sim = armed("limits.max_reverse=0.5", "esc.reverse=direct")
    drv.command(CarCommand(0.0, -1.0), 2.0)
    assert pulses(sim)[1] == 320
    assert drv.counts["clamped"] == 1


@pytest.mark.parametrize(
    ("cmd", "reason"),
    [
        (CarCommand(math.nan, 0.2), "nonfinite"),
        (CarCommand(0.0, math.inf), "nonfinite"),
        (CarCommand(1.5, 0.2), "out_of_range"),
        (CarCommand(0.0, -1.01), "out_of_range"),
    ],
)
def test_bad_commands_refused_counted_and_stop(cmd, reason):
    drv, sim = armed()
    drv.command(CarCommand(0.3, 0.5), 2.0)
    assert pulses(sim) != (350, 380)
    assert drv.command(cmd, 2.05) is False
    assert drv.counts[reason] == 1
    assert pulses(sim) == (350, 380)
    assert drv.command(CarCommand(0.3, 0.5), 2.1) is True  # a good command drives again


def test_rounding_past_one_is_not_refused():
    drv, sim = armed()
    assert drv.command(CarCommand(1.0 + 1e-9, 1.0 + 1e-9), 2.0) is True
    assert pulses(sim) == (300, 480)


def test_neutral_after_commands_go_quiet():
    drv, sim = armed()
    drv.command(CarCommand(0.5, 0.5), 2.0)
    drv.tick(2.2)
    assert pulses(sim) == (325, 430)  # 0.2 s: still fresh
    drv.tick(2.26)
    assert pulses(sim) == (350, 380)
    assert drv.counts["stale_stops"] == 1
    assert "no command" in drv.stopped
    drv.tick(2.5)
    assert drv.counts["stale_stops"] == 1  # one stop, not one per tick
    drv.command(CarCommand(0.0, 0.5), 3.0)
    assert pulses(sim) == (350, 430)


def test_timeout_is_the_callers():
    drv, sim = armed(timeout_s=1.0)
    drv.command(CarCommand(0.0, 0.5), 2.0)
    drv.tick(2.9)
    assert pulses(sim)[1] == 430
    drv.tick(3.01)
    assert pulses(sim)[1] == 380


def test_estop_holds_neutral_until_released_and_a_command():
    drv, sim = armed()
    drv.command(CarCommand(0.0, 0.5), 2.0)
    drv.set_estop(True, 2.01)
    assert pulses(sim) == (350, 380)
    assert drv.command(CarCommand(0.0, 0.5), 2.02) is False
    assert drv.counts["estop"] == 1
    assert pulses(sim) == (350, 380)
    drv.set_estop(False, 2.03)
    assert pulses(sim) == (350, 380)
    drv.command(CarCommand(0.0, 0.5), 2.04)
    assert pulses(sim) == (350, 430)
    assert drv.counts["estops"] == 1


def test_stop_and_close_write_neutral():
    drv, sim = armed()
    drv.command(CarCommand(-1.0, 1.0), 2.0)
    drv.stop("SIGTERM")
    assert pulses(sim) == (350, 380)
    drv.command(CarCommand(-1.0, 1.0), 2.1)
    drv.close()
    assert pulses(sim) == (350, 380)


def test_reverse_goes_through_brake_then_neutral():
    drv, sim = armed("esc.brake_s=0.1", "esc.neutral_s=0.1")
    drv.command(CarCommand(0.0, 0.5), 2.0)
    back = CarCommand(0.0, -0.5)  # reverse pulse 380 - 0.5 * 120 = 320
    drv.command(back, 2.05)
    assert pulses(sim)[1] == 320  # brake: the reverse pulse
    drv.tick(2.1)
    assert pulses(sim)[1] == 320
    drv.tick(2.16)
    assert pulses(sim)[1] == 380  # neutral gap
    drv.command(back, 2.2)
    assert pulses(sim)[1] == 380
    drv.tick(2.27)
    assert pulses(sim)[1] == 320  # now reverse
    assert drv.esc_reversing
    drv.command(CarCommand(0.0, 0.0), 2.3)
    drv.command(back, 2.35)  # from reverse through neutral: no brake needed
    assert pulses(sim)[1] == 320
    assert drv.counts["reverse_sequences"] == 1
    drv.command(CarCommand(0.0, 0.3), 2.4)
    assert pulses(sim)[1] == 410
    drv.command(back, 2.45)  # after forward again: the sequence again
    assert drv.counts["reverse_sequences"] == 2


def test_forward_during_the_sequence_cancels_it():
    drv, sim = armed()
    drv.command(CarCommand(0.0, -0.5), 2.0)
    drv.command(CarCommand(0.0, 0.5), 2.02)
    assert pulses(sim)[1] == 430
    drv.tick(2.5)  # no reverse later from a forgotten sequence
    assert pulses(sim)[1] in (380, 430)
    assert not drv.esc_reversing


def test_direct_reverse():
    drv, sim = armed("esc.reverse=direct")
    drv.command(CarCommand(0.0, 0.5), 2.0)
    drv.command(CarCommand(0.0, -1.0), 2.05)
    assert pulses(sim)[1] == 260


def test_calibration_file_round_trip_with_microseconds(tmp_path):
    cal = with_values(default_calibration("car"), SETS)
    path = tmp_path / "car.yaml"
    save_calibration(cal, path)
    text = path.read_text()
    assert load_calibration(path) == cal
    line = next(x for x in text.splitlines() if x.strip().startswith("stopped:"))
    assert f"{ticks_to_us(380, 60):.0f} us" in line
    assert "address: 0x40" in text
    assert dump_calibration(load_calibration(path)) == text


@pytest.mark.parametrize(
    ("sets", "match"),
    [
        (["steering.center=500"], "steering.center .* strictly between"),
        (["throttle.stopped=100"], "throttle.stopped .* strictly between"),
        (["steering.left=5000"], "steering.left"),
        (["throttle.channel=5", "steering.channel=5"], "both 5"),
        (["board.frequency_hz=10"], "board.frequency_hz"),
        (["board.bus=i2c"], "board.bus"),
        (["steering.wheel=1"], "steering.wheel: no such field"),
        (["esc.reverse=sometimes"], "esc.reverse"),
        (["steering.left"], "FIELD=VALUE"),
    ],
)
def test_bad_calibration_values_are_named(sets, match):
    with pytest.raises(ConfigError, match=match):
        with_values(default_calibration("car"), sets)


def test_bad_calibration_file_is_named(tmp_path):
    path = tmp_path / "car.yaml"
    path.write_text("kind: car\nsteering: {left: 460, centre: 375}\n")
    with pytest.raises(ConfigError, match=r"car.yaml: steering.centre: unknown key"):
        load_calibration(path)
    path.write_text("steering: {}\n")
    with pytest.raises(ConfigError, match="kind: expected one of car, diff"):
        load_calibration(path)
