"""The teleop mux: one human input device and an optional pilot in, the motors' command out.

DonkeyCar's three modes decide who drives (:class:`~edgedrive.control.teleop_input.DriveMode`):
``user`` (the human), ``local_angle`` (the pilot steers, the human sets the throttle) and
``local`` (the pilot alone, its throttle scaled by ``ai_throttle_mult``). Whatever the mode, the
human's device is the safety link: a stale reading (no heartbeat), a released deadman, a held
brake, a latched E-stop, a non-finite axis, or a missing or non-finite pilot in a pilot mode all
give the zero command, and :attr:`TeleopMux.reason` says which rule stopped it. Never the last
command repeated. Robot-side: no ROS, no torch, no simulator.

Two ways to E-stop: a device's ESTOP / ESTOP_RELEASE actions (a latch), and explicit stop
inputs (:meth:`TeleopMux.hold_estop`: an E-stop topic, another device), each held or released
by its own source. The mux stops while the latch or any source holds, so one device's release
never lifts another's stop (as a series E-stop chain). :func:`device_stop_held` is what a device
in front of a pilot reports on such an input, and :func:`silent_on_stop` whether it should send
nothing at all while stopped.

Commands are :class:`~edgedrive.types.CarCommand` (steering and throttle in [-1, 1], steering
> 0 turns left); times are s on the caller's clock, the same clock as the inputs' stamps.
"""

from __future__ import annotations

import math

from edgedrive.compat import StrEnum
from edgedrive.control.teleop_input import DriveMode, TeleopAction, TeleopInput
from edgedrive.types import CarCommand

STOP = CarCommand(0.0, 0.0)

#: Actions the mux cannot carry out itself: :meth:`TeleopMux.human` hands them back.
CALLER_ACTIONS = frozenset(
    {
        TeleopAction.RECORD_START,
        TeleopAction.RECORD_STOP,
        TeleopAction.RECORD_TOGGLE,
        TeleopAction.NEW_SESSION,
    }
)

_MODE_ACTIONS = {
    TeleopAction.MODE_USER: DriveMode.USER,
    TeleopAction.MODE_LOCAL_ANGLE: DriveMode.LOCAL_ANGLE,
    TeleopAction.MODE_LOCAL: DriveMode.LOCAL,
}


class StopReason(StrEnum):
    """Why the mux gave the zero command (the empty string: it did not)."""

    NONE = ""
    NO_INPUT = "no_input"  # no human reading yet
    STALE_INPUT = "stale_input"  # the heartbeat stopped: older than heartbeat_timeout_s
    DEADMAN = "deadman"  # the deadman is released or the device is gone
    BRAKE = "brake"
    ESTOP = "estop"  # latched until ESTOP_RELEASE
    NONFINITE_INPUT = "nonfinite_input"
    NO_PILOT = "no_pilot"  # a pilot mode without a pilot output this step
    NONFINITE_PILOT = "nonfinite_pilot"


def _clamp(v: float, limit: float) -> float:
    return max(-limit, min(limit, v))


