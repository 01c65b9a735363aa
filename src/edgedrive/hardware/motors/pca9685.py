"""The PCA9685 16-channel, 12-bit PWM chip, register by register, over an smbus2-like bus.

Why our own small register layer over ``smbus2`` and not ``adafruit-circuitpython-pca9685``:
smbus2 is one pure-Python wheel with no dependencies that works on every Linux board with
``/dev/i2c-N`` (Pi, Jetson, RDK X3), whereas the Adafruit driver pulls in Blinka and fifteen
other packages (platform detection, pyftdi, pyusb, sysv_ipc) to reach the same ioctl. The
chip needs five registers (datasheet, NXP PCA9685 rev. 4):

* MODE1 (0x00): bit 7 RESTART, bit 5 AI (register auto-increment), bit 4 SLEEP (oscillator
  off; the power-on state);
* MODE2 (0x01): bit 2 OUTDRV (totem-pole outputs, what servos and the TB6612 inputs need);
* LEDn_ON_L/H, LEDn_OFF_L/H at 0x06 + 4n: the tick (0-4095 of the period) at which output n
  goes high and low; bit 4 of ON_H is "full on", bit 4 of OFF_H "full off" (it wins);
* ALL_LED_ON/OFF (0xFA-0xFD): the same for every channel at once;
* PRE_SCALE (0xFE): ``round(osc / (4096 * f)) - 1``, 3..255, writable only while asleep.

The chip holds its outputs when the controlling process dies: that is why the drivers'
stops write neutral pulses and why :mod:`.neutral` exists.
"""

from __future__ import annotations

import errno
import time
from collections.abc import Callable, Sequence
from typing import Protocol

from edgedrive.errors import UserError

MODE1 = 0x00
MODE2 = 0x01
LED0_ON_L = 0x06
ALL_LED_ON_L = 0xFA
PRE_SCALE = 0xFE

RESTART = 0x80
AI = 0x20
SLEEP = 0x10
ALLCALL = 0x01
OUTDRV = 0x04
FULL = 0x10  # bit 4 of LEDn_ON_H (full on) and LEDn_OFF_H (full off)

OSC_HZ = 25_000_000  # the internal oscillator's nominal rate (boards differ by a few %)
TICKS = 4096  # one PWM period
CHANNELS = 16
PRESCALE_MIN, PRESCALE_MAX = 3, 255
WAKE_S = 500e-6  # the oscillator's start-up time after SLEEP is cleared (datasheet)


class I2CBus(Protocol):
    """The part of ``smbus2.SMBus`` the driver uses (the simulated board has the same)."""

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None: ...

    def read_byte_data(self, i2c_addr: int, register: int) -> int: ...

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None: ...

    def close(self) -> None: ...


class BoardError(UserError):
    """The board did not answer or could not be opened; the message says where and what to do."""


def led_register(channel: int) -> int:
    """LEDn_ON_L of ``channel`` (0-15)."""
    if not 0 <= channel < CHANNELS:
        raise ValueError(f"PCA9685 channel must be 0-{CHANNELS - 1}, got {channel}")
    return LED0_ON_L + 4 * channel


def prescale_for(frequency_hz: float, osc_hz: float = OSC_HZ) -> int:
    """PRE_SCALE for a PWM frequency (Hz): ``round(osc / (4096 f)) - 1``; outside 3..255
    (about 24-1526 Hz at 25 MHz) a ValueError names the range."""
    value = round(osc_hz / (TICKS * float(frequency_hz))) - 1
    if not PRESCALE_MIN <= value <= PRESCALE_MAX:
        lo = osc_hz / (TICKS * (PRESCALE_MAX + 1))
        hi = osc_hz / (TICKS * (PRESCALE_MIN + 1))
        raise ValueError(
            f"PWM frequency must be {lo:.0f}-{hi:.0f} Hz on a PCA9685, got {frequency_hz:g}"
        )
    return value


def tick_us(frequency_hz: float, osc_hz: float = OSC_HZ) -> float:
    """One tick in microseconds at the chip's real rate for ``frequency_hz`` (its prescale
    rounds: 60 Hz is 59.8 Hz, a tick 4.08 us)."""
    return (prescale_for(frequency_hz, osc_hz) + 1) * 1e6 / osc_hz


def ticks_to_us(ticks: int, frequency_hz: float) -> float:
    """A pulse of ``ticks`` in microseconds at ``frequency_hz``, nominal 25 MHz oscillator."""
    return ticks * tick_us(frequency_hz)


