"""demo's report.md: a smoke run (--quick) says so at the top; the measured run does not."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pytest

from edgedrive.pipelines.line_demo import QUICK, DemoPlan, write_report


def summary(plan: DemoPlan) -> dict:
    run = {
        "condition": "dim",
        "model": "model.int8.onnx",
        "held_out": True,
        "laps_completed": 0,
        "laps_attempted": 1,
        "mean_cross_track_error_m": 0.05,
        "max_cross_track_error_m": 0.15,
        "mean_lap_time_s": None,
        "off_track_events": 1,
        "stop_events": 0,
        "perception_fps": 900.0,
    }
    return {
        "runs": [run],
        "int8": {"passed": True, "n_gate": 10, "mean_px": 0.3, "p95_px": 0.6, "n_calibration": 20},
        "timings_s": dict.fromkeys(
            ("record_s", "dataset_s", "train_s", "export_s", "eval_s", "total_s"), 1.0
        ),
        "offline": {
            "best_epoch": 2,
            "val_mean_px": 30.0,
            "val_p95_px": 80.0,
            "val_x_p95_px": 70.0,
            "train_images_per_s": 100.0,
            "loss": "smooth_l1",
        },
        "dataset": {"samples": 60, "skipped": {}, "excluded": {}, "val_sessions": ["oval_warm"]},
        "recordings": [{}, {}],
        "machine": {"cpu_count": 2},
        "plan": asdict(plan),
    }


@pytest.mark.parametrize(("plan", "smoke"), [(QUICK, True), (DemoPlan(), False)])
def test_the_quick_report_says_it_is_a_smoke_run(tmp_path: Path, plan: DemoPlan, smoke: bool):
    (tmp_path / "eval").mkdir()
    text = write_report(tmp_path, summary(plan), {}, "| latency |").read_text()
    head = text.split("## ", 1)[0]
    assert ("Smoke run" in head and "not\n> the claim" in head) is smoke
    assert "NOT met" in text  # the figure is still shown, after the warning