class TeleopMux:
    """Chooses the motors' command from the latest human reading and the pilot's output.

    mode: who drives. max_throttle: the largest |throttle| in [0, 1] sent in any mode (the
    page's slider sets it). ai_throttle_mult: scales the pilot's throttle in ``local`` mode.
    heartbeat_timeout_s: a human reading older than this (s) stops the robot.
    """

    def __init__(
        self,
        mode: DriveMode = DriveMode.USER,
        max_throttle: float = 1.0,
        ai_throttle_mult: float = 1.0,
        heartbeat_timeout_s: float = 0.5,
    ) -> None:
        if not heartbeat_timeout_s > 0:
            raise ValueError(f"heartbeat_timeout_s must be > 0 s (got {heartbeat_timeout_s})")
        if not math.isfinite(ai_throttle_mult) or ai_throttle_mult < 0:
            raise ValueError(f"ai_throttle_mult must be a number >= 0 (got {ai_throttle_mult})")
        self.mode = DriveMode(mode)
        self.max_throttle = max_throttle
        self.ai_throttle_mult = ai_throttle_mult
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self._estop_latched = False
        #: Each explicit stop input's state, by source name (see :meth:`hold_estop`).
        self.estop_holds: dict[str, bool] = {}
        #: How many times an E-stop (a latch or a source's hold) went on since start.
        self.estops = 0
        self.last_input: TeleopInput | None = None
        self.command = STOP
        self.reason = StopReason.NO_INPUT

    @property
    def max_throttle(self) -> float:
        return self._max_throttle

    @max_throttle.setter
    def max_throttle(self, value: float) -> None:
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"max_throttle must be in [0, 1] (got {value})")
        self._max_throttle = float(value)

    def set_mode(self, mode: DriveMode | str) -> None:
        self.mode = DriveMode(mode)

    @property
    def estopped(self) -> bool:
        """Stopped by an E-stop: the device latch, or any source's hold."""
        return self._estop_latched or any(self.estop_holds.values())

    @estopped.setter
    def estopped(self, value: bool) -> None:
        """Sets the device latch (ESTOP / ESTOP_RELEASE); the sources' holds stay."""
        if value and not self._estop_latched:
            self.estops += 1
        self._estop_latched = bool(value)

    def hold_estop(self, source: str, held: bool) -> bool:
        """An explicit stop input: ``held`` True stops the robot in every mode until the same
        ``source`` releases it (False); the latch and other sources' holds are kept.

        Returns True when the mux is stopped by an E-stop after this call: the caller then
        sends the zero command at once rather than on its next step.
        """
        held = bool(held)
        if held and not self.estop_holds.get(source, False):
            self.estops += 1
        self.estop_holds[source] = held
        return self.estopped

    def holders(self) -> list[str]:
        """What holds the E-stop now: ``"latch"`` (a device's button) and the sources holding."""
        held = [s for s, h in self.estop_holds.items() if h]
        return (["latch"] if self._estop_latched else []) + held

    def human(self, inp: TeleopInput) -> tuple[TeleopAction, ...]:
        """Take the device's latest reading and apply its mode and E-stop actions.

        Returns the actions the caller must carry out (recording: start, stop, toggle, new
        session; see :data:`CALLER_ACTIONS`), in the order they happened.
        """
        self.last_input = inp
        handed_back: list[TeleopAction] = []
        for action in inp.actions:
            if action in _MODE_ACTIONS:
                self.mode = _MODE_ACTIONS[action]
            elif action is TeleopAction.ESTOP:
                self.estopped = True
            elif action is TeleopAction.ESTOP_RELEASE:
                self.estopped = False
            elif action in CALLER_ACTIONS:
                handed_back.append(action)
        return tuple(handed_back)

    def step(self, pilot: CarCommand | None, now: float) -> CarCommand:
        """The command for the motors at time ``now`` (s); sets :attr:`reason`."""
        reason, cmd = self._decide(pilot, now)
        self.reason = reason
        self.command = cmd
        return cmd

    def _decide(self, pilot: CarCommand | None, now: float) -> tuple[StopReason, CarCommand]:
        inp = self.last_input
        if self.estopped:
            return StopReason.ESTOP, STOP
        if inp is None:
            return StopReason.NO_INPUT, STOP
        # A NaN stamp or clock makes the age NaN, and NaN > timeout is False: test "fresh".
        age = now - inp.stamp
        if not age <= self.heartbeat_timeout_s:
            return StopReason.STALE_INPUT, STOP
        if not inp.enabled:
            return StopReason.DEADMAN, STOP
        if not inp.is_finite():
            return StopReason.NONFINITE_INPUT, STOP
        if inp.brake:
            return StopReason.BRAKE, STOP
        if self.mode is DriveMode.USER:
            steering, throttle = inp.steering, inp.throttle
        else:
            if pilot is None:
                return StopReason.NO_PILOT, STOP
            if not pilot.is_finite():
                return StopReason.NONFINITE_PILOT, STOP
            steering = pilot.steering
            if self.mode is DriveMode.LOCAL_ANGLE:
                throttle = inp.throttle
            else:
                throttle = pilot.throttle * self.ai_throttle_mult
        steering = _clamp(steering, 1.0)
        throttle = _clamp(throttle, min(1.0, self.max_throttle))
        return StopReason.NONE, CarCommand(steering, throttle)

    def state(self) -> dict[str, object]:
        """The mux's state for the page and logs (JSON-ready)."""
        return {
            "mode": str(self.mode),
            "steering": self.command.steering,
            "throttle": self.command.throttle,
            "stop_reason": str(self.reason),
            "estop": self.estopped,
            "estop_by": self.holders(),
            "estops": self.estops,
            "max_throttle": self.max_throttle,
            "ai_throttle_mult": self.ai_throttle_mult,
        }


def device_stop_held(mux: TeleopMux, any_stop: bool) -> bool:
    """What a device whose own mux is ``mux`` reports on an explicit stop input, after
    :meth:`TeleopMux.step`: its E-stop, or with ``any_stop`` every reason its mux stops
    (deadman released, brake, device gone, a non-finite axis)."""
    return mux.estopped or (any_stop and mux.reason is not StopReason.NONE)


#: How a device sends its stop on its command topic: ``auto`` (:func:`silent_on_stop`),
#: ``zero`` (zero commands) or ``silent`` (nothing).
ON_STOP_CHOICES = ("auto", "zero", "silent")
PILOT_TELEOP = "teleop"  # the pilot node's human input (ros/nodes/pilot.py)


def silent_on_stop(on_stop: str, cmd_topic: str) -> bool:
    """True for nothing on ``cmd_topic`` while the device is stopped. ``auto`` is silent for a
    topic named like a pilot's human input (``/teleop``, ``/car1/teleop``): the pilot takes every
    message there as a live human, so a zero would not stop its own throttle in ``local``."""
    if on_stop not in ON_STOP_CHOICES:
        raise ValueError(f"on_stop must be one of {', '.join(ON_STOP_CHOICES)} (got {on_stop!r})")
    if on_stop == "auto":
        return cmd_topic.rstrip("/").rsplit("/", 1)[-1] == PILOT_TELEOP
    return on_stop == "silent"
