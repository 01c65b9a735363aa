"""End to end: the quick signs demo (simulator data, short training, ONNX, scenarios, report)."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow
def test_quick_signs_demo(tmp_path):
    from edgedrive.pipelines.signs_demo import QUICK_MAX_TRAIN_S, QUICK_STEPS, run_signs_demo

    s = run_signs_demo(tmp_path / "demo", quick=True, jobs=1, seed=0)
    out = tmp_path / "demo"
    for name in ("report.md", "results.json", "detector.onnx", "confusion_test.png", "course.png"):
        assert (out / name).is_file(), name
    assert (out / "yolo" / "data.yaml").is_file()
    saved = json.loads((out / "results.json").read_text())
    assert saved["summary"] == json.loads(json.dumps(s["summary"]))
    test = s["detection_test"]
    assert test["n_images"] == s["data"]["samples"]["test"] > 0
    assert set(test["per_class"]) >= {"stop", "left_turn"}
    # Scenarios ran with both detectors; the oracle, a perfect detector, passes them all.
    assert s["summary"]["oracle"]["passed"] == s["summary"]["oracle"]["scenarios"] == 4
    assert s["summary"]["onnx"]["scenarios"] == 4
    assert s["detector_latency_ms"]["frames"] > 100
    # The obstacle scenario needs no detector: it passes with the short-trained model too.
    obst = next(r for r in s["scenarios"]["onnx"] if r["name"] == "static_obstacle")
    assert obst["passed"] and obst["collisions"] == 0
    text = (out / "report.md").read_text()
    assert "mAP50" in text and "sign_course" in text
    # Trained to a step budget, which the results and the report state (a wall-clock cap that
    # cut it short would be named in both).
    budget = s["training"]["budget"]
    assert (budget["box_steps"], budget["classifier_steps"]) == QUICK_STEPS
    assert budget["time_budget_s"] is None and budget["max_train_s"] == QUICK_MAX_TRAIN_S
    if not budget["capped_stages"]:
        assert s["training"]["steps"] == QUICK_STEPS[0]
        assert s["training"]["classifier"]["steps"] == QUICK_STEPS[1]
    assert f"of a budget of {QUICK_STEPS[0]} / {QUICK_STEPS[1]} steps" in text
    assert ("WALL-CLOCK CAP" in text) == bool(budget["capped_stages"])
