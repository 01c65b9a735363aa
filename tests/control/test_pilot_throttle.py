"""Throttle policies for steering-only pilots."""

from __future__ import annotations

import math

import pytest

from edgedrive.control.throttle import (
    ConstantThrottle,
    CurvatureThrottle,
    JoystickThrottle,
    ThrottlePolicy,
    make_throttle_policy,
)
from edgedrive.errors import UserError


def test_constant():
    p = ConstantThrottle(0.3)
    assert isinstance(p, ThrottlePolicy)
    assert p.throttle(0.9, 0.0, None) == 0.3
    assert p.throttle(-0.2, 1.0, 0.8) == 0.3  # the human is ignored
    assert p.throttle(math.nan, 1.0, None) == 0.0
    with pytest.raises(UserError, match=r"\[-1, 1\]"):
        ConstantThrottle(1.5)


def test_joystick_is_zero_until_the_first_input_and_when_stale():
    p = JoystickThrottle(timeout_s=0.5)
    assert p.throttle(0.0, 0.0, None) == 0.0  # never "unset": no input yet means stop
    assert p.throttle(0.0, 1.0, 0.4) == pytest.approx(0.4)
    assert p.throttle(0.0, 1.4, None) == pytest.approx(0.4)  # 0.4 s old: still fresh
    assert p.throttle(0.0, 1.6, None) == 0.0  # 0.6 s old: stale -> stop
    p.update(0.7, 2.0)
    assert p.throttle(0.0, 2.1, None) == pytest.approx(0.7)
    p.update(None, 2.2)
    assert p.throttle(0.0, 2.2, None) == 0.0
    assert p.throttle(0.0, 3.0, math.nan) == 0.0
    assert JoystickThrottle(scale=0.5).throttle(0.0, 0.0, 2.0) == pytest.approx(0.5)


def test_curvature_slows_when_steering_hard():
    p = CurvatureThrottle(0.5, 0.2)
    assert p.throttle(0.0, 0.0, None) == pytest.approx(0.5)
    assert p.throttle(1.0, 0.0, None) == pytest.approx(0.2)
    assert p.throttle(-0.5, 0.0, None) == pytest.approx(0.35)
    assert p.throttle(-3.0, 0.0, None) == pytest.approx(0.2)
    assert p.throttle(math.inf, 0.0, None) == 0.0
    with pytest.raises(UserError, match="min"):
        CurvatureThrottle(0.2, 0.5)


def test_make_policy_names_the_choices():
    assert isinstance(make_throttle_policy("constant", value=0.2), ConstantThrottle)
    with pytest.raises(UserError, match="constant, joystick, curvature"):
        make_throttle_policy("cruise")
    with pytest.raises(UserError, match="curvature"):
        make_throttle_policy("curvature", speed=1.0)
