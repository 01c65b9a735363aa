"""The calibration files of the motor drivers: what ``edgedrive calibrate`` writes.

Pulse widths are PCA9685 ticks (0-4095 of the PWM period at ``board.frequency_hz``), as
DonkeyCar's configs give them; the files show each one in microseconds beside it (at the
chip's nominal 25 MHz oscillator; real boards run a few % off, which calibrating in ticks
absorbs as long as the frequency stays the one calibrated at). Two kinds (``kind:``):

* ``car``: a steering servo and an ESC (DonkeyCar's defaults: 60 Hz, throttle on channel 0,
  steering on 1, left 460 / right 290, forward 500 / stopped 370 / reverse 220 ticks);
* ``diff``: two DC motors on TB6612 H-bridges wired as the Adafruit Motor HAT wires them (the
  JetBot's board: address 0x60, 1600 Hz; motor N has a PWM channel and two direction
  channels, :data:`MOTOR_CHANNELS`).

Every field is validated (unknown keys, wrong types and out-of-range values are errors
naming the file and the field).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field, field_validator, model_validator

from edgedrive.config import ConfigError, StrictModel, load_yaml, validate
from edgedrive.hardware.motors.pca9685 import prescale_for, ticks_to_us

#: Adafruit Motor HAT / JetBot: motor number -> (PWM, IN1, IN2) channels of the PCA9685.
MOTOR_CHANNELS: dict[int, tuple[int, int, int]] = {
    1: (8, 10, 9),
    2: (13, 11, 12),
    3: (2, 4, 3),
    4: (7, 5, 6),
}

Ticks = int  # 0-4095 of one PWM period


def _tick_field(default: int) -> Any:
    return Field(default, ge=0, le=4095)


class Board(StrictModel):
    """Where the PCA9685 is: I2C bus (N for /dev/i2c-N, or ``sim:PATH`` for the simulated
    board), 7-bit address, PWM frequency (Hz)."""

    bus: int | str = 1
    address: int = Field(0x40, ge=0x03, le=0x77)
    frequency_hz: float = Field(60.0, gt=0.0, le=2000.0)  # and a PRE_SCALE of 3-255

    @field_validator("bus")
    @classmethod
    def _bus(cls, v: int | str) -> int | str:
        if isinstance(v, int) and v < 0:
            raise ValueError("an I2C bus number is >= 0")
        if isinstance(v, str) and not (v.startswith("sim:") and len(v) > 4):
            raise ValueError("a bus number (1 for /dev/i2c-1) or sim:PATH (a simulated board)")
        return v

    @field_validator("frequency_hz")
    @classmethod
    def _prescale(cls, v: float) -> float:
        prescale_for(v)  # its ValueError names the range
        return v


class DiffBoard(Board):
    """The JetBot motor HAT's defaults: address 0x60, 1600 Hz (what the TB6612 inputs get)."""

    address: int = Field(0x60, ge=0x03, le=0x77)
    frequency_hz: float = Field(1600.0, gt=0.0, le=2000.0)  # and a PRE_SCALE of 3-255


class Steering(StrictModel):
    """The steering servo: channel, and pulses (ticks) at full left, centre and full right."""

    channel: int = Field(1, ge=0, le=15)
    left: Ticks = _tick_field(460)
    center: Ticks = _tick_field(375)
    right: Ticks = _tick_field(290)

    @model_validator(mode="after")
    def _order(self) -> Steering:
        if not min(self.left, self.right) < self.center < max(self.left, self.right):
            raise ValueError(
                f"steering.center ({self.center}) must lie strictly between steering.left "
                f"({self.left}) and steering.right ({self.right})"
            )
        return self


class Throttle(StrictModel):
    """The ESC: channel, and pulses (ticks) at full forward, stopped (neutral), full reverse."""

    channel: int = Field(0, ge=0, le=15)
    forward: Ticks = _tick_field(500)
    stopped: Ticks = _tick_field(370)
    reverse: Ticks = _tick_field(220)

    @model_validator(mode="after")
    def _order(self) -> Throttle:
        if not min(self.forward, self.reverse) < self.stopped < max(self.forward, self.reverse):
            raise ValueError(
                f"throttle.stopped ({self.stopped}) must lie strictly between throttle.forward "
                f"({self.forward}) and throttle.reverse ({self.reverse})"
            )
        return self


class Esc(StrictModel):
    """ESC behaviour: neutral for ``arm_s`` at start (arming); how reverse is entered:
    ``brake_then_reverse`` (most car ESCs: the first reverse pulse after forward only brakes,
    so reverse is ``brake_s`` of reverse pulse, ``neutral_s`` of neutral, then reverse, as
    DonkeyCar's joystick does it) or ``direct`` (crawler ESCs that reverse at once)."""

    arm_s: float = Field(1.0, ge=0.0, le=10.0)
    reverse: Literal["brake_then_reverse", "direct"] = "brake_then_reverse"
    brake_s: float = Field(0.1, ge=0.0, le=2.0)
    neutral_s: float = Field(0.1, ge=0.0, le=2.0)


class CarLimits(StrictModel):
    """Command limits in the normalised units [0, 1]: commands beyond are clamped."""

    max_throttle: float = Field(1.0, ge=0.0, le=1.0)
    max_reverse: float = Field(1.0, ge=0.0, le=1.0)
    max_steering: float = Field(1.0, ge=0.0, le=1.0)


