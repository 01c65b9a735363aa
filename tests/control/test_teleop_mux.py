"""The teleop mux: every mode and every stop rule (control/teleop.py)."""

from __future__ import annotations

import math

import pytest

from edgedrive.control.teleop import STOP, StopReason, TeleopMux, device_stop_held
from edgedrive.control.teleop_input import DriveMode, TeleopAction, TeleopInput
from edgedrive.types import CarCommand

NAN = float("nan")


def _inp(steering=0.2, throttle=0.5, stamp=10.0, **kw) -> TeleopInput:
    return TeleopInput(steering=steering, throttle=throttle, stamp=stamp, **kw)


def _mux(**kw) -> TeleopMux:
    mux = TeleopMux(**kw)
    mux.human(_inp())
    return mux


PILOT = CarCommand(steering=-0.4, throttle=0.8)


def test_no_input_yet_stops():
    mux = TeleopMux()
    assert mux.step(PILOT, now=0.0) == STOP
    assert mux.reason is StopReason.NO_INPUT


def test_user_mode_passes_the_human_command():
    mux = _mux()
    assert mux.step(PILOT, now=10.1) == CarCommand(0.2, 0.5)
    assert mux.reason is StopReason.NONE


def test_local_angle_takes_pilot_steering_and_human_throttle():
    mux = _mux(mode=DriveMode.LOCAL_ANGLE)
    assert mux.step(PILOT, now=10.1) == CarCommand(-0.4, 0.5)


def test_local_takes_pilot_throttle_times_the_multiplier():
    mux = _mux(mode=DriveMode.LOCAL, ai_throttle_mult=0.5)
    assert mux.step(PILOT, now=10.1) == CarCommand(-0.4, 0.4)


@pytest.mark.parametrize("mode", list(DriveMode))
def test_max_throttle_clamps_every_mode(mode):
    mux = TeleopMux(mode=mode, max_throttle=0.3, ai_throttle_mult=2.0)
    mux.human(_inp(throttle=-0.9))
    cmd = mux.step(PILOT, now=10.0)
    assert abs(cmd.throttle) == pytest.approx(0.3)
    mux.max_throttle = 0.0
    assert mux.step(PILOT, now=10.0).throttle == 0.0


def test_max_throttle_must_be_a_fraction():
    mux = TeleopMux()
    for bad in (-0.1, 1.5, NAN):
        with pytest.raises(ValueError, match="max_throttle"):
            mux.max_throttle = bad
    with pytest.raises(ValueError, match="heartbeat"):
        TeleopMux(heartbeat_timeout_s=0)
    with pytest.raises(ValueError, match="ai_throttle_mult"):
        TeleopMux(ai_throttle_mult=NAN)


def test_axes_beyond_one_are_clamped():
    mux = TeleopMux()
    mux.human(_inp(steering=3.0, throttle=-7.0))
    assert mux.step(None, now=10.0) == CarCommand(1.0, -1.0)


def test_stale_input_stops_and_fresh_input_resumes():
    mux = _mux(heartbeat_timeout_s=0.5)
    assert mux.step(None, now=10.5).throttle == 0.5  # exactly the timeout: still fresh
    assert mux.step(None, now=10.51) == STOP
    assert mux.reason is StopReason.STALE_INPUT
    mux.human(_inp(stamp=10.6))
    assert mux.step(None, now=10.61) == CarCommand(0.2, 0.5)


def test_nan_clock_or_stamp_counts_as_stale():
    mux = _mux()
    assert mux.step(None, now=NAN) == STOP
    assert mux.reason is StopReason.STALE_INPUT
    mux.human(_inp(stamp=NAN))
    assert mux.step(None, now=10.0) == STOP


@pytest.mark.parametrize(
    ("kw", "reason"),
    [
        ({"enabled": False}, StopReason.DEADMAN),
        ({"brake": True}, StopReason.BRAKE),
        ({"throttle": NAN}, StopReason.NONFINITE_INPUT),
        ({"steering": math.inf}, StopReason.NONFINITE_INPUT),
    ],
)
@pytest.mark.parametrize("mode", list(DriveMode))
def test_human_stop_rules_hold_in_every_mode(kw, reason, mode):
    mux = TeleopMux(mode=mode)
    mux.human(_inp(**kw))
    assert mux.step(PILOT, now=10.0) == STOP
    assert mux.reason is reason


@pytest.mark.parametrize("mode", [DriveMode.LOCAL, DriveMode.LOCAL_ANGLE])
def test_pilot_modes_stop_without_a_pilot_or_on_a_nan_pilot(mode):
    mux = _mux(mode=mode)
    assert mux.step(None, now=10.0) == STOP
    assert mux.reason is StopReason.NO_PILOT
    assert mux.step(CarCommand(NAN, 0.3), now=10.0) == STOP
    assert mux.reason is StopReason.NONFINITE_PILOT
    assert mux.step(CarCommand(0.1, math.inf), now=10.0) == STOP
    assert mux.reason is StopReason.NONFINITE_PILOT
    assert mux.step(PILOT, now=10.0) != STOP  # a good pilot output drives again


