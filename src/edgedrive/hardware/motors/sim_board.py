"""A simulated PCA9685 at register level, on a simulated I2C bus that records every write.

For dry runs without hardware (``bus: sim:PATH`` in a calibration file) and for the tests.
It keeps the chip's rules that a driver can get wrong: power-on state asleep (no pulses) with
MODE1 0x11 and every channel full off; PRE_SCALE written while awake is ignored, and values
under 3 read as 3; a block write moves to the next register only with MODE1.AI set (without
it every byte lands on the first register); ALL_LED_* writes every channel; RESTART reads 1
after sleeping with outputs running and is cleared by writing 1; an address with no chip
raises ``OSError(EREMOTEIO)`` as smbus2 does on a NACK.

State lives in memory, or in a file (``SimBus(path)``) so that the board outlives the process
that drives it: a driver can be SIGKILLed and the board read afterwards, as a real chip holds
its last pulse. The file has the chips' 256 registers per address; ``PATH.log`` gets one line
per register byte written: ``monotonic_s address register value`` (time.monotonic is
system-wide, so another process can compare it with its own clock).
"""

from __future__ import annotations

import errno
import fcntl
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from edgedrive.hardware.motors.pca9685 import (
    AI,
    ALL_LED_ON_L,
    FULL,
    LED0_ON_L,
    MODE1,
    MODE2,
    OSC_HZ,
    PRE_SCALE,
    PRESCALE_MIN,
    RESTART,
    SLEEP,
    TICKS,
    led_register,
)

ADDRESSES = 128
REGS = 256
FILE_SIZE = ADDRESSES + ADDRESSES * REGS  # presence flags, then 256 registers per address


def power_on_registers() -> bytearray:
    """A PCA9685's registers after power-on (datasheet): asleep, all outputs full off."""
    regs = bytearray(REGS)
    regs[MODE1] = SLEEP | 0x01  # ALLCALL
    regs[MODE2] = 0x04
    regs[PRE_SCALE] = 0x1E  # 200 Hz
    for ch in range(16):
        regs[led_register(ch) + 3] = FULL
    return regs


@dataclass(frozen=True)
class Write:
    """One register byte written: when (time.monotonic, s), where, what."""

    t: float
    address: int
    register: int
    value: int


def _apply(regs: bytearray, register: int, value: int) -> None:
    """One byte written to a chip's register, with the chip's rules."""
    if register == MODE1:
        old = regs[MODE1]
        new = value & 0x7F
        restart = old & RESTART and not value & RESTART  # writing 1 clears it, 0 keeps it
        if new & SLEEP and not old & SLEEP and _any_running(regs):
            restart = True
        regs[MODE1] = new | (RESTART if restart else 0)
    elif register == PRE_SCALE:
        if regs[MODE1] & SLEEP:  # writable only while the oscillator is off
            regs[PRE_SCALE] = max(value, PRESCALE_MIN)
    elif ALL_LED_ON_L <= register <= ALL_LED_ON_L + 3:
        for ch in range(16):
            regs[led_register(ch) + register - ALL_LED_ON_L] = value
    elif register < PRE_SCALE:
        regs[register] = value


def _any_running(regs: bytearray) -> bool:
    return any(not regs[led_register(ch) + 3] & FULL for ch in range(16))


def pulse_of(regs: bytes | bytearray, channel: int) -> int | None:
    """Ticks high per period on ``channel`` (4096 full on), or None while asleep (no pulses)."""
    if regs[MODE1] & SLEEP:
        return None
    base = led_register(channel)
    on = regs[base] | (regs[base + 1] & 0x0F) << 8
    off = regs[base + 2] | (regs[base + 3] & 0x0F) << 8
    if regs[base + 3] & FULL:
        return 0
    if regs[base + 1] & FULL:
        return TICKS
    return (off - on) % TICKS


