"""What a human driver's input device hands to the teleop mux, whatever the device.

Every device (browser page, terminal keyboard, gamepad, the simulated human) turns its own
events into one :class:`TeleopInput` per event or per tick. Axes are normalised and in the
robot's convention: ``steering`` in [-1, 1], > 0 turns left (REP 103, counter-clockwise);
``throttle`` in [-1, 1], > 0 drives forward. ``stamp`` is the time in s on the caller's clock
(the simulator's or the node's) at which the device produced it, so a mux can tell a live
device from a stale one. Robot-side: no ROS, no simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

from edgedrive.compat import StrEnum


class DriveMode(StrEnum):
    """Who drives (DonkeyCar's modes): the human, the pilot steering with human throttle, or
    the pilot alone."""

    USER = "user"
    LOCAL_ANGLE = "local_angle"
    LOCAL = "local"


class TeleopAction(StrEnum):
    """Discrete requests from a device's buttons (the Donkey car's PS3 buttons and the page's)."""

    RECORD_START = "record_start"
    RECORD_STOP = "record_stop"
    RECORD_TOGGLE = "record_toggle"
    NEW_SESSION = "new_session"
    ESTOP = "estop"  # latched stop until released by ESTOP_RELEASE
    ESTOP_RELEASE = "estop_release"
    MODE_USER = "mode_user"
    MODE_LOCAL_ANGLE = "mode_local_angle"
    MODE_LOCAL = "mode_local"


@dataclass(frozen=True, slots=True)
class TeleopInput:
    """One reading of a human input device.

    steering, throttle: normalised, in [-1, 1] (see the module docstring). stamp: s.
    brake: a held brake (space bar, a trigger) asks for zero throttle now. enabled: the deadman
    state; False (the deadman released, the device gone) means stop. actions: the button
    requests of this reading, in the order they happened. source: the device's name, for logs.
    """

    steering: float
    throttle: float
    stamp: float
    brake: bool = False
    enabled: bool = True
    actions: tuple[TeleopAction, ...] = ()
    source: str = ""

    def is_finite(self) -> bool:
        """Both axes are finite numbers (a NaN axis must mean stop, never a command)."""
        return all(v == v and abs(v) != float("inf") for v in (self.steering, self.throttle))