def test_user_mode_ignores_the_pilot_even_when_it_is_nan():
    mux = _mux()
    assert mux.step(CarCommand(NAN, NAN), now=10.0) == CarCommand(0.2, 0.5)


def test_estop_latches_until_released():
    mux = _mux()
    mux.human(_inp(actions=(TeleopAction.ESTOP,)))
    assert mux.step(None, now=10.0) == STOP
    assert mux.reason is StopReason.ESTOP
    mux.human(_inp(stamp=10.1))  # a plain reading does not release it
    assert mux.step(None, now=10.1) == STOP
    assert mux.reason is StopReason.ESTOP
    mux.human(_inp(stamp=10.2, actions=(TeleopAction.ESTOP_RELEASE,)))
    assert mux.step(None, now=10.2) == CarCommand(0.2, 0.5)


def test_mode_actions_switch_and_record_actions_come_back_in_order():
    mux = TeleopMux()
    actions = (
        TeleopAction.RECORD_START,
        TeleopAction.MODE_LOCAL,
        TeleopAction.NEW_SESSION,
        TeleopAction.MODE_LOCAL_ANGLE,
        TeleopAction.RECORD_TOGGLE,
        TeleopAction.RECORD_STOP,
    )
    back = mux.human(_inp(actions=actions))
    assert back == (
        TeleopAction.RECORD_START,
        TeleopAction.NEW_SESSION,
        TeleopAction.RECORD_TOGGLE,
        TeleopAction.RECORD_STOP,
    )
    assert mux.mode is DriveMode.LOCAL_ANGLE
    mux.human(_inp(actions=(TeleopAction.MODE_USER,)))
    assert mux.mode is DriveMode.USER


def test_state_reports_mode_command_and_reason():
    mux = _mux(mode=DriveMode.LOCAL)
    mux.step(None, now=10.0)
    state = mux.state()
    assert state["mode"] == "local"
    assert state["stop_reason"] == "no_pilot"
    assert state["throttle"] == 0.0
    mux.set_mode("user")
    mux.step(None, now=10.0)
    assert mux.state()["stop_reason"] == ""
    assert mux.state()["throttle"] == 0.5


@pytest.mark.parametrize("mode", list(DriveMode))
def test_a_held_stop_input_stops_every_mode_until_its_own_source_releases_it(mode):
    mux = _mux(mode=mode)
    assert mux.hold_estop("/estop/gamepad", True) is True
    mux.human(_inp(stamp=10.0))  # the human keeps sending: still stopped
    assert mux.step(PILOT, now=10.0) == STOP and mux.reason is StopReason.ESTOP
    assert mux.hold_estop("/estop/web", True) is True
    assert mux.hold_estop("/estop/gamepad", False) is True  # the web still holds it
    assert mux.step(PILOT, now=10.0) == STOP and mux.holders() == ["/estop/web"]
    assert mux.hold_estop("/estop/web", False) is False
    assert mux.step(PILOT, now=10.0) != STOP and mux.reason is StopReason.NONE
    assert mux.state()["estops"] == 2 and mux.state()["estop_by"] == []


def test_the_latch_and_a_held_input_are_independent():
    mux = _mux()
    mux.human(_inp(actions=(TeleopAction.ESTOP,)))
    mux.hold_estop("estop", True)
    mux.human(_inp(stamp=10.1, actions=(TeleopAction.ESTOP_RELEASE,)))
    assert mux.step(None, now=10.1) == STOP and mux.holders() == ["estop"]
    mux.human(_inp(stamp=10.2, actions=(TeleopAction.ESTOP,)))
    mux.hold_estop("estop", False)  # released by its source, the latch stays
    assert mux.step(None, now=10.2) == STOP and mux.holders() == ["latch"]
    # A repeated hold is one E-stop, not two.
    mux.hold_estop("estop", True)
    mux.hold_estop("estop", True)
    assert mux.estops == 4  # latch, hold, latch again, hold again


@pytest.mark.parametrize(
    ("kw", "any_stop", "held"),
    [
        ({}, True, False),
        ({"enabled": False}, True, True),  # the deadman released, the device gone
        ({"enabled": False}, False, False),  # only the E-stop button counts
        ({"brake": True}, True, True),
        ({"actions": (TeleopAction.ESTOP,)}, False, True),
    ],
)
def test_what_a_device_reports_on_its_stop_input(kw, any_stop, held):
    mux = _mux()
    mux.human(_inp(**kw))
    mux.step(None, now=10.0)
    assert device_stop_held(mux, any_stop) is held