class CarCalibration(StrictModel):
    """A Donkey-class car: PCA9685, steering servo, ESC."""

    kind: Literal["car"]
    board: Board = Board()
    steering: Steering = Steering()
    throttle: Throttle = Throttle()
    esc: Esc = Esc()
    limits: CarLimits = CarLimits()

    @model_validator(mode="after")
    def _channels(self) -> CarCalibration:
        if self.steering.channel == self.throttle.channel:
            raise ValueError(
                f"steering.channel and throttle.channel are both {self.steering.channel}"
            )
        return self


class Motor(StrictModel):
    """One wheel: the HAT's motor number (1-4), ``invert`` when it is wired backwards, and
    ``trim``, a duty multiplier that evens out two motors (1.0: none)."""

    motor: int = Field(ge=1, le=4)
    invert: bool = False
    trim: float = Field(1.0, ge=0.5, le=1.5)

    @property
    def channels(self) -> tuple[int, int, int]:
        """(PWM, IN1, IN2) channels."""
        return MOTOR_CHANNELS[self.motor]


class DiffLimits(StrictModel):
    """The largest duty (0-1] either motor gets; larger wheel commands are scaled down
    together, keeping the turn's curvature."""

    max_duty: float = Field(1.0, gt=0.0, le=1.0)


class DiffCalibration(StrictModel):
    """A JetBot-class differential drive: wheel base (m) and the wheel speed (m/s) at duty 1."""

    kind: Literal["diff"]
    board: DiffBoard = DiffBoard()
    left: Motor = Motor(motor=1)
    right: Motor = Motor(motor=2)
    wheel_base_m: float = Field(0.12, gt=0.0, le=2.0)
    max_wheel_speed_mps: float = Field(0.5, gt=0.0, le=10.0)
    limits: DiffLimits = DiffLimits()

    @model_validator(mode="after")
    def _motors(self) -> DiffCalibration:
        if self.left.motor == self.right.motor:
            raise ValueError(f"left.motor and right.motor are both {self.left.motor}")
        return self


Calibration = CarCalibration | DiffCalibration
KINDS: dict[str, type[StrictModel]] = {"car": CarCalibration, "diff": DiffCalibration}


def from_data(data: Any, source: str) -> Calibration:
    """A calibration from plain data; ``kind`` picks the model."""
    kind = data.get("kind") if isinstance(data, dict) else None
    if kind not in KINDS:
        raise ConfigError(
            f"{source}: kind: expected one of {', '.join(KINDS)} (got {kind!r}); "
            "`edgedrive calibrate car|diff --out FILE` writes one"
        )
    return validate(KINDS[kind], data, source)  # type: ignore[return-value]


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration file."""
    return from_data(load_yaml(path), str(path))


def default_calibration(kind: str) -> Calibration:
    if kind not in KINDS:
        raise ConfigError(f"calibration kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return KINDS[kind](kind=kind)  # type: ignore[return-value]


def with_values(cal: Calibration, sets: list[str], source: str = "--set") -> Calibration:
    """``cal`` with ``FIELD=VALUE`` settings (``steering.left=460``, ``board.address=0x40``;
    values read as YAML), validated again: an unknown field or bad value names it."""
    data = cal.model_dump()
    for item in sets:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{source} {item!r}: expected FIELD=VALUE, e.g. steering.left=460")
        *parents, leaf = key.strip().split(".")
        node = data
        for part in parents:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"{source} {item!r}: {key.strip()}: no such field")
            node = node[part]
        if leaf not in node or isinstance(node[leaf], dict):
            raise ConfigError(f"{source} {item!r}: {key.strip()}: no such field")
        try:
            node[leaf] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f"{source} {item!r}: the value is not a number or word") from None
    return from_data(data, source)


def _scalar(key: str, value: Any) -> str:
    if key == "address":
        return f"{value:#04x}"
    return yaml.safe_dump(value, default_flow_style=True).removesuffix("\n...\n").strip()


PULSE_FIELDS = {
    "steering": ("left", "center", "right"),
    "throttle": ("forward", "stopped", "reverse"),
}


def dump_calibration(cal: Calibration) -> str:
    """The file's text: each pulse with its width in microseconds as a comment."""
    freq = cal.board.frequency_hz
    head = [
        f"# edgedrive {cal.kind} calibration (`edgedrive calibrate {cal.kind}`; docs/hardware.md).",
        "# Pulses are PCA9685 ticks of the 4096-tick PWM period at board.frequency_hz; the us",
        "# beside them assume the chip's nominal 25 MHz oscillator.",
    ]
    lines = [*head, f"kind: {cal.kind}"]
    for section, value in cal.model_dump().items():
        if section == "kind":
            continue
        if not isinstance(value, dict):
            lines.append(f"{section}: {_scalar(section, value)}")
            continue
        lines.append(f"{section}:")
        for key, v in value.items():
            line = f"  {key}: {_scalar(key, v)}"
            if key in PULSE_FIELDS.get(section, ()):
                line = f"{line:<18s}# {ticks_to_us(v, freq):6.0f} us"
            lines.append(line)
    return "\n".join(lines) + "\n"


def save_calibration(cal: Calibration, path: str | Path) -> None:
    """Write ``cal`` to ``path`` (atomically: a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(dump_calibration(cal))
    tmp.replace(path)


def describe_pulses(cal: CarCalibration) -> list[str]:
    """One line per pulse field: ticks and microseconds."""
    freq = cal.board.frequency_hz
    out = []
    for section, keys in PULSE_FIELDS.items():
        part = getattr(cal, section)
        for key in keys:
            ticks = getattr(part, key)
            out.append(
                f"{section}.{key:8s} {ticks:5d} ticks {ticks_to_us(ticks, freq):7.0f} us "
                f"(channel {part.channel})"
            )
    return out
