"""A gamepad: Linux input events mapped onto one canonical layout, then onto a TeleopInput.

**The canonical layout** is SDL's GameController order, the one ROS 2's
``joy/game_controller_node`` publishes, whatever the pad: buttons :data:`BUTTONS` (a/cross,
b/circle, x/square, y/triangle, back, guide, start, leftstick, rightstick, leftshoulder,
rightshoulder, dpup, dpdown, dpleft, dpright, misc1, paddle1-4, touchpad) and axes
:data:`AXES` (leftx, lefty, rightx, righty, lefttrigger, righttrigger). Values follow the ROS
convention: a stick pushed left or up is +1, centred 0; a trigger is 0 released and 1 fully
pressed (game_controller_node gives triggers 0 to -1; here a pressed trigger is positive). A
button is 0 or 1; the d-pad hat (ABS_HAT0X/Y) becomes the four dpad buttons.

**A mapping** (:class:`GamepadMapping`, a YAML file) says which kernel code is which canonical
axis or button, and how the canonical layout drives: the steering and throttle axes, deadzone,
max throttle, inversion, the deadman and E-stop buttons and the buttons' actions. Presets
(``presets/*.yaml``): ``ps3`` (the Donkey write-up's mapping), ``ps4``, ``xbox``, ``f710``. A
custom file may start from a preset (``base: ps4``) and replace any field; every field is
checked, and an unknown one is an error naming it.

**The reading** (:meth:`Gamepad.reading`): steering and throttle in [-1, 1] after the deadzone
(rescaled so that motion starts from 0 at its edge), inversion and ``max_throttle``;
``enabled`` is False while the deadman (if any) is released and once the device is gone;
actions are the button presses since the last reading, in order. The mux decides the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from edgedrive.config import ConfigError, StrictModel, load_yaml, validate
from edgedrive.control.teleop_input import TeleopAction, TeleopInput
from edgedrive.profile_source import local_file
from edgedrive.teleop.events import (
    CODE_NAMES,
    CODES,
    EV_ABS,
    EV_KEY,
    EV_SYN,
    SYN_DROPPED,
    AbsRange,
    DeviceGone,
    EventSource,
    InputEvent,
)

BUTTONS: tuple[str, ...] = (
    "a",
    "b",
    "x",
    "y",
    "back",
    "guide",
    "start",
    "leftstick",
    "rightstick",
    "leftshoulder",
    "rightshoulder",
    "dpup",
    "dpdown",
    "dpleft",
    "dpright",
    "misc1",
    "paddle1",
    "paddle2",
    "paddle3",
    "paddle4",
    "touchpad",
)
AXES: tuple[str, ...] = ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")
TRIGGERS = frozenset({"lefttrigger", "righttrigger"})
PRESETS: tuple[str, ...] = ("ps3", "ps4", "xbox", "f710")
TRIGGER_PRESSED = 0.5  # a trigger used as a button is pressed beyond this

Button = Literal[BUTTONS]  # type: ignore[valid-type]
Axis = Literal[AXES]  # type: ignore[valid-type]
# A control that acts as a button: a canonical button, or a trigger pressed past halfway.
Control = Literal[BUTTONS + ("lefttrigger", "righttrigger")]  # type: ignore[valid-type]
HAT_X, HAT_Y = CODES["ABS_HAT0X"], CODES["ABS_HAT0Y"]


def _code(key: object, kind: str) -> int:
    """A kernel code from a YAML key: an integer or a name of :data:`CODES`."""
    if isinstance(key, int) and not isinstance(key, bool):
        return key
    if isinstance(key, str):
        if key.strip().isdigit():
            return int(key)
        if key in CODES and key.startswith(kind):
            return CODES[key]
    names = ", ".join(n for n in CODES if n.startswith(kind))
    raise ValueError(f"{key!r} is not a {kind} code: give an integer or one of {names}")


class GamepadMapping(StrictModel):
    """A pad's kernel codes onto the canonical layout, and how it drives (module docstring).

    axes: kernel ABS code (name or number) -> canonical axis. buttons: kernel KEY code ->
    canonical button. hat: ABS_HAT0X/Y are the d-pad. ignore: codes this pad sends that are
    deliberately unused (others not mapped are counted as unmapped). invert_axes: canonical
    axes whose sign is flipped (a pad that reports one backwards). deadzone: fraction of
    travel. max_throttle: scales the throttle, in [0, 1].
    """

    name: str = "custom"
    description: str = ""
    device_names: list[str] = Field(default_factory=list)
    axes: dict[int, Axis] = Field(default_factory=dict)
    buttons: dict[int, Button] = Field(default_factory=dict)
    hat: bool = True
    ignore: list[int] = Field(default_factory=list)
    invert_axes: list[Axis] = Field(default_factory=list)
    steering: Axis = "leftx"
    throttle: Axis = "righty"
    invert_steering: bool = False
    invert_throttle: bool = False
    deadzone: float = Field(0.1, ge=0.0, lt=0.9)
    max_throttle: float = Field(1.0, ge=0.0, le=1.0)
    deadman: Control | None = None
    brake: Control | None = None
    estop: Control | None = "b"
    estop_release: Control | None = "start"
    actions: dict[Control, TeleopAction] = Field(default_factory=dict)

    @field_validator("axes", mode="before")
    @classmethod
    def _axis_codes(cls, v: object) -> object:
        return {_code(k, "ABS"): a for k, a in v.items()} if isinstance(v, dict) else v

    @field_validator("buttons", mode="before")
    @classmethod
    def _button_codes(cls, v: object) -> object:
        return {_code(k, "BTN"): b for k, b in v.items()} if isinstance(v, dict) else v

    @field_validator("ignore", mode="before")
    @classmethod
    def _ignore_codes(cls, v: object) -> object:
        if not isinstance(v, list):
            return v
        return [_code(k, "ABS" if str(k).startswith("ABS") else "BTN") for k in v]

    @model_validator(mode="after")
    def _consistent(self) -> GamepadMapping:
        if self.hat and ({HAT_X, HAT_Y} & set(self.axes)):
            raise ValueError("ABS_HAT0X/ABS_HAT0Y are the d-pad while hat is true: not axes too")
        used = [c for c in (self.deadman, self.brake, self.estop, self.estop_release) if c]
        used += list(self.actions)
        dup = sorted({c for c in used if used.count(c) > 1})
        if dup:
            raise ValueError(
                f"{', '.join(dup)}: bound to more than one of deadman, brake, "
                "estop, estop_release, actions"
            )
        return self


def preset_path(name: str) -> Path:
    return Path(str(resources.files("edgedrive.teleop") / "presets" / f"{name}.yaml"))


def load_mapping(preset: str | None = None, path: str | Path | None = None) -> GamepadMapping:
    """A preset by name, a mapping file, or a file on top of a preset (its ``base:`` key or
    ``preset``): the file's fields replace the preset's. ConfigError names what is wrong."""
    if preset is not None and preset not in PRESETS and preset != "custom":
        raise ConfigError(f"unknown gamepad preset {preset!r}: one of {', '.join(PRESETS)}, custom")
    if preset == "custom" and path is None:
        raise ConfigError("preset custom needs a mapping file (--mapping FILE)")
    data: dict = {}
    source = f"preset {preset}"
    if path is not None:
        given = load_yaml(local_file(path))
        if not isinstance(given, dict):
            raise ConfigError(f"{path}: expected a mapping of GamepadMapping fields")
        base = given.pop("base", None)
        if base is not None and base not in PRESETS:
            raise ConfigError(
                f"{path}: base: unknown preset {base!r} (one of {', '.join(PRESETS)})"
            )
        base = base or (preset if preset in PRESETS else None)
        if base:
            data = dict(load_yaml(preset_path(base)))
        data.update(given)
        source = str(path)
    elif preset in PRESETS:
        data = load_yaml(preset_path(preset))
    return validate(GamepadMapping, data, source=source)


def apply_deadzone(v: float, deadzone: float) -> float:
    """0 within ``deadzone`` of centre; beyond it rescaled so that the output starts at 0 and
    still reaches ±1 (a scaled radial deadzone per axis)."""
    if not math.isfinite(v):
        return v
    a = abs(v)
    if a <= deadzone:
        return 0.0
    return math.copysign(min(1.0, (a - deadzone) / (1.0 - deadzone)), v)


@dataclass
class Gamepad:
    """The state of one pad under ``mapping``: feed it events, ask it for readings.

    ``absinfo``: the device's raw axis ranges (from the event source). Counters: ``unmapped``
    (kernel code name -> events of codes the mapping does not know), ``dropped`` (SYN_DROPPED:
    the kernel's buffer overflowed and events were lost).
    """

    mapping: GamepadMapping
    absinfo: dict[int, AbsRange]
    axes: dict[str, float] = field(default_factory=lambda: dict.fromkeys(AXES, 0.0))
    buttons: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BUTTONS, 0))
    connected: bool = True
    unmapped: dict[str, int] = field(default_factory=dict)
    dropped: int = 0
    events: int = 0
    _pending: list[TeleopAction] = field(default_factory=list)

    def _normalise(self, code: int, value: int, axis: str) -> float:
        r = self.absinfo.get(code)
        if r is None:  # no range known: the common signed 16-bit stick
            r = AbsRange(-32768, 32767)
        u = (value - r.minimum) / (r.maximum - r.minimum)
        u = min(1.0, max(0.0, u))
        # Linux: x grows to the right, y downwards; the canonical axes are + left and up.
        v = u if axis in TRIGGERS else -(2.0 * u - 1.0)
        return -v if axis in self.mapping.invert_axes else v

    def _pressed(self, control: str | None) -> bool:
        if control is None:
            return False
        if control in TRIGGERS:
            return self.axes[control] > TRIGGER_PRESSED
        return bool(self.buttons[control])

    def _controls_down(self) -> set[str]:
        down = {b for b, v in self.buttons.items() if v}
        return down | {t for t in TRIGGERS if self.axes[t] > TRIGGER_PRESSED}

    def feed(self, ev: InputEvent) -> None:
        """One kernel event."""
        self.events += 1
        before = self._controls_down()
        m = self.mapping
        if ev.type == EV_ABS and m.hat and ev.code in (HAT_X, HAT_Y):
            lo, hi = ("dpleft", "dpright") if ev.code == HAT_X else ("dpup", "dpdown")
            self.buttons[lo] = int(ev.value < 0)
            self.buttons[hi] = int(ev.value > 0)
        elif ev.type == EV_ABS and ev.code in m.axes:
            axis = m.axes[ev.code]
            self.axes[axis] = self._normalise(ev.code, ev.value, axis)
        elif ev.type == EV_KEY and ev.code in m.buttons:
            if ev.value != 2:  # 2 is the kernel's autorepeat: no new press
                self.buttons[m.buttons[ev.code]] = int(ev.value != 0)
        elif ev.type == EV_SYN:
            if ev.code == SYN_DROPPED:
                self.dropped += 1
            return
        elif ev.type in (EV_ABS, EV_KEY) and ev.code not in m.ignore:
            name = CODE_NAMES.get(
                (ev.type, ev.code), f"{'ABS' if ev.type == EV_ABS else 'KEY'} {ev.code}"
            )
            self.unmapped[name] = self.unmapped.get(name, 0) + 1
            return
        else:
            return
        for control in sorted(self._controls_down() - before):
            self._pending.extend(self._actions_of(control))

    def _actions_of(self, control: str) -> list[TeleopAction]:
        m = self.mapping
        if control == m.estop:
            return [TeleopAction.ESTOP]
        if control == m.estop_release:
            return [TeleopAction.ESTOP_RELEASE]
        action = m.actions.get(control)
        return [action] if action is not None else []

    def disconnect(self) -> None:
        """The device went away: every later reading is disabled (the mux then stops)."""
        self.connected = False
        self.axes = dict.fromkeys(AXES, 0.0)
        self.buttons = dict.fromkeys(BUTTONS, 0)

    def reading(self, now: float, source: str = "gamepad") -> TeleopInput:
        """The device reading at ``now`` (s); takes the pending actions."""
        m = self.mapping
        steering = apply_deadzone(self.axes[m.steering], m.deadzone)
        throttle = apply_deadzone(self.axes[m.throttle], m.deadzone)
        if m.invert_steering:
            steering = -steering
        if m.invert_throttle:
            throttle = -throttle
        enabled = self.connected and (m.deadman is None or self._pressed(m.deadman))
        actions, self._pending = tuple(self._pending), []
        return TeleopInput(
            steering=steering,
            throttle=throttle * m.max_throttle,
            stamp=now,
            brake=self._pressed(m.brake),
            enabled=enabled,
            actions=actions,
            source=source,
        )

    def joy(self) -> tuple[list[float], list[int]]:
        """(axes, buttons) in the canonical order, as a sensor_msgs/Joy carries them."""
        return [self.axes[a] for a in AXES], [self.buttons[b] for b in BUTTONS]

    def show(self) -> str:
        """One line of the mapped state: non-zero axes, buttons held, unmapped codes seen."""
        axes = " ".join(f"{a}={v:+.2f}" for a, v in self.axes.items())
        held = " ".join(b for b, v in self.buttons.items() if v) or "-"
        line = f"{axes}  buttons: {held}"
        if self.unmapped:
            line += "  unmapped: " + ", ".join(
                f"{k} x{n}" for k, n in sorted(self.unmapped.items())
            )
        return line


class GamepadReader:
    """An event source and a :class:`Gamepad`: :meth:`poll` once per tick.

    A source that disconnects (:class:`~edgedrive.teleop.events.DeviceGone`) leaves the pad
    disconnected: every later reading is disabled, so the mux stops. ``record``: a list that
    receives every event read (to save as a recording).
    """

    def __init__(
        self,
        source: EventSource,
        mapping: GamepadMapping,
        record: list[InputEvent] | None = None,
    ) -> None:
        self.source = source
        self.pad = Gamepad(mapping, dict(source.absinfo))
        self.record = record
        self.ended = False  # a recording ran out (not a disconnect)
        self.gone: str | None = None  # why the device is gone

    def poll(self, timeout_s: float, now: float | None = None) -> TeleopInput:
        """Read for up to ``timeout_s`` (s), apply the events, and return the reading stamped
        ``now`` (default: the source's clock)."""
        if self.gone is None and not self.ended:
            try:
                events = self.source.read(timeout_s)
            except DeviceGone as err:
                self.gone = str(err)
                self.pad.disconnect()
                events = []
            if events is None:
                self.ended = True
                events = []
            for ev in events:
                self.pad.feed(ev)
            if self.record is not None:
                self.record.extend(events)
        stamp = self.source.now() if now is None else now
        return self.pad.reading(stamp, source=f"gamepad:{self.pad.mapping.name}")
