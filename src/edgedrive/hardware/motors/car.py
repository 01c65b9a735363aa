"""A Donkey-class car's steering servo and ESC on a PCA9685, without ROS.

:class:`CarDriver` takes normalised :class:`~edgedrive.types.CarCommand` (steering > 0 left,
throttle > 0 forward, both in [-1, 1]) and writes pulses from a
:class:`~edgedrive.hardware.motors.calibration.CarCalibration`: steering piecewise linear
between right, centre and left, throttle between reverse, stopped and forward. The caller
gives the time (s, any monotonic clock: the node's) with every call, so the rules below are
tested without waiting:

* arming: neutral for ``esc.arm_s`` after :meth:`start`; commands meanwhile are held at
  neutral and counted (``arming``);
* stale input: :meth:`tick` more than ``timeout_s`` after the last command writes neutral;
* E-stop (:meth:`set_estop`) writes neutral at once and holds it; commands are counted
  (``estop``) until it is released;
* a non-finite command, or one beyond [-1, 1] (more than :data:`RANGE_EPS`), is refused,
  counted (``nonfinite``, ``out_of_range``) and writes neutral: a sender that produces garbage
  is not driven on;
* limits (``limits.max_*``) clamp, counted (``clamped``);
* reverse: with ``esc.reverse: brake_then_reverse`` a reverse command after forward (or
  after start) is sent as a brake (the reverse pulse, ``brake_s``), neutral (``neutral_s``),
  then reverse, DonkeyCar's sequence for ESCs whose first reverse pulse only brakes;
* :meth:`stop` (shutdown, a signal, a crash) writes neutral.

"Neutral" is steering centre and throttle stopped.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from edgedrive.hardware.motors.calibration import CarCalibration
from edgedrive.hardware.motors.pca9685 import PCA9685
from edgedrive.types import CarCommand

RANGE_EPS = 1e-6  # |value| up to 1 + this is rounding, clamped to 1; beyond it is refused


@dataclass(frozen=True)
class Pulses:
    """What was written: steering and throttle ticks."""

    steering: int
    throttle: int


def steering_ticks(cal: CarCalibration, steering: float) -> int:
    """Ticks for a steering in [-1, 1] (> 0 left)."""
    s = cal.steering
    end = s.left if steering >= 0 else s.right
    return round(s.center + abs(steering) * (end - s.center))


def throttle_ticks(cal: CarCalibration, throttle: float) -> int:
    """Ticks for a throttle in [-1, 1] (> 0 forward)."""
    t = cal.throttle
    end = t.forward if throttle >= 0 else t.reverse
    return round(t.stopped + abs(throttle) * (end - t.stopped))


class CarDriver:
    """See the module docstring. ``timeout_s``: stale-command timeout (s)."""

    def __init__(self, cal: CarCalibration, board: PCA9685, timeout_s: float = 0.25) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.cal = cal
        self.board = board
        self.timeout_s = float(timeout_s)
        self.counts: Counter[str] = Counter()
        self.armed_at: float | None = None
        self.last_cmd: float | None = None
        self.estop = False
        self.stopped = "not started"  # why the car is at neutral, "" while driving
        self.last: Pulses | None = None
        self.esc_reversing = False  # the ESC drove in reverse last (no brake needed)
        self._phase: tuple[str, float] | None = None  # ("brake"|"gap", since) entering reverse
        self._target = CarCommand()

    @property
    def neutral(self) -> Pulses:
        return Pulses(self.cal.steering.center, self.cal.throttle.stopped)

    # --- the board ------------------------------------------------------------------------

    def _write(self, pulses: Pulses) -> None:
        self.board.set_ticks(self.cal.steering.channel, pulses.steering)
        self.board.set_ticks(self.cal.throttle.channel, pulses.throttle)
        self.last = pulses

    def _neutral(self, why: str) -> None:
        self._phase = None
        self.stopped = why
        self._write(self.neutral)

    def start(self, now: float) -> None:
        """Set the board's frequency and write neutral; arming runs until ``now + arm_s``."""
        self.board.configure(self.cal.board.frequency_hz)
        self._neutral("arming")
        self.armed_at = now + self.cal.esc.arm_s

    # --- inputs ---------------------------------------------------------------------------

    def command(self, cmd: CarCommand, now: float) -> bool:
        """Apply one command; False when it was refused or held (and counted)."""
        if self.armed_at is None:
            raise RuntimeError("CarDriver.start() first")
        if not cmd.is_finite():
            self.counts["nonfinite"] += 1
            self._neutral("non-finite command")
            return False
        if abs(cmd.steering) > 1 + RANGE_EPS or abs(cmd.throttle) > 1 + RANGE_EPS:
            self.counts["out_of_range"] += 1
            self._neutral("command out of [-1, 1]")
            return False
        if self.estop:
            self.counts["estop"] += 1
            return False
        if now < self.armed_at:
            self.counts["arming"] += 1
            return False
        self.last_cmd = now
        self.counts["applied"] += 1
        self._target = self._limited(cmd)
        self.stopped = ""
        self._drive(now)
        return True

    def _limited(self, cmd: CarCommand) -> CarCommand:
        """Rounding past +-1 clamped silently; the limits clamp and count (``clamped``)."""
        lim = self.cal.limits
        s0 = min(max(cmd.steering, -1.0), 1.0)
        t0 = min(max(cmd.throttle, -1.0), 1.0)
        s = min(max(s0, -lim.max_steering), lim.max_steering)
        t = min(max(t0, -lim.max_reverse), lim.max_throttle)
        if (s, t) != (s0, t0):
            self.counts["clamped"] += 1
        return CarCommand(s, t)

    def _drive(self, now: float) -> None:
        """Write the target, through the brake-then-reverse sequence when it applies."""
        cmd = self._target
        steer = steering_ticks(self.cal, cmd.steering)
        if cmd.throttle < 0 and not self.esc_reversing:
            if self.cal.esc.reverse == "direct":
                self.esc_reversing = True
            else:
                if self._phase is None:
                    self._phase = ("brake", now)
                    self.counts["reverse_sequences"] += 1
                kind, since = self._phase
                if kind == "brake" and now - since >= self.cal.esc.brake_s:
                    self._phase = kind, since = ("gap", now)
                if kind == "gap" and now - since >= self.cal.esc.neutral_s:
                    self._phase = None
                    self.esc_reversing = True
                elif kind == "gap":
                    self._write(Pulses(steer, self.cal.throttle.stopped))
                    return
                else:  # brake: the reverse pulse, which a forward-rolling ESC takes as brake
                    self._write(Pulses(steer, throttle_ticks(self.cal, cmd.throttle)))
                    return
        if cmd.throttle > 0:
            self.esc_reversing = False
        self._phase = None
        self._write(Pulses(steer, throttle_ticks(self.cal, cmd.throttle)))

    def set_estop(self, held: bool, now: float) -> None:
        """Hold (True) or release (False) the E-stop; held writes neutral at once. A release
        drives again only with the next command."""
        if held and not self.estop:
            self.counts["estops"] += 1
        self.estop = bool(held)
        if held:
            self.last_cmd = None
            self._neutral("E-stop")

    def tick(self, now: float) -> None:
        """The periodic check (call it every few ms): stale input, the reverse sequence."""
        if self.armed_at is None or self.stopped:
            return
        if self.last_cmd is not None and now - self.last_cmd > self.timeout_s:
            self.counts["stale_stops"] += 1
            self.last_cmd = None
            self._neutral(f"no command for {self.timeout_s:g} s")
            return
        if self._phase is not None:
            self._drive(now)

    def stop(self, why: str = "stopped") -> None:
        """Neutral now (shutdown, a signal, a crash)."""
        self.last_cmd = None
        self._neutral(why)

    def close(self) -> None:
        """Neutral, then release the bus."""
        try:
            self.stop("closed")
        finally:
            self.board.close()

    def state(self) -> dict[str, object]:
        """For diagnostics: why stopped ("" when driving), last pulses, counts."""
        last = self.last
        return {
            "stopped": self.stopped,
            "estop": self.estop,
            "steering_ticks": None if last is None else last.steering,
            "throttle_ticks": None if last is None else last.throttle,
            **{f"count.{k}": v for k, v in sorted(self.counts.items())},
        }