def open_bus(spec: int | str, address: int = 0x40) -> I2CBus:
    """The bus a calibration file names: an int N is Linux ``/dev/i2c-N`` (smbus2, the
    ``hardware`` extra); ``sim:PATH`` is the file-backed simulated board of :mod:`.sim_board`,
    with a chip at ``address`` (added, powered on, when the file has none there)."""
    if isinstance(spec, str) and spec.startswith("sim:"):
        from edgedrive.hardware.motors.sim_board import SimBus

        return SimBus(spec.removeprefix("sim:"), addresses=[address])
    try:
        number = int(spec)
    except (TypeError, ValueError):
        raise BoardError(
            f"I2C bus {spec!r}: expected a bus number (1 for /dev/i2c-1) or sim:PATH"
        ) from None
    try:
        from smbus2 import SMBus
    except ImportError:
        raise BoardError(
            "the motor drivers need smbus2: pip install 'edgedrive[hardware]' (or smbus2)"
        ) from None
    try:
        return SMBus(number)
    except FileNotFoundError:
        raise BoardError(
            f"/dev/i2c-{number} does not exist: enable I2C (raspi-config on a Pi) or give the "
            "bus the board is on (`ls /dev/i2c-*`, `i2cdetect -l`)"
        ) from None
    except PermissionError:
        raise BoardError(
            f"/dev/i2c-{number}: permission denied; add yourself to the i2c group "
            "(sudo usermod -aG i2c $USER, then log in again)"
        ) from None


class PCA9685:
    """One PCA9685 at ``address`` on ``bus``. ``sleep`` is injected so tests need no waits."""

    def __init__(
        self,
        bus: I2CBus,
        address: int = 0x40,
        osc_hz: float = OSC_HZ,
        sleep: Callable[[float], None] = time.sleep,
        name: str = "",
    ) -> None:
        self.bus = bus
        self.address = int(address)
        self.osc_hz = float(osc_hz)
        self._sleep = sleep
        self.name = name or f"PCA9685 at {self.address:#04x}"

    def _io(self, what: Callable[[], int | None]) -> int | None:
        try:
            return what()
        except OSError as err:
            if err.errno in (errno.EREMOTEIO, errno.ENXIO, errno.EIO):
                raise BoardError(
                    f"{self.name}: no answer on the I2C bus ({err.strerror or err}); check the "
                    "wiring, the board's power and its address (`i2cdetect -y BUS`)"
                ) from None
            raise

    def read(self, register: int) -> int:
        return int(self._io(lambda: self.bus.read_byte_data(self.address, register)))

    def write(self, register: int, value: int) -> None:
        self._io(lambda: self.bus.write_byte_data(self.address, register, value & 0xFF))

    def configure(self, frequency_hz: float) -> bool:
        """Totem-pole outputs, auto-increment and PRE_SCALE for ``frequency_hz``, the chip
        awake. A chip already so set is left alone (its outputs do not blink: the one-shot
        neutral and a restarted driver keep the pulses running); True when it was changed."""
        want = prescale_for(frequency_hz, self.osc_hz)
        mode1 = self.read(MODE1)
        running = not mode1 & SLEEP and mode1 & AI
        if running and self.read(PRE_SCALE) == want and self.read(MODE2) & OUTDRV:
            return False
        self.write(MODE2, OUTDRV)
        base = mode1 & ~(RESTART | SLEEP)
        self.write(MODE1, base | SLEEP)  # PRE_SCALE is writable only while asleep
        self.write(PRE_SCALE, want)
        self.write(MODE1, base | AI)
        self._sleep(WAKE_S)
        if self.read(MODE1) & RESTART:  # resume the channels as they were before the sleep
            self.write(MODE1, base | AI | RESTART)
        return True

    def set_ticks(self, channel: int, ticks: int) -> None:
        """Output ``channel`` high for ``ticks`` of each period: 0 is full off, 4096 full on."""
        ticks = int(ticks)
        if not 0 <= ticks <= TICKS:
            raise ValueError(f"pulse must be 0-{TICKS} ticks, got {ticks}")
        if ticks == 0:
            data = [0, 0, 0, FULL]
        elif ticks == TICKS:
            data = [0, FULL, 0, 0]
        else:
            data = [0, 0, ticks & 0xFF, ticks >> 8]
        reg = led_register(channel)
        # One block write of ON_L..OFF_H (MODE1.AI set by configure): the channel never shows
        # a half-written pulse between two transactions.
        self._io(lambda: self.bus.write_i2c_block_data(self.address, reg, data))

    def all_off(self) -> None:
        """Every output full off at once (ALL_LED_OFF_H's full-off bit)."""
        self._io(lambda: self.bus.write_i2c_block_data(self.address, ALL_LED_ON_L, [0, 0, 0, FULL]))

    def close(self) -> None:
        self.bus.close()
