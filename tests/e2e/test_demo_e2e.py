"""End to end: the real pipeline on small data — record, build, train, export, INT8, closed loop."""

import json

import pytest

pytest.importorskip("torch")


@pytest.mark.slow
def test_quick_demo_runs_the_whole_pipeline(tmp_path):
    from edgedrive.pipelines.line_demo import QUICK, run_demo

    out = tmp_path / "demo"
    summary = run_demo(out, plan=QUICK, jobs=2)
    data = json.loads((out / "results.json").read_text())
    assert data["runs"] == json.loads(json.dumps(summary["runs"]))
    models = {r["model"] for r in data["runs"]}
    assert "threshold" in models and any(m.endswith(".onnx") for m in models)
    for r in data["runs"]:
        assert r["world"] == "oval" and r["laps_attempted"] == 1
        assert r["held_out"] is True  # dim was not among the training conditions
    # Every recorded frame is accounted for, and nothing was dropped while recording.
    assert all(rec["dropped"] == 0 for rec in data["recordings"])
    assert data["dataset"]["samples"] > 50
    # The artefacts a user is told about exist.
    for f in (
        "report.md",
        "model/model.pt",
        "model/model.onnx",
        "model/metrics.json",
        "model/loss.png",
        "eval/results.json",
        "eval/trajectories.png",
    ):
        assert (out / f).is_file(), f
    assert data["int8"]["passed"] == (out / "model" / "model.int8.onnx").is_file()
    report = (out / "report.md").read_text()
    assert "Closed loop" in report
    # The quick run says at the top that it is a smoke run, before any figure.
    assert report.index("Smoke run") < report.index("Closed loop")
