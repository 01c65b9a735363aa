"""Closed-loop line following in the simulator: the controllers and the evaluation harness."""

import json
import math

import pytest

from edgedrive.control.line import load_line_controller
from edgedrive.eval.line_eval import evaluate, run_line_eval
from edgedrive.perception.line import LineEstimate


def test_pursuit_steers_towards_the_point_and_stops_when_lost():
    ctrl = load_line_controller("pursuit")
    # A point right of centre on the middle row: turn right (angular.z < 0).
    right = ctrl.step(LineEstimate(700.0, 272.0, 1.0, False), 0.0)
    assert right.angular_z < 0 and right.linear_x > 0
    ctrl.reset()
    left = ctrl.step(LineEstimate(260.0, 272.0, 1.0, False), 0.0)
    assert left.angular_z > 0
    for k in range(1, 8):
        cmd = ctrl.step(LineEstimate.lost_estimate(), k / 30)
    assert (cmd.linear_x, cmd.angular_z) == (0.0, 0.0)


def test_pursuit_arc_passes_through_the_floor_point():
    ctrl = load_line_controller("pursuit")
    x, y = ctrl.floor_point(700.0, 272.0)
    assert x > 0.3 and y < 0
    cmd = ctrl.step(LineEstimate(700.0, 272.0, 1.0, False), 0.0)
    # Once the rate limits have settled the arc's curvature w/v is 2y/d^2 (no damping term on a
    # steady point).
    for k in range(1, 60):
        cmd = ctrl.step(LineEstimate(700.0, 272.0, 1.0, False), k / 30)
    assert cmd.angular_z / cmd.linear_x == pytest.approx(2 * y / (x * x + y * y), rel=1e-3)


def test_threshold_baseline_with_pursuit_laps_the_oval():
    r = run_line_eval("oval", "threshold", "nominal", controller="pursuit", laps=1)
    assert r.laps_completed == 1
    assert r.off_track_events == 0 and r.stop_events == 0
    assert r.mean_cross_track_error_m < 0.03
    assert r.held_out is False  # the baseline is tuned on nominal light
    assert r.perception_fps > 0 and r.frames > 100


def test_a_blind_detector_fails_laps_and_is_counted(tmp_path):
    # Far too low a threshold sees nothing: the controller stops, the lap fails by stall.
    r = run_line_eval(
        "oval",
        "threshold",
        "nominal",
        controller="pursuit",
        laps=2,
        threshold=1.0,
        stall_timeout_s=1.0,
    )
    assert r.laps_completed == 0
    assert r.stop_events == 2
    assert r.lost_frames == r.frames


def test_evaluate_writes_results_json(tmp_path):
    evaluate(
        ["oval"],
        ["threshold"],
        ["nominal"],
        ["originbot_x3"],
        tmp_path,
        laps=1,
        progress=False,
    )
    data = json.loads((tmp_path / "results.json").read_text())
    run = data["runs"][0]
    for key in (
        "world",
        "condition",
        "controller",
        "model",
        "held_out",
        "laps_attempted",
        "laps_completed",
        "mean_cross_track_error_m",
        "max_cross_track_error_m",
        "mean_lap_time_s",
        "off_track_events",
        "perception_fps",
    ):
        assert key in run
    assert (
        run["world"] == "oval"
        and run["controller"] == "originbot_x3"
        and run["model"] == "threshold"
    )
    assert math.isfinite(run["mean_cross_track_error_m"])
    assert (tmp_path / "trajectories.png").stat().st_size > 0
    assert list(tmp_path.glob("camera_*.gif"))
