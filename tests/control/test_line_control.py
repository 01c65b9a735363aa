"""Line controllers: the originbot_x3 law, the PD controller's sign, limits, lost-line and NaN stops."""

from __future__ import annotations

import math

import pytest
import yaml

from edgedrive import contract
from edgedrive.config import ConfigError
from edgedrive.control.line import (
    LineController,
    OriginBotLineController,
    PdLineConfig,
    PdLineController,
    load_line_controller,
)
from edgedrive.perception.line import LineEstimate
from edgedrive.types import STOP

MID_ROW = contract.CROP_TOP + contract.CROP_MID_ROW
DT = 1.0 / 30.0


def seen(x: float, conf: float = 1.0) -> LineEstimate:
    return LineEstimate(x, MID_ROW, conf, False)


LOST = LineEstimate.lost_estimate()


def pd(**overrides) -> PdLineController:
    base = load_line_controller("pd")
    assert isinstance(base, PdLineController)
    if not overrides:
        return base
    return PdLineController(base.config.model_copy(update=overrides))


def run(ctrl, xs, t0: float = 0.0):
    return [
        ctrl.step(seen(x) if isinstance(x, float) else x, t0 + i * DT) for i, x in enumerate(xs)
    ]


# -------------------------------------------------------------------- originbot_x3


@pytest.mark.parametrize(
    ("x", "w"), [(480.0, 0.0), (780.0, -1.0), (180.0, 1.0), (960.0, -1.6), (0.0, 1.6)]
)
def test_originbot_x3_law_numbers(x, w):
    ctrl = load_line_controller("originbot_x3")
    cmd = ctrl.step(seen(x), 0.0)
    assert cmd.angular_z == pytest.approx(w)
    assert cmd.linear_x == pytest.approx(0.1)


def test_originbot_x3_stops_on_lost_and_nan():
    ctrl = load_line_controller("originbot_x3")
    assert ctrl.step(LOST, 0.0) == STOP
    assert ctrl.step(LineEstimate(float("nan"), MID_ROW, 1.0, False), 0.1) == STOP
    assert ctrl.step(seen(500.0), 0.2).linear_x > 0
    assert (ctrl.stats.lost, ctrl.stats.non_finite, ctrl.stats.tracked) == (1, 1, 1)


def test_both_controllers_satisfy_the_protocol():
    assert isinstance(OriginBotLineController(), LineController)
    assert isinstance(pd(), LineController)


# ---------------------------------------------------------------------------- PD


def test_pd_steers_toward_the_line():
    # Settle (rate limits) on a line right of centre: turn right, i.e. clockwise, w < 0.
    right = run(pd(), [700.0] * 30)[-1]
    left = run(pd(), [260.0] * 30)[-1]
    centre = run(pd(), [480.0] * 30)[-1]
    assert right.angular_z < -0.3
    assert left.angular_z > 0.3
    assert centre.angular_z == pytest.approx(0.0, abs=1e-9)
    # Symmetric offsets give mirror commands; further off turns harder.
    assert right.angular_z == pytest.approx(-left.angular_z, rel=1e-6)
    assert run(pd(), [800.0] * 30)[-1].angular_z < right.angular_z
    # Faster on the straight than in the turn.
    assert centre.linear_x > right.linear_x > 0


def test_pd_settled_command_matches_the_configured_law():
    c = pd().config
    cmd = run(pd(), [600.0] * 60)[-1]
    b = -math.atan((600.0 - contract.FRAME_WIDTH / 2) / c.focal_length_px)
    assert cmd.angular_z == pytest.approx(c.kp_rad_s_per_rad * b, rel=1e-3)
    v = c.min_linear_m_s + (c.max_linear_m_s - c.min_linear_m_s) * (1 - abs(b) / c.slow_bearing_rad)
    assert cmd.linear_x == pytest.approx(v, rel=1e-3)


