"""End to end: `demo pilot --quick` — human demonstrations, training, INT8, DAgger, the Donkey
write-up's recipe (resnet18) and the closed loop, on tiny data."""

import json

import pytest

pytest.importorskip("torch")


@pytest.mark.slow
def test_quick_pilot_demo_runs_every_stage(tmp_path):
    from edgedrive.data.dataset import Dataset
    from edgedrive.pipelines.pilot_demo import PILOT_QUICK, run_pilot_demo

    out = tmp_path / "demo_pilot"
    summary = run_pilot_demo(out, plan=PILOT_QUICK, jobs=1)
    data = json.loads((out / "report.json").read_text())
    assert data["runs"] == json.loads(json.dumps(summary["runs"]))
    assert {r["model"] for r in data["runs"]} >= {"bc", "dagger", "resnet18"}
    for r in data["runs"]:
        assert r["world"] == "oval" and r["condition"] == "dim" and r["held_out"] is True
        assert r["laps_driven"] == 1  # the safety driver brings every run round
        want = (1 - r["interventions"] * 6.0 / r["elapsed_s"]) * 100
        assert r["autonomy_pct"] == pytest.approx(want)
    assert set(data["verdict"]) >= {"bc", "dagger", "resnet18"}
    # DAgger: iteration 0 is the BC pilot, iteration 1 added expert-labelled frames that the
    # pilot visited, as a dataset of their own.
    rows = data["dagger"]
    assert [r["iteration"] for r in rows] == [0, 1] and rows[1]["frames_added"] > 0
    ds = Dataset.open(out / "dagger" / "data" / "dagger1")
    assert len(ds) == rows[1]["frames_added"]
    assert {s.provenance["dagger_iteration"] for s in ds} == {1}
    # The Donkey write-up's split is by frame (its leak), the demo's by session.
    leaky_ds = Dataset.open(out / "dataset_leaky")
    assert len(leaky_ds.sessions()) == len(leaky_ds)
    assert set(Dataset.open(out / "dataset").sessions().values()) == {"train", "val"}
    for f in (
        "report.md",
        "bc/model.pt",
        "bc/bc.onnx",
        "resnet18/resnet18.onnx",
        "eval/report.json",
        "eval/trajectories.png",
        "eval_resnet18/trajectories.png",
        "dagger/dagger.png",
        "worlds/pilot_loop.yaml",
    ):
        assert (out / f).is_file(), f
    report = (out / "report.md").read_text()
    assert report.index("Smoke run") < report.index("## Closed loop")
    assert "| 1 | " in report  # the DAgger table's iteration 1
    assert set(data["timings_s"]) >= {"record_s", "train_s", "dagger_s", "resnet18_s", "eval_s"}
