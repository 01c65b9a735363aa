"""``edgedrive demo --world``: the line demo records, trains and drives on the user's world."""

from __future__ import annotations

import shutil

import pytest

from edgedrive.cli import main
from edgedrive.sim.world import builtin_world_path


@pytest.fixture
def captured(monkeypatch):
    import edgedrive.pipelines.line_demo as line_demo

    plans = []
    monkeypatch.setattr(line_demo, "run_demo", lambda out, plan, jobs, seed: plans.append(plan))
    return plans


def test_a_world_file_is_trained_and_driven_on(tmp_path, captured):
    mine = tmp_path / "floor" / "my_track.yaml"
    mine.parent.mkdir()
    shutil.copy(builtin_world_path("oval"), mine)
    assert main(["demo", "--quick", "--world", str(mine), "--out", str(tmp_path / "d")]) == 0
    (plan,) = captured
    assert plan.train_worlds == (str(mine),) and plan.eval_world == str(mine)
    assert main(["demo", "--world", f"{mine},oval", "--eval-world", "test_track"]) == 0
    assert captured[1].train_worlds == (str(mine), "oval")
    assert captured[1].eval_world == "test_track"


def test_a_missing_world_fails_before_anything_runs(tmp_path, captured, capsys):
    assert main(["demo", "--world", str(tmp_path / "nope.yaml")]) == 2  # a config error
    assert "nope.yaml" in capsys.readouterr().err and captured == []
    assert main(["demo", "signs", "--world", "oval"]) == 1
    assert "for the line demo" in capsys.readouterr().err
