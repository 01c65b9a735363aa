"""--require on the eval verbs: targets parsed up front, a verdict line, exit 1 when missed."""

from __future__ import annotations

import json

import pytest

from edgedrive.cli import main
from edgedrive.errors import UserError
from edgedrive.eval.require import LINE_METRICS, PILOT_METRICS, parse_requirements, verdict


def test_requirements_parse_and_name_what_is_wrong():
    assert parse_requirements("laps=1.0, cte_mean_cm=3", LINE_METRICS) == {
        "laps": 1.0,
        "cte_mean_cm": 3.0,
    }
    with pytest.raises(UserError, match=r"unknown metric 'lap'; known: laps \(>=\)"):
        parse_requirements("lap=1", LINE_METRICS)
    with pytest.raises(UserError, match="'laps' is not NAME=VALUE"):
        parse_requirements("laps", LINE_METRICS)
    for bad in ("nan", "inf", "one"):
        with pytest.raises(UserError, match="expected a number"):
            parse_requirements(f"laps={bad}", LINE_METRICS)
    with pytest.raises(UserError, match="expected NAME=VALUE"):
        parse_requirements(" , ", LINE_METRICS)


def test_the_verdict_uses_each_metrics_direction():
    ok, line = verdict({"laps": 1.0, "cte_mean_cm": 1.4, "cte_max_cm": 4.8},
                       {"laps": 1.0, "cte_mean_cm": 3}, LINE_METRICS)  # fmt: skip
    assert ok and line.startswith("verdict: PASS: laps 1 (>= 1: ok), cte_mean_cm 1.4 (<= 3: ok)")
    ok, line = verdict({"laps": 0.25, "cte_mean_cm": None}, {"laps": 1, "cte_mean_cm": 3},
                       LINE_METRICS)  # fmt: skip
    assert not ok and line.startswith("verdict: FAIL (laps, cte_mean_cm): laps 0.25 (>= 1: FAILED)")
    assert "cte_mean_cm - (<= 3: FAILED)" in line  # not measured: a requirement on it fails
    ok, line = verdict({"interventions": 2.0}, {"interventions": 0}, PILOT_METRICS)
    assert not ok and "interventions 2 (<= 0: FAILED)" in line
    ok, line = verdict({"laps": 0.25}, None, LINE_METRICS)
    assert ok and line == "verdict: laps 0.25, cte_mean_cm -, cte_max_cm -"


@pytest.mark.slow
def test_eval_line_exits_1_with_the_verdict_when_a_target_is_missed(tmp_path, capsys):
    args = ["eval", "--model", "threshold", "--world", "oval", "--laps", "1", "--jobs", "1"]
    assert main([*args, "--out", str(tmp_path / "a"), "--require", "laps=1"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith("verdict: PASS: laps 1 (>= 1: ok)")
    results = json.loads((tmp_path / "a" / "results.json").read_text())
    cte = 100 * results["runs"][0]["mean_cross_track_error_m"]
    # A target just under what was measured: the same run now misses it.
    tight = f"cte_mean_cm={cte / 2:.3f}"
    assert main([*args, "--out", str(tmp_path / "b"), "--require", tight]) == 1
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("verdict: FAIL (cte_mean_cm): ") and "FAILED" in last


def test_a_metric_of_the_other_signs_mode_is_refused_before_any_work(tmp_path, capsys):
    args = ["eval", "signs", "--model", str(tmp_path / "m.onnx"), "--out", str(tmp_path / "o")]
    assert main([*args, "--data", str(tmp_path), "--require", "scenarios=1"]) == 1
    err = capsys.readouterr().err
    assert "--require scenarios: not a metric of the offline (--data) score" in err
    with pytest.raises(SystemExit):
        main([*args, "--world", "oval", "--require", "nope=1"])
    assert "unknown metric 'nope'" in capsys.readouterr().err
