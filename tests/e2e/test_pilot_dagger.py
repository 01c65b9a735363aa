"""DAgger: rollouts of the pilot labelled by the expert, aggregated, retrained, evaluated."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from edgedrive.data.dataset import Dataset
from edgedrive.errors import UserError
from edgedrive.pipelines.dagger import DaggerPlan, collect, run_dagger
from edgedrive.sim.expert import PurePursuitExpert
from edgedrive.sim.robots import load_robot
from edgedrive.sim.world import load_world
from pilot_models import line_pilot

PLAN = DaggerPlan(
    iterations=2,
    rollout_worlds=("oval",),
    rollout_conditions=("nominal", "dim"),
    rollout_seeds=(5,),
    rollout_laps=1,
    every=4,
    eval_worlds=("oval",),
    eval_conditions=("bright",),
    eval_laps=1,
)


def test_collect_labels_the_pilots_states_with_the_experts_commands(tmp_path):
    model = line_pilot(tmp_path / "line.onnx", throttle=0.12, gain=3.0)
    ds_dir, rollouts = collect(str(model), 3, tmp_path / "d3", PLAN)
    ds = Dataset.open(ds_dir)
    assert ds.task.value == "drive"
    assert len(ds) == sum(r.frames for r in rollouts) > 0
    assert {s.split for s in ds} == {"train"}  # val stays the human's sessions
    assert {s.session for s in ds} == {"dagger3_oval_nominal_s5", "dagger3_oval_dim_s5"}
    prov = [s.provenance for s in ds]
    assert {p["dagger_iteration"] for p in prov} == {3}
    assert {p["source"] for p in prov} == {"dagger"}
    # The crude pilot drifts, so some frames were driven by the expert after a take-over and
    # some by the pilot; every one carries the expert's label.
    assert {p["driver"] for p in prov} <= {"pilot", "expert"}
    assert "pilot" in {p["driver"] for p in prov}
    # Labels are the expert's: pure pursuit's throttle is its speed over the max speed, and
    # on the oval the speed is curvature-limited, never the pilot's constant 0.12.
    robot = load_robot("donkey")
    expert = PurePursuitExpert(load_world("oval").path, robot)
    thr = {round(s.label["throttle"], 6) for s in ds}
    assert max(thr) <= expert.speed / robot.max_speed + 1e-9
    assert 0.12 not in thr
    assert all(abs(s.label["steering"]) <= 1 for s in ds)


def _fakes(tmp_path: Path, calls: list):
    """A trainer that records the data it was given, and an exporter that hands out a crude
    line-following ONNX pilot (stronger each iteration, so the report has something to show)."""

    def trainer(cfg, out_dir):
        calls.append(list(cfg.data))
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        return {"best": {"val_mse": 0.01, "val_steering_mae": 0.05}}

    def exporter(run_dir, onnx_path):
        return line_pilot(Path(onnx_path), throttle=0.12, gain=2.0 + 2.0 * len(calls))

    return trainer, exporter


class _Cfg:
    def __init__(self, data):
        self.data = data

    def model_copy(self, update):
        return _Cfg(update["data"])


def test_run_dagger_aggregates_data_and_reports_each_iteration(tmp_path):
    calls: list = []
    trainer, exporter = _fakes(tmp_path, calls)
    base = tmp_path / "demos"
    base.mkdir()
    s = run_dagger(
        [base], _Cfg([]), tmp_path / "out", PLAN, trainer=trainer, exporter=exporter,
        train_conditions=("nominal", "dim"), progress=False,
    )  # fmt: skip
    # Iteration 0 trains on the demonstrations; each later one on those plus every DAgger set.
    assert calls == [
        [str(base)],
        [str(base), str(tmp_path / "out/data/dagger1")],
        [str(base), str(tmp_path / "out/data/dagger1"), str(tmp_path / "out/data/dagger2")],
    ]
    rows = s["iterations"]
    assert [r["iteration"] for r in rows] == [0, 1, 2]
    assert rows[0]["frames_added"] == 0 and rows[1]["frames_added"] > 0
    for r in rows:
        assert math.isfinite(r["autonomy_pct"]) and math.isfinite(r["cte_mean_cm"])
        assert r["laps_target"] == 1
    saved = json.loads((tmp_path / "out" / "dagger.json").read_text())
    assert saved["iterations"][2]["datasets"][-1].endswith("dagger2")
    table = (tmp_path / "out" / "dagger.md").read_text()
    assert table.count("\n| ") == 3 and "0 (BC)" in table
    assert (tmp_path / "out" / "dagger.png").stat().st_size > 1000
    # The evaluation knows which conditions were trained on: bright was not.
    ev = json.loads((tmp_path / "out" / "iter2" / "eval" / "report.json").read_text())
    assert ev["runs"][0]["held_out"] is True and ev["runs"][0]["model"] == "dagger2"


def test_initial_model_skips_the_first_training(tmp_path):
    calls: list = []
    trainer, exporter = _fakes(tmp_path, calls)
    first = line_pilot(tmp_path / "given.onnx", throttle=0.12, gain=3.0)
    before = first.read_bytes()
    plan = DaggerPlan(**{**PLAN.__dict__, "iterations": 1, "rollout_conditions": ("nominal",)})
    s = run_dagger(
        [], _Cfg([]), tmp_path / "out", plan, trainer=trainer, exporter=exporter,
        initial_model=first, progress=False,
    )  # fmt: skip
    assert calls == [[str(tmp_path / "out/data/dagger1")]]
    assert s["iterations"][0]["model"] == str(first)
    assert first.read_bytes() == before  # the user's file is not stamped


def test_bad_plans_are_refused(tmp_path):
    with pytest.raises(UserError, match="iterations"):
        DaggerPlan(iterations=-1)
    with pytest.raises(UserError, match="rollout"):
        DaggerPlan(rollout_seeds=())
    with pytest.raises(UserError, match="demonstrations"):
        run_dagger([], _Cfg([]), tmp_path / "o", PLAN, progress=False)
    shutil.rmtree(tmp_path / "o", ignore_errors=True)


def test_cli_dagger_with_a_given_model_and_no_iterations(tmp_path, capsys):
    from edgedrive.cli import main

    model = line_pilot(tmp_path / "line.onnx", throttle=0.12, gain=3.0)
    out = tmp_path / "dg"
    rc = main(["train", "pilot-dagger", "--model", str(model), "--iterations", "0",
               "--eval-world", "oval", "--eval-laps", "1", "--jobs", "1", "--out", str(out)])  # fmt: skip
    assert rc == 0
    assert "iteration 0: autonomy" in capsys.readouterr().out
    rows = json.loads((out / "dagger.json").read_text())["iterations"]
    assert len(rows) == 1 and rows[0]["model"] == str(model)
