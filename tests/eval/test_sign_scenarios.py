"""Closed-loop sign scenarios with the oracle detector (the sign course's behaviour, simulated)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edgedrive.control.sign_controller import SignState
from edgedrive.eval.sign_scenarios import (
    COURSE_CHECKPOINTS,
    COURSE_SIGNS,
    OracleDetector,
    Scenario,
    course_scenario,
    crossing_scenario,
    match_events,
    obstacle_scenario,
    run_scenario,
    sign_scenario,
    stale_scan_scenario,
    summarize,
)
from edgedrive.sim.objects import SignTruth
from edgedrive.sim.world import BUILTIN_WORLDS, load_world

TURNS = {"left_turn": 90.0, "left_Uturn": 180.0, "right_turn": -90.0, "right_Uturn": -180.0}
SPEEDS = {"speed_10": 0.1, "speed_20": 0.2, "speed_30": 0.35}
TOP_SPEED = 0.306  # turtlebot4.yaml max_wheel_speed, m/s


def _state_spans(r, name: str) -> list[tuple[int, int]]:
    on = np.concatenate([[False], r.trace["state"] == name, [False]]).astype(np.int8)
    e = np.flatnonzero(np.diff(on))
    return list(zip(e[::2], e[1::2], strict=True))


def _truth(cls_id: int, is_label: bool, h: float) -> SignTruth:
    # Seen from the front (a label if tall enough) or from behind (never a label).
    return SignTruth(0, cls_id, "x", (10.0, 10.0, 10.0 + h, 10.0 + h), 1.0, 1.0, 1.0, is_label,
                     0.0, False)  # fmt: skip


def test_oracle_keeps_labels_of_detectable_size():
    dets = OracleDetector(min_height_px=10).from_truth(
        [_truth(8, True, 20), _truth(1, False, 30), _truth(2, True, 6)]
    )
    assert [(d.class_id, d.confidence, d.x2) for d in dets] == [(8, 1.0, 30.0)]
    assert dets[0].label == "stop"


def test_event_matching_counts_wrong_and_missed():
    assert match_events(["a", "b", "c"], ["a", "b", "c"]) == (3, 0, 0)
    assert match_events(["a", "b", "c"], ["a", "x", "c"]) == (2, 1, 1)
    assert match_events(["a", "b"], ["b", "a"]) == (1, 1, 1)
    assert match_events(["a"], []) == (0, 0, 1)


@pytest.mark.parametrize("cls", sorted(TURNS))
def test_turn_signs_turn_by_their_angle(cls):
    r = run_scenario(sign_scenario(cls))
    assert r.passed, r.checks
    assert [e["sign"] for e in r.events] == [cls]
    (i, j), *_ = _state_spans(r, SignState.TURNING.value)
    turned = math.degrees(r.trace["yaw"][j] - r.trace["yaw"][i - 1])
    assert abs(turned - TURNS[cls]) <= 5.0
    # It turns in place near the sign: the pivot is 0.3..0.7 m before the post (at x = 0).
    assert -0.7 <= r.trace["x"][i] <= -0.3
    assert r.collisions == 0


@pytest.mark.parametrize("cls", sorted(SPEEDS))
def test_speed_signs_set_the_cruise_speed(cls):
    r = run_scenario(sign_scenario(cls))
    assert r.passed, r.checks
    cruise = r.trace["t"] > 2.0
    assert np.allclose(r.trace["cmd_v"][cruise & (r.trace["cmd_v"] > 0)], SPEEDS[cls])
    v = r.trace["v"][(r.trace["t"] > 2.0) & (r.trace["t"] < 4.0)]
    assert abs(float(np.median(v)) - min(SPEEDS[cls], TOP_SPEED)) < 0.01


def test_bump_slows_then_resumes():
    r = run_scenario(sign_scenario("bump"))
    assert r.passed, r.checks
    (i, j), *_ = _state_spans(r, SignState.SLOW.value)
    assert abs(float(np.median(r.trace["v"][i + 45 : j])) - 0.05) < 0.005
    assert float(np.max(r.trace["v"][j:])) > 0.15  # back to cruising after the sign


def test_stop_sign_stops_near_the_sign_then_resumes():
    r = run_scenario(sign_scenario("stop"))
    assert r.passed, r.checks
    (i, j), *_ = _state_spans(r, SignState.STOPPED_AT_SIGN.value)
    assert (j - i) / 30.0 >= 2.9
    assert float(np.max(r.trace["v"][i + 15 : j])) < 0.005
    assert -0.8 <= r.trace["x"][i] <= -0.3  # stopped before the post at x = 0
    assert float(np.max(r.trace["v"][j:])) > 0.15


def test_straight_goes_on():
    r = run_scenario(sign_scenario("straight"))
    assert r.passed, r.checks
    assert r.events[0]["action"] == "go"
    assert math.degrees(float(np.ptp(r.trace["yaw"]))) < 3.0
    assert r.trace["x"][-1] > 0.5  # drove past the sign at x = 0


def test_wrong_expectation_is_scored_as_wrong():
    sc = sign_scenario("left_turn")
    sc = Scenario(sc.name, sc.world, sc.start, sc.duration_s, expected_signs=["right_turn"])
    r = run_scenario(sc)
    assert (r.actions_correct, r.actions_wrong, r.actions_missed) == (0, 1, 1)
    assert not r.passed


def test_static_obstacle_stops_the_robot_until_it_leaves():
    r = run_scenario(obstacle_scenario(leave_at_s=10.0))
    assert r.passed, r.checks
    assert r.collisions == 0 and r.min_clearance_m > 0.1
    t, v = r.trace["t"], r.trace["v"]
    assert float(np.max(v[(t > 6.0) & (t < 10.0)])) < 0.002  # held while the box is there
    assert float(np.max(v[t > 12.0])) > 0.15  # and drives on once it has gone
    assert any(x["to"] == "OBSTACLE_HOLD" for x in r.transitions)


def test_moving_obstacle_crosses_without_collision():
    r = run_scenario(crossing_scenario())
    assert r.completed and r.collisions == 0
    assert r.min_clearance_m > 0.05
    assert any(x["to"] == "OBSTACLE_HOLD" for x in r.transitions)


def test_stale_scan_stops_the_robot():
    r = run_scenario(stale_scan_scenario(stale_after_s=3.0))
    assert r.passed, r.checks
    t, v = r.trace["t"], r.trace["v"]
    assert float(np.max(v[(t > 2.0) & (t < 3.0)])) > 0.15
    assert float(np.max(v[t > 4.0])) < 0.002
    assert "source_timeout_s" in r.transitions[-1]["reason"]


def test_a_post_on_the_path_holds_the_robot_and_the_run_ends_stuck():
    sc = sign_scenario("speed_10")
    world = sc.world.model_copy(update={"signs": [sc.world.signs[0].model_copy(update={"y": 0.0})]})
    r = run_scenario(Scenario("post_on_path", world, sc.start, 60.0), stuck_timeout_s=5.0)
    assert r.stuck and not r.passed
    assert r.time_s < 20.0 and r.collisions == 0


def test_course_world_is_builtin():
    assert "signs_route" in BUILTIN_WORLDS
    w = load_world("signs_route")
    assert [s.class_name for s in w.signs] == COURSE_SIGNS
    assert len(COURSE_CHECKPOINTS) == 7


@pytest.mark.slow
def test_sign_course_is_completed():
    r = run_scenario(course_scenario())
    assert r.passed, [c for c in r.checks if not c.ok]
    assert r.checkpoints_passed == r.checkpoints_total == len(COURSE_CHECKPOINTS)
    assert [e["sign"] for e in r.events] == COURSE_SIGNS
    assert r.collisions == 0
    s = summarize([r])
    assert s["courses_completed"] == 1 and s["actions_wrong"] == 0
