"""Closed-loop pilot evaluation: interventions, the autonomy score, NaN stops, the report."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from edgedrive.errors import UserError
from edgedrive.eval.interventions import (
    Driver,
    InterventionMonitor,
    InterventionRule,
    autonomy_score,
)
from edgedrive.eval.pilot_eval import (
    ModelPilot,
    PilotEvalOptions,
    aggregate,
    drive,
    evaluate_pilots,
    make_expert,
    topdown_run,
)
from edgedrive.sim.simulator import Simulator
from edgedrive.types import CarCommand


def _sim(world: str = "oval", render: bool = False) -> Simulator:
    return Simulator(world, robot="donkey", camera="donkey_160x120", render=render, seed=0)


class ConstantPilot:
    """Always the same command: with steering 0 the car leaves a closed track."""

    def __init__(self, steering: float, throttle: float = 0.125) -> None:
        self.cmd = CarCommand(steering, throttle)

    def step(self, obs, now):
        return self.cmd


class NanAfter:
    """The expert until ``t_s``, then NaN (a model that breaks mid-run)."""

    def __init__(self, expert, t_s: float) -> None:
        self.expert, self.t_s = expert, t_s

    def step(self, obs, now):
        if now < self.t_s:
            return self.expert.step(obs, now)
        return CarCommand(math.nan, math.nan)


def test_autonomy_formula_and_rule_checks():
    assert autonomy_score(0, 100.0) == 100.0
    assert autonomy_score(2, 60.0) == pytest.approx(80.0)
    assert autonomy_score(20, 60.0) == pytest.approx(-100.0)  # not clipped
    with pytest.raises(ValueError, match="elapsed_s"):
        autonomy_score(1, 0.0)
    with pytest.raises(ValueError, match="hand_back_m"):
        InterventionRule(take_over_m=0.1, hand_back_m=0.1)
    with pytest.raises(ValueError, match="stall_s"):
        InterventionRule(stall_s=math.nan)


def test_monitor_takes_over_and_hands_back_after_the_hold_time():
    mon = InterventionMonitor(InterventionRule(take_over_m=0.15, hand_back_m=0.05, hand_back_s=1.0))
    mon.reset(0.0, 0.0)
    dt = 0.05
    seq = [(0.0, Driver.PILOT), (0.16, Driver.EXPERT), (0.10, Driver.EXPERT)]
    t = 0.0
    for i, (cte, want) in enumerate(seq):
        t = i * dt
        assert mon.update(t, cte, progress_m=t, x=0, y=0) is want
    # Back within 5 cm: still the expert for 1 s, then the pilot again.
    t0 = t + dt
    for k in range(20):
        assert mon.update(t0 + k * dt, 0.02, progress_m=t0 + k * dt, x=0, y=0) is Driver.EXPERT
    assert mon.update(t0 + 20 * dt, 0.02, progress_m=t0 + 1, x=0, y=0) is Driver.PILOT
    assert [k.reason for k in mon.takeovers] == ["off_track"]
    # Drifting out again is a second intervention; a stall is one too.
    assert mon.update(t0 + 1.1, -0.2, progress_m=t0 + 1.1, x=0, y=0) is Driver.EXPERT
    assert len(mon.takeovers) == 2


def test_monitor_stall_is_an_intervention():
    mon = InterventionMonitor(InterventionRule(stall_s=3.0))
    mon.reset(0.0, 0.0)
    for k in range(60):
        assert mon.update(k * 0.05, 0.0, progress_m=0.0, x=0, y=0) is Driver.PILOT
    assert mon.update(3.05, 0.0, progress_m=0.0, x=0, y=0) is Driver.EXPERT
    assert mon.takeovers[0].reason == "stall"


def test_expert_pilot_has_no_interventions_and_full_autonomy():
    sim = _sim()
    pilot = make_expert(sim)
    r = drive(sim, pilot, laps=2, expert_speed_mps=0.25)
    assert r.laps_driven == 2 and r.laps_completed == 2
    assert r.interventions == 0 and r.expert_time_s == 0.0
    assert r.autonomy_pct == 100.0
    assert r.nan_commands == 0
    assert r.cte_max_cm < 2.0
    assert r.speed_ratio == pytest.approx(r.mean_speed_mps / 0.25)
    assert r.pilot_frames == r.frames


def test_bad_pilot_triggers_interventions_and_the_score_matches_the_formula():
    sim = _sim()
    r = drive(sim, ConstantPilot(0.0), laps=2)
    assert r.laps_driven == 2  # the expert brings it round
    assert r.interventions >= 2
    assert r.intervention_reasons == {"off_track": r.interventions}
    assert r.laps_completed == 0
    assert 0 < r.expert_time_s < r.elapsed_s
    assert r.autonomy_pct == pytest.approx((1 - r.interventions * 6.0 / r.elapsed_s) * 100)
    assert r.autonomy_pct < 100
    # While the pilot drives, the car is within the take-over threshold (plus one frame's drift).
    assert r.cte_max_cm < 15.0 + 3.0
    assert len(r.takeovers) == r.interventions


def test_nan_pilot_is_stopped_not_repeated_and_counted():
    sim = _sim()
    r = drive(sim, NanAfter(make_expert(sim), t_s=2.0), laps=1)
    assert r.nan_commands > 0
    # Had the last command been repeated the car would have rolled on; stopped, it stalls and
    # the expert takes over after stall_s.
    assert r.intervention_reasons.get("stall", 0) >= 1
    first = r.takeovers[0]
    assert first[3] == "stall" and 5.0 <= first[0] <= 6.5
    assert r.laps_driven == 1 and r.laps_completed == 0


def test_on_step_hook_sees_pilot_and_expert_commands():
    sim = _sim()
    seen = []
    drive(
        sim,
        ConstantPilot(0.0),
        laps=1,
        on_step=lambda obs, p, e, d: seen.append((p.steering, e.steering, d)),
    )
    assert {d for _, _, d in seen} == {Driver.PILOT, Driver.EXPERT}
    assert all(p == 0.0 for p, _, _ in seen)
    assert any(abs(e) > 0.1 for _, e, _ in seen)


class _Out:
    def __init__(self, steering, throttle, valid=True):
        self.steering, self.throttle, self.valid = steering, throttle, valid


class _FakeDriver:
    def __init__(self, out):
        self.out = out

    def predict(self, frame):
        return self.out


class _Obs:
    class image:  # noqa: N801 - stands in for an Image attribute
        data = np.zeros((120, 160, 3), np.uint8)


def test_model_pilot_throttle_and_invalid_output():
    from edgedrive.control.throttle import ConstantThrottle

    p = ModelPilot(_FakeDriver(_Out(0.3, None)), ConstantThrottle(0.2))
    assert p.step(_Obs, 0.0) == CarCommand(0.3, 0.2)
    p = ModelPilot(_FakeDriver(_Out(0.3, 0.4)))
    assert p.step(_Obs, 0.0) == CarCommand(0.3, 0.4)
    assert not ModelPilot(_FakeDriver(_Out(0.0, 0.0, valid=False))).step(_Obs, 0).is_finite()
    with pytest.raises(UserError, match="throttle policy"):
        ModelPilot(_FakeDriver(_Out(0.3, None))).step(_Obs, 0.0)


def test_aggregate_sums_and_pools():
    sim = _sim()
    a = drive(sim, make_expert(sim), laps=1)
    b = drive(sim, ConstantPilot(0.0), laps=1)
    g = aggregate([a, b])
    assert g["interventions"] == a.interventions + b.interventions
    assert g["laps_completed"] == 1 and g["laps_target"] == 2
    elapsed = a.elapsed_s + b.elapsed_s
    assert g["autonomy_pct"] == pytest.approx((1 - g["interventions"] * 6 / elapsed) * 100)
    assert g["cte_max_cm"] == pytest.approx(max(a.cte_max_cm, b.cte_max_cm))


def _constant_onnx(path, steering: float):
    """A pilot ONNX file whose steering is constant (NaN allowed), with pilot metadata."""
    import onnx
    from onnx import TensorProto, helper

    from edgedrive.perception.pilot import PilotSpec

    spec = PilotSpec(160, 120, 40, 120, 32, 16, outputs=("steering",), camera="donkey_160x120")
    nodes = [
        helper.make_node("ReduceMean", ["input"], ["m"], axes=[1, 2, 3], keepdims=0),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Add", ["z", "c"], ["s"]),
        helper.make_node("Unsqueeze", ["s"], ["output"], axes=[1]),
    ]
    graph = helper.make_graph(
        nodes,
        "constant_pilot",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["N", 3, 16, 32])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, ["N", 1])],
        initializer=[
            helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
            helper.make_tensor("c", TensorProto.FLOAT, [], [steering]),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 11)])
    model.ir_version = 7
    helper.set_model_props(model, spec.to_metadata())
    onnx.save(model, str(path))
    return path


def test_evaluate_pilots_with_an_onnx_model_writes_report_and_plots(tmp_path):
    model = _constant_onnx(tmp_path / "straight.onnx", 0.0)
    nan_model = _constant_onnx(tmp_path / "nan.onnx", math.nan)
    rep = evaluate_pilots(
        ["expert", str(model), str(nan_model)],
        ["oval"],
        ["nominal"],
        tmp_path / "out",
        PilotEvalOptions(laps=1),
        progress=False,
    )
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert (tmp_path / "out" / "trajectories.png").stat().st_size > 1000
    runs = {r["model"]: r for r in saved["runs"]}
    assert runs["expert"]["interventions"] == 0 and runs["expert"]["autonomy_pct"] == 100.0
    straight = runs["straight.onnx"]
    assert straight["interventions"] >= 1 and straight["nan_commands"] == 0
    assert 0.9 < straight["expert_speed_mps"] / 0.25 < 1.01  # the reference was measured
    nan = runs["nan.onnx"]
    assert nan["nan_commands"] > 0 and nan["intervention_reasons"].get("stall", 0) >= 1
    assert {m["model"] for m in rep["by_model"]} == set(runs)


def test_evaluate_refuses_bad_names_before_driving(tmp_path):
    with pytest.raises(FileNotFoundError, match="--model"):
        evaluate_pilots(["missing.onnx"], ["oval"], ["nominal"], tmp_path / "o", progress=False)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(UserError, match="bad.onnx"):
        evaluate_pilots([str(bad)], ["oval"], ["nominal"], tmp_path / "o", progress=False)
    with pytest.raises(UserError):
        evaluate_pilots(["expert"], ["oval"], ["no_such_light"], tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


def test_topdown_marks_takeovers():
    sim = _sim()
    r = drive(sim, ConstantPilot(0.0), laps=1)
    img = topdown_run(r)
    assert img.ndim == 3
    # Orange (the expert's path) and red (take-over markers) are both drawn.
    orange = np.all(img == (0, 140, 255), axis=-1).sum()
    red = np.all(img == (0, 0, 255), axis=-1).sum()
    assert orange > 50 and red > 10


def test_cli_eval_pilot(tmp_path, capsys):
    from edgedrive.cli import main

    out = tmp_path / "ev"
    rc = main(["eval", "pilot", "--model", "expert", "--world", "oval", "--laps", "1",
               "--jobs", "1", "--out", str(out)])  # fmt: skip
    assert rc == 0
    assert "expert: 1/1 laps without take-over, 0 interventions, autonomy 100.0%" in (
        capsys.readouterr().out
    )
    assert json.loads((out / "report.json").read_text())["meta"]["laps"] == 1
    rc = main(["eval", "pilot", "--model", "expert", "--world", "oval", "--take-over", "0.1",
               "--hand-back", "0.2", "--out", str(tmp_path / "bad")])  # fmt: skip
    assert rc == 1
    assert "hand_back_m" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
