"""The PCA9685 register layer against the register-level simulated board (no hardware)."""

from __future__ import annotations

import pytest

from edgedrive.hardware.motors import pca9685 as chip
from edgedrive.hardware.motors.pca9685 import PCA9685, BoardError, prescale_for, ticks_to_us
from edgedrive.hardware.motors.sim_board import SimBus, led_writes

ADDR = 0x40


def board(sim: SimBus) -> PCA9685:
    return PCA9685(sim, ADDR, sleep=lambda s: None)


@pytest.mark.parametrize(("hz", "register"), [(50, 121), (60, 101), (100, 60)])
def test_prescale_register_for_50_60_100_hz(hz, register):
    # The datasheet's formula: round(25 MHz / (4096 * f)) - 1.
    sim = SimBus(addresses=[ADDR])
    assert board(sim).configure(hz) is True
    regs = sim.registers(ADDR)
    assert regs[chip.PRE_SCALE] == register
    assert not regs[chip.MODE1] & chip.SLEEP  # awake: pulses run
    assert regs[chip.MODE1] & chip.AI
    assert regs[chip.MODE2] & chip.OUTDRV
    # The prescale was written while asleep (the chip ignores it otherwise).
    writes = sim.writes()
    i = next(i for i, w in enumerate(writes) if w.register == chip.PRE_SCALE)
    sleeping = [w for w in writes[:i] if w.register == chip.MODE1]
    assert sleeping and sleeping[-1].value & chip.SLEEP
    # The frequency the chip makes is the nearest its 8-bit prescale allows.
    achieved = sim.frequency_hz(ADDR)
    for other in (register - 1, register + 1):
        assert abs(achieved - hz) <= abs(chip.OSC_HZ / (4096 * (other + 1)) - hz)


def test_sim_board_ignores_prescale_while_awake():
    sim = SimBus(addresses=[ADDR])
    b = board(sim)
    b.configure(60)
    b.write(chip.PRE_SCALE, 30)  # awake: the chip keeps 101
    assert sim.registers(ADDR)[chip.PRE_SCALE] == prescale_for(60)


def test_configure_leaves_a_running_chip_alone():
    sim = SimBus(addresses=[ADDR])
    b = board(sim)
    b.configure(60)
    b.set_ticks(0, 370)
    n = len(sim.writes())
    assert b.configure(60) is False
    assert len(sim.writes()) == n  # no sleep: the ESC's pulses never stop
    assert b.configure(50) is True
    assert sim.pulse(ADDR, 0) == 370


def test_pulse_registers_and_full_on_off():
    sim = SimBus(addresses=[ADDR])
    b = board(sim)
    b.configure(60)
    b.set_ticks(3, 370)
    base = 0x06 + 4 * 3
    got = [(w.register, w.value) for w in led_writes(sim.writes(), ADDR, 3)]
    assert got == [(base, 0), (base + 1, 0), (base + 2, 370 & 0xFF), (base + 3, 370 >> 8)]
    assert sim.pulse(ADDR, 3) == 370
    b.set_ticks(3, 4096)
    assert sim.pulse(ADDR, 3) == 4096
    b.set_ticks(3, 0)
    assert sim.pulse(ADDR, 3) == 0
    with pytest.raises(ValueError, match="0-4096"):
        b.set_ticks(3, 4097)


def test_block_write_without_auto_increment_lands_on_one_register():
    # What a driver that forgot MODE1.AI would get on a real chip: the sim must show it.
    sim = SimBus(addresses=[ADDR])
    b = board(sim)
    b.write(chip.MODE1, 0x00)  # awake, no AI
    b.set_ticks(0, 370)
    assert sim.pulse(ADDR, 0) != 370


def test_all_led_off_writes_every_channel():
    sim = SimBus(addresses=[ADDR])
    b = board(sim)
    b.configure(60)
    for ch in range(16):
        b.set_ticks(ch, 300 + ch)
    b.all_off()
    assert [sim.pulse(ADDR, ch) for ch in range(16)] == [0] * 16
    assert sim.registers(ADDR)[chip.ALL_LED_ON_L + 3] == 0  # ALL_LED reads back 0


def test_power_on_chip_is_asleep_with_no_pulses():
    sim = SimBus(addresses=[ADDR])
    assert sim.pulse(ADDR, 0) is None


def test_no_chip_at_the_address_names_it():
    sim = SimBus(addresses=[0x41])
    with pytest.raises(BoardError, match="0x40.*no answer"):
        board(sim).configure(60)


def test_ticks_in_microseconds():
    # 60 Hz is prescale 101: a tick is 102 / 25 MHz = 4.08 us.
    assert ticks_to_us(370, 60) == pytest.approx(370 * 102 / 25.0)
    with pytest.raises(ValueError, match="Hz on a PCA9685"):
        prescale_for(10)


def test_file_board_is_shared_between_opens(tmp_path):
    path = tmp_path / "board"
    a = SimBus(path, addresses=[ADDR])
    board(a).configure(60)
    board(a).set_ticks(1, 400)
    a.close()
    b = SimBus(path)
    assert b.pulse(ADDR, 1) == 400
    assert [w.register for w in b.writes()][-4:] == [0x0A, 0x0B, 0x0C, 0x0D]
    b.close()


def test_open_bus_errors():
    with pytest.raises(BoardError, match="bus number"):
        chip.open_bus("i2c-1")
    with pytest.raises(BoardError, match="/dev/i2c-97 does not exist"):
        chip.open_bus(97)