class SimBus:
    """An I2C bus with simulated PCA9685s, in memory (``path=None``) or in a file."""

    def __init__(self, path: str | Path | None = None, addresses: Iterable[int] = ()) -> None:
        self.path = None if path is None else Path(path)
        self.log: list[Write] = []  # in memory only; a file bus logs to PATH.log
        if self.path is None:
            self._mem = bytearray(FILE_SIZE)
            for a in addresses:
                self._add(self._mem, a)
        else:
            self.create(self.path, addresses)
            self._fd = os.open(self.path, os.O_RDWR)

    @staticmethod
    def create(path: str | Path, addresses: Iterable[int]) -> None:
        """A board file with a powered-on chip at each of ``addresses``; chips already in
        the file keep their state. Changed in place under the lock, never replaced: another
        process with the file open (a running driver) keeps writing to the same board."""
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            data = bytearray(os.pread(fd, FILE_SIZE, 0))
            data.extend(bytes(FILE_SIZE - len(data)))
            for a in addresses:
                if not data[a]:
                    SimBus._add(data, a)
            os.pwrite(fd, bytes(data), 0)
        finally:
            os.close(fd)  # also releases the lock

    @staticmethod
    def _add(data: bytearray, address: int) -> None:
        data[address] = 1
        start = ADDRESSES + address * REGS
        data[start : start + REGS] = power_on_registers()

    # --- the storage, one transaction at a time --------------------------------------------

    def _transaction(self, address: int, fn) -> object:
        if self.path is None:
            return self._do(self._mem, address, fn, self.log.append)
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        try:
            data = bytearray(os.pread(self._fd, FILE_SIZE, 0))
            lines: list[Write] = []
            result = self._do(data, address, fn, lines.append)
            if lines:
                os.pwrite(self._fd, bytes(data), 0)
                with open(f"{self.path}.log", "a") as log:
                    log.write(
                        "".join(f"{w.t:.6f} {w.address} {w.register} {w.value}\n" for w in lines)
                    )
            return result
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)

    @staticmethod
    def _do(data: bytearray, address: int, fn, log) -> object:
        if not 0 <= address < ADDRESSES or not data[address]:
            raise OSError(errno.EREMOTEIO, os.strerror(errno.EREMOTEIO))
        start = ADDRESSES + address * REGS
        regs = data[start : start + REGS]
        result = fn(regs, lambda reg, val: log(Write(time.monotonic(), address, reg, val)))
        data[start : start + REGS] = regs
        return result

    # --- smbus2's calls ---------------------------------------------------------------------

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None:
        def fn(regs, log):
            log(register, value)
            _apply(regs, register, value & 0xFF)

        self._transaction(i2c_addr, fn)

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None:
        def fn(regs, log):
            reg = register
            for value in data:
                log(reg, value)
                _apply(regs, reg, value & 0xFF)
                if regs[MODE1] & AI:  # without AI the pointer stays on the first register
                    reg = (reg + 1) % REGS

        self._transaction(i2c_addr, fn)

    def read_byte_data(self, i2c_addr: int, register: int) -> int:
        def fn(regs, log):
            return 0 if ALL_LED_ON_L <= register <= ALL_LED_ON_L + 3 else regs[register]

        return int(self._transaction(i2c_addr, fn))

    def close(self) -> None:
        if self.path is not None and self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    # --- what a test or a dry run reads -----------------------------------------------------

    def registers(self, address: int) -> bytes:
        return bytes(self._transaction(address, lambda regs, log: bytes(regs)))

    def pulse(self, address: int, channel: int) -> int | None:
        """Ticks high per period on a channel (None while asleep)."""
        return pulse_of(self.registers(address), channel)

    def frequency_hz(self, address: int) -> float:
        """The PWM frequency the chip's PRE_SCALE gives at the nominal oscillator."""
        return OSC_HZ / (TICKS * (self.registers(address)[PRE_SCALE] + 1))

    def writes(self) -> list[Write]:
        """Every register byte written so far (a file bus: from its log, all processes)."""
        if self.path is None:
            return list(self.log)
        log = Path(f"{self.path}.log")
        if not log.exists():
            return []
        out = []
        for line in log.read_text().splitlines():
            t, a, r, v = line.split()
            out.append(Write(float(t), int(a), int(r), int(v)))
        return out


def led_writes(writes: Sequence[Write], address: int, channel: int) -> list[Write]:
    """The writes that went to one channel's four LED registers."""
    base = LED0_ON_L + 4 * channel
    return [w for w in writes if w.address == address and base <= w.register < base + 4]
