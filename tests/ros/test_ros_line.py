"""Line following over ROS 2: the sim bridge and the line follower as processes, in lock-step."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from edgedrive.eval.line_eval import run_line_eval, tuned_threshold
from ros_support import start_node, stop_node

pytestmark = [pytest.mark.ros, pytest.mark.slow]

WORLD, CONDITION, CONTROLLER, SEED = "oval", "nominal", "pursuit", 0


def test_three_laps_over_dds_match_the_in_process_eval(tmp_path: Path):
    threshold = tuned_threshold(WORLD, SEED)
    summary = tmp_path / "summary.json"
    sim = start_node(
        "sim_bridge",
        f"world:={WORLD}",
        f"condition:={CONDITION}",
        f"seed:={SEED}",
        "render_crop_only:=true",
        "laps:=3",
        f"summary_file:={summary}",
    )
    follower = start_node(
        "line_follower",
        "model:=threshold",
        f"threshold:={threshold}",
        f"controller:={CONTROLLER}",
        "image_qos:=reliable",
    )
    t0 = time.monotonic()
    while not summary.exists() and time.monotonic() - t0 < 400:
        if sim.poll() is not None or follower.poll() is not None:
            break
        time.sleep(0.5)
    sim_code, sim_out = stop_node(sim)
    follower_code, follower_out = stop_node(follower)
    assert summary.exists(), (
        f"no summary after {time.monotonic() - t0:.0f} s:\n{sim_out}\n{follower_out}"
    )
    over_ros = json.loads(summary.read_text())
    assert sim_code == 0 and follower_code == 0, f"{sim_out}\n{follower_out}"
    assert over_ros["laps"] >= 3
    assert over_ros["lockstep_timeouts"] == 0, over_ros

    local = run_line_eval(
        WORLD, "threshold", CONDITION, CONTROLLER, laps=3, seed=SEED, threshold=threshold
    )
    assert local.laps_completed == 3
    diff = abs(over_ros["mean_abs_cross_track_error_m"] - local.mean_cross_track_error_m)
    assert diff < 0.01, (over_ros, local.mean_cross_track_error_m)
    print(
        json.dumps({"over_ros": over_ros, "in_process_mean_cte_m": local.mean_cross_track_error_m})
    )
