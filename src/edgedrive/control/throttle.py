"""Throttle policies for steering-only pilots (normalised units, [-1, 1], > 0 forward).

Each policy is ``throttle(steering, now, human_throttle) -> float``: ``steering`` the pilot's
normalised steering (> 0 left), ``now`` the time in s (any monotonic clock the caller uses
throughout), ``human_throttle`` the human's current throttle or None when there is none.
A non-finite input gives 0 (stop), never the last value. ROS-free, no torch.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

from edgedrive.errors import UserError


@runtime_checkable
class ThrottlePolicy(Protocol):
    """Anything that picks a throttle for a steering-only pilot."""

    def throttle(self, steering: float, now: float, human_throttle: float | None) -> float: ...


def _check_unit(name: str, value: float, low: float = -1.0) -> float:
    value = float(value)
    if not (math.isfinite(value) and low <= value <= 1.0):
        raise UserError(f"{name}: expected a number in [{low:g}, 1], got {value!r}")
    return value


class ConstantThrottle:
    """The same throttle whatever the steering (as the Donkey car drove); 0 on NaN steering."""

    def __init__(self, value: float) -> None:
        self.value = _check_unit("ConstantThrottle value", value)

    def throttle(self, steering: float, now: float, human_throttle: float | None) -> float:
        return self.value if math.isfinite(steering) else 0.0


class JoystickThrottle:
    """The human's throttle (DonkeyCar's ``local_angle``): 0 until the first human input,
    0 when it is None or older than ``timeout_s`` (s), clipped to [-1, 1] times ``scale``.

    Call :meth:`update` whenever a human throttle arrives (it stamps it with ``now``), or pass
    it as ``human_throttle`` on every call: a non-None ``human_throttle`` counts as fresh.
    """

    def __init__(self, timeout_s: float = 0.5, scale: float = 1.0) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise UserError(f"JoystickThrottle timeout_s: expected > 0 s, got {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self.scale = _check_unit("JoystickThrottle scale", scale, low=0.0)
        self._value: float | None = None
        self._stamp = -math.inf

    def update(self, value: float | None, now: float) -> None:
        """Record the human's throttle at time ``now`` (s); None forgets it."""
        if value is None or not math.isfinite(value):
            self._value, self._stamp = None, -math.inf
        else:
            self._value, self._stamp = float(value), float(now)

    def throttle(self, steering: float, now: float, human_throttle: float | None) -> float:
        if human_throttle is not None:
            self.update(human_throttle, now)
        if self._value is None or not math.isfinite(steering):
            return 0.0
        if not now - self._stamp <= self.timeout_s:  # also catches a NaN now
            return 0.0
        return max(-1.0, min(1.0, self._value)) * self.scale


class CurvatureThrottle:
    """Slower when steering hard: ``max_throttle`` at steering 0, falling linearly with
    |steering| to ``min_throttle`` at full lock (|steering| = 1)."""

    def __init__(self, max_throttle: float, min_throttle: float) -> None:
        self.max_throttle = _check_unit("CurvatureThrottle max", max_throttle)
        self.min_throttle = _check_unit("CurvatureThrottle min", min_throttle)
        if self.min_throttle > self.max_throttle:
            raise UserError(
                f"CurvatureThrottle: min ({min_throttle}) must be <= max ({max_throttle})"
            )

    def throttle(self, steering: float, now: float, human_throttle: float | None) -> float:
        if not math.isfinite(steering):
            return 0.0
        a = min(1.0, abs(float(steering)))
        return self.max_throttle + (self.min_throttle - self.max_throttle) * a


#: Policy names for configs and the CLI.
THROTTLE_POLICIES = ("constant", "joystick", "curvature")


def make_throttle_policy(name: str, **kw: float) -> ThrottlePolicy:
    """A policy by name (:data:`THROTTLE_POLICIES`) with its keyword arguments."""
    table = {
        "constant": ConstantThrottle,
        "joystick": JoystickThrottle,
        "curvature": CurvatureThrottle,
    }
    if name not in table:
        raise UserError(
            f"unknown throttle policy {name!r}; choose one of {', '.join(THROTTLE_POLICIES)}"
        )
    try:
        return table[name](**kw)
    except TypeError as err:
        raise UserError(f"throttle policy {name!r}: {err}") from None
