"""The motors-off check: its metrics on synthetic signals of known gain and lag, then end to end
on a short simulator recording (``check pilot`` through the CLI)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from edgedrive.eval import pilot_check as pc

DT = 0.05  # 20 Hz, the Donkey camera's rate


def _sine(n: int = 400, freq_hz: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    t = DT * np.arange(n)
    return t, 0.6 * np.sin(2 * np.pi * freq_hz * t) + 0.2 * np.sin(2 * np.pi * 1.1 * freq_hz * t)


@pytest.mark.parametrize("delay", [3, -2, 0])
def test_a_delayed_scaled_copy_gives_its_lag_and_gain(delay: int) -> None:
    t, h = _sine()
    p = 0.8 * np.roll(h, delay)  # p[t] = 0.8 h[t - delay]: later than the human when delay > 0
    lag = pc.cross_correlation_lag(h, p, DT, max_lag_s=1.0)
    assert lag.frames == delay
    assert lag.seconds == pytest.approx(delay * DT, abs=0.1 * DT)
    assert lag.peak_corr > 0.99
    scored = pc.score_signals(t, h, p, [0.002] * t.size)
    s = scored["metrics"]["steering"]
    assert s["lag_frames"] == delay
    assert s["gain"] == pytest.approx(0.8, abs=0.01)
    if delay:  # the delay shrinks the zero-lag slope; the lag-removed gain is the true one
        assert s["gain_at_zero_lag"] < 0.8 - 0.01


def test_lag_refines_below_a_frame_and_survives_a_dropped_frame() -> None:
    t = DT * np.arange(300)
    h = np.sin(2 * np.pi * 0.3 * t)
    p = np.sin(2 * np.pi * 0.3 * (t - 0.075))  # 1.5 frames late
    lag = pc.cross_correlation_lag(h, p, DT)
    assert lag.seconds == pytest.approx(0.075, abs=0.01)
    keep = np.ones(t.size, bool)
    keep[[40, 41, 200]] = False  # frames the synchronizer could not pair
    dt, (hu, pu) = pc.resample_uniform(t[keep], h[keep], p[keep])
    assert dt == pytest.approx(DT)
    assert pc.cross_correlation_lag(hu, pu, dt).seconds == pytest.approx(0.075, abs=0.01)


def test_sign_agreement_counts_only_clear_human_commands() -> None:
    h = [0.5, -0.5, 0.3, -0.2, 0.01, -0.02, 0.4]
    p = [0.1, -0.3, -0.2, 0.0, -0.5, 0.5, 0.2]
    s = pc.sign_agreement(h, p, deadband=0.05)
    # counted: 0.5, -0.5, 0.3, -0.2, 0.4; agreeing: 0.5, -0.5, 0.4 (a 0.0 prediction disagrees)
    assert (s.counted, s.agreeing, s.ignored) == (5, 3, 2)
    assert s.fraction == pytest.approx(0.6)
    assert math.isnan(pc.sign_agreement([0.0, 0.01], [0.3, 0.3]).fraction)


def test_gain_rms_and_latency() -> None:
    h = np.linspace(-1, 1, 41)
    fit = pc.fit_gain(h, 1.25 * h + 0.1)
    assert (fit.slope, fit.intercept, fit.r2) == pytest.approx((1.25, 0.1, 1.0))
    assert math.isnan(pc.fit_gain(np.zeros(10), h[:10]).slope)  # a constant human: no slope
    assert pc.rms_error(h, h + 0.1) == pytest.approx(0.1)
    lat = pc.latency_stats([0.001] * 19 + [0.021])
    assert lat["median_ms"] == pytest.approx(1.0) and lat["max_ms"] == pytest.approx(21.0)
    assert 1.0 < lat["p95_ms"] <= 21.0


def test_verdicts_name_their_thresholds_and_fail_when_they_should() -> None:
    t, h = _sine()
    good = pc.score_signals(t, h, h + 0.01, [0.002] * t.size)
    assert good["passed"], [v["line"] for v in good["verdicts"]]
    lines = [v["line"] for v in good["verdicts"]]
    assert any(x.startswith("PASS  steering gain") and "threshold 0.7..1.3" in x for x in lines)
    bad = pc.score_signals(t, h, -0.5 * h, [0.030] * t.size, invalid=2)
    failed = {v["metric"].split(" (")[0] for v in bad["verdicts"] if not v["passed"]}
    # An inverted pilot has no positive correlation peak near zero lag: the lag fails too.
    assert failed == {
        "non-finite predictions",
        "steering sign agreement",
        "steering gain",
        "steering lag",
        "steering RMS error",
        "inference latency p95",
    }
    assert not bad["passed"]
    with pytest.raises(ValueError, match="finite"):
        pc.score_signals(t, h, np.where(t > 1, np.nan, h), [0.002] * t.size)


def test_config_is_strict() -> None:
    from edgedrive.config import ConfigError
    from edgedrive.runconfig import build_config

    with pytest.raises(ConfigError, match="max_abs_lag"):
        build_config(pc.PilotCheckConfig, None, {"max_abs_lag": 0.1})
    with pytest.raises(ConfigError, match="exceeds max_gain"):
        build_config(pc.PilotCheckConfig, None, {"min_gain": 2.0})


# --------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def donkey_bag(tmp_path_factory):
    from edgedrive.cli import main

    out = tmp_path_factory.mktemp("bags") / "donkey"
    code = main(
        [
            "record",
            "--world",
            "oval",
            "--robot",
            "donkey",
            "--camera",
            "donkey_160x120",
            "--driver",
            "wander",
            "--duration",
            "5",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    return out


def test_check_pilot_on_a_simulator_recording(donkey_bag, tmp_path, capsys) -> None:
    from edgedrive.cli import main
    from pilot_models import line_pilot

    model = line_pilot(tmp_path / "pilot.onnx")
    out = tmp_path / "check"
    code = main(
        [
            "check",
            "pilot",
            "--model",
            str(model),
            "--bag",
            str(donkey_bag),
            "--out",
            str(out),
            "--max-latency-p95-ms",
            "50",
        ]
    )
    text = capsys.readouterr().out
    report = json.loads((out / "report.json").read_text())
    assert code == (0 if report["passed"] else 1), text
    f = report["frames"]
    # 5 s at 20 Hz; every frame paired or counted
    assert f["in_bag"] == 100 and f["paired"] + sum(f["unpaired"].values()) == f["in_bag"]
    assert f["scored"] + f["invalid_prediction"] == f["paired"]
    assert report["command_topic"] == "/cmd_car" and report["command_type"] == "CarCommand"
    s = report["metrics"]["steering"]
    # The hand-made pilot steers towards the darker half of the frame, as the expert steers
    # towards the line: positively correlated with the human.
    assert s["lag_peak_corr"] > 0.3 and s["gain_at_zero_lag"] > 0, s
    for name in pc.PLOT_FILES:
        assert (out / name).stat().st_size > 1000
    assert "verdict: " in text and "steering lag (s, > 0: prediction later" in text


def test_check_pilot_counts_nan_outputs_and_fails(donkey_bag, tmp_path, capsys) -> None:
    from edgedrive.cli import main
    from pilot_models import nan_pilot

    model = nan_pilot(tmp_path / "nan.onnx")
    code = main(["check", "pilot", "--model", str(model), "--bag", str(donkey_bag)])
    captured = capsys.readouterr()
    assert code == 1
    assert "too few to check" in captured.err  # every prediction was NaN, counted


def test_check_pilot_names_a_missing_topic(donkey_bag, tmp_path, capsys) -> None:
    from edgedrive.cli import main
    from pilot_models import line_pilot

    model = line_pilot(tmp_path / "pilot.onnx")
    code = main(
        ["check", "pilot", "--model", str(model), "--bag", str(donkey_bag), "--cmd-topic", "/joy"]
    )
    assert code == 1
    assert "/joy" in capsys.readouterr().err


def test_recorded_commands_are_normalised() -> None:
    from edgedrive.types import CarCommand, Twist

    cfg = pc.PilotCheckConfig(max_angular=2.0, max_linear=0.4)
    assert pc.human_command(CarCommand(0.3, 0.5), cfg) == (0.3, 0.5)
    assert pc.human_command(Twist(0.2, -1.0), cfg) == pytest.approx((-0.5, 0.5))


def test_a_throttle_model_is_scored_on_throttle_too(donkey_bag, tmp_path) -> None:
    from pilot_models import line_pilot

    model = line_pilot(tmp_path / "pilot.onnx", throttle=0.3)
    report = pc.check_pilot(model, donkey_bag, tmp_path / "check")
    thr = report["metrics"]["throttle"]
    assert thr["pred_mean"] == pytest.approx(0.3)
    # A constant prediction: the RMS error is at least the offset of the means, and more when
    # the human's throttle varies (it does: the wandering driver changes speed).
    assert thr["rms_error"] > abs(thr["human_mean"] - 0.3)
    assert any(v["metric"] == "throttle RMS error" for v in report["verdicts"])
    assert (tmp_path / "check" / "report.json").exists()


def test_the_lag_may_lead_more_than_trail() -> None:
    t, h = _sine()
    cfg = pc.PilotCheckConfig(max_lag_s=0.1, max_lead_s=0.3)

    def lag_verdict(delay: int) -> bool:
        scored = pc.score_signals(t, h, np.roll(h, delay), [0.001] * t.size, cfg)
        return next(
            v["passed"] for v in scored["verdicts"] if v["metric"].startswith("steering lag")
        )

    # 0.05 s frames: 3 frames late fails, 1 passes, 3 frames early (a pilot anticipating a slow human)
    # passes, 8 frames early fails.
    assert [lag_verdict(d) for d in (3, 1, -3, -8)] == [False, True, True, False]