def test_pd_derivative_term_damps_a_moving_point():
    # The point sweeping right (the error growing) adds to the right turn compared to P alone.
    sweep = [480.0 + 8.0 * i for i in range(20)]
    with_d = run(pd(max_angular_accel_rad_s2=1e3), sweep)[-1]
    p_only = run(pd(max_angular_accel_rad_s2=1e3, kd_rad_s_per_rad_s=0.0), sweep)[-1]
    assert with_d.angular_z < p_only.angular_z < 0
    # ...and the sweep is read as a curve: slower than a still point at the same place.
    still = run(pd(), [sweep[-1]] * 40)[-1]
    assert with_d.linear_x < still.linear_x


def test_pd_rate_limits_respected():
    ctrl = pd()
    c = ctrl.config
    xs = [480.0] * 20 + [900.0] * 10 + [60.0] * 10 + [480.0] * 10
    cmds = run(ctrl, xs)
    prev_v, prev_w = 0.0, 0.0
    for cmd in cmds:
        dv, dw = cmd.linear_x - prev_v, cmd.angular_z - prev_w
        assert dv <= c.max_linear_accel_m_s2 * DT + 1e-9
        assert -dv <= c.max_linear_decel_m_s2 * DT + 1e-9
        assert abs(dw) <= c.max_angular_accel_rad_s2 * DT + 1e-9
        assert abs(cmd.angular_z) <= c.max_angular_rad_s + 1e-9
        assert 0.0 <= cmd.linear_x <= c.max_linear_m_s + 1e-9
        prev_v, prev_w = cmd.linear_x, cmd.angular_z
    # The limits bind: a step from centre to 900 px cannot be followed in one frame.
    assert cmds[20].angular_z == pytest.approx(-c.max_angular_accel_rad_s2 * DT)
    # The first command starts from rest.
    assert cmds[0].linear_x == pytest.approx(c.max_linear_accel_m_s2 * c.nominal_dt_s)


def test_pd_lost_line_holds_decaying_then_stops():
    ctrl = pd()
    n = ctrl.config.lost_frames_to_stop
    assert n >= 2
    last = run(ctrl, [600.0] * 30)[-1]
    held = [ctrl.step(LOST, 30 * DT + i * DT) for i in range(n)]
    # Held commands keep the direction and decay in magnitude.
    assert all(h.linear_x > 0 and h.angular_z < 0 for h in held)
    mags = [abs(last.angular_z)] + [abs(h.angular_z) for h in held]
    assert all(b < a for a, b in zip(mags, mags[1:], strict=False))
    assert ctrl.step(LOST, (30 + n) * DT) == STOP
    assert ctrl.step(LOST, (31 + n) * DT) == STOP
    assert ctrl.stats.held == n and ctrl.stats.stopped_lost == 2
    # The line comes back: it drives off again, ramping from rest.
    back = ctrl.step(seen(480.0), (32 + n) * DT)
    assert 0 < back.linear_x <= ctrl.config.max_linear_accel_m_s2 * DT + 1e-9


def test_pd_single_dropout_does_not_stop():
    ctrl = pd()
    cmds = run(ctrl, [600.0] * 20 + [LOST] + [600.0] * 2)
    assert all(c.linear_x > 0 for c in cmds)
    assert ctrl.stats.lost == 1 and ctrl.stats.stopped_lost == 0


def test_pd_low_confidence_counts_as_lost():
    ctrl = pd(lost_frames_to_stop=0)
    run(ctrl, [600.0] * 10)
    conf = ctrl.config.min_confidence / 2
    assert ctrl.step(seen(600.0, conf=conf), 10 * DT) == STOP
    # Above the floor, lower confidence means slower.
    hi = run(pd(), [500.0] * 40)[-1]
    lo = run(pd(), [LineEstimate(500.0, MID_ROW, 0.5, False)] * 40)[-1]
    assert lo.linear_x < hi.linear_x


@pytest.mark.parametrize(
    "bad",
    [
        LineEstimate(float("nan"), MID_ROW, 1.0, False),
        LineEstimate(float("inf"), MID_ROW, 1.0, False),
        LineEstimate(500.0, MID_ROW, float("nan"), False),
    ],
)
def test_pd_nan_input_stops_at_once(bad):
    ctrl = pd()
    assert run(ctrl, [600.0] * 20)[-1].linear_x > 0
    cmd = ctrl.step(bad, 20 * DT)
    assert cmd == STOP and cmd.is_finite()


def test_pd_nan_time_stops_and_bad_time_is_counted():
    ctrl = pd()
    run(ctrl, [600.0] * 10)
    assert ctrl.step(seen(600.0), float("nan")) == STOP
    ctrl = pd()
    cmds = run(ctrl, [600.0] * 10)
    again = ctrl.step(seen(900.0), 9 * DT)  # same stamp as the last frame
    assert again == cmds[-1]
    assert ctrl.stats.bad_time == 1
    # A NaN point stops even on a repeated stamp.
    assert ctrl.step(LineEstimate(float("nan"), MID_ROW, 1.0, False), 9 * DT) == STOP


def test_pd_reset_forgets_state():
    ctrl = pd()
    run(ctrl, [700.0] * 30)
    ctrl.reset()
    first = ctrl.step(seen(480.0), 100.0)
    assert first.linear_x == pytest.approx(
        ctrl.config.max_linear_accel_m_s2 * ctrl.config.nominal_dt_s
    )
    assert ctrl.stats.frames == 1


# ---------------------------------------------------------------------------- config


def test_load_from_path_and_errors(tmp_path):
    good = pd().config.model_dump()
    p = tmp_path / "mine.yaml"
    p.write_text(yaml.safe_dump({**good, "kp_rad_s_per_rad": 3.0}))
    ctrl = load_line_controller(p)
    assert isinstance(ctrl, PdLineController) and ctrl.config.kp_rad_s_per_rad == 3.0

    p.write_text(yaml.safe_dump({**good, "kp": 3.0}))
    with pytest.raises(ConfigError, match=r"mine\.yaml: kp: unknown key"):
        load_line_controller(p)
    p.write_text(yaml.safe_dump({**good, "max_linear_accel_m_s2": -1}))
    with pytest.raises(ConfigError, match="max_linear_accel_m_s2"):
        load_line_controller(p)
    p.write_text(yaml.safe_dump({**good, "min_linear_m_s": 0.5}))
    with pytest.raises(ConfigError, match="min_linear_m_s"):
        load_line_controller(p)
    p.write_text(yaml.safe_dump({"kind": "pid"}))
    with pytest.raises(ConfigError, match=r"kind: expected one of \['originbot', 'pd'\]"):
        load_line_controller(p)
    with pytest.raises(ConfigError, match="not a line-controller profile"):
        load_line_controller(tmp_path / "nope.yaml")


def test_originbot_x3_profile_reads_contract_constants():
    ctrl = load_line_controller("originbot_x3")
    assert isinstance(ctrl, OriginBotLineController)
    assert ctrl.config.center_x_px == contract.ORIGINBOT_CENTER_X_PX
    assert ctrl.config.gain_divisor_px == contract.ORIGINBOT_GAIN_DIVISOR_PX
    assert ctrl.config.linear_x_m_s == contract.ORIGINBOT_LINEAR_X
    assert isinstance(pd().config, PdLineConfig)


def test_old_kind_seed_and_profile_seed_still_load(tmp_path):
    """Files written before the rename say ``kind: seed``; they load as ``kind: originbot``."""
    law = {"center_x_px": 400.0, "gain_divisor_px": 200.0, "linear_x_m_s": 0.2}
    p = tmp_path / "old.yaml"
    p.write_text(yaml.safe_dump({"kind": "seed", **law}))
    ctrl = load_line_controller(p)
    assert isinstance(ctrl, OriginBotLineController)
    assert ctrl.config.kind == "originbot"
    assert ctrl.config.model_dump() == {"kind": "originbot", **law}
    p.write_text(yaml.safe_dump({"kind": "originbot", **law}))
    assert load_line_controller(p).config == ctrl.config
    # The older profile name, too.
    assert load_line_controller("seed").config == load_line_controller("originbot_x3").config
    assert load_line_controller("originbot_x3").config.kind == "originbot"
