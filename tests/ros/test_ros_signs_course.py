"""Signs over ROS 2, end to end: ``edgedrive up signs`` drives the sign course in lock-step.

The built-in ``signs`` profile runs the sim bridge (with the sign-truth oracle), the sign
controller and the collision monitor as separate processes over DDS. The course must give the
same sign actions in the same order as the in-process scenario runner, every one right, with
no collision; the static obstacle scenario must stop the robot short of the box and drive on
once it has moved away. Each run ends with every node stopped by SIGINT and exiting 0.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import pytest

from edgedrive.eval.sign_scenarios import course_scenario, match_events, obstacle_scenario
from edgedrive.eval.sign_scenarios import run_scenario as run_in_process
from edgedrive.ros.launch import Launcher, load_profile
from ros_support import node_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]

WALL_LIMIT_S = 300.0


def _run_profile(tmp_path: Path, scenario: str, max_sim_time: float) -> tuple[dict, dict, str]:
    """``up signs`` with ``scenario`` until the bridge's summary appears, then stopped."""
    _, profile = load_profile("signs")
    sim_summary, ctrl_summary = tmp_path / "sim.json", tmp_path / "controller.json"
    nodes = {n.name: n for n in profile.nodes}
    nodes["sim"].parameters.update(
        scenario=scenario, max_sim_time=max_sim_time, summary_file=str(sim_summary)
    )
    nodes["sign_controller"].parameters["summary_file"] = str(ctrl_summary)

    class Log:  # the launcher's prefixed node output, kept for the failure message
        def __init__(self) -> None:
            self.lines: list[str] = []

        def write(self, text: str) -> None:
            self.lines.append(text)

        def flush(self) -> None:
            pass

    log, stop, stopped = Log(), threading.Event(), []
    launcher = Launcher(profile, env=node_env(), out=log, stop_robot=stopped.append)  # type: ignore[arg-type]

    def watch() -> None:
        t0 = time.monotonic()
        while not sim_summary.exists() and time.monotonic() - t0 < WALL_LIMIT_S:
            time.sleep(0.5)
        stop.set()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    status = launcher.run(stop)
    watcher.join()
    text = "".join(log.lines)
    assert status == 0 and not stopped, text[-4000:]
    assert [r.exit_code for r in launcher.running] == [0, 0, 0], text[-4000:]
    assert sim_summary.exists() and ctrl_summary.exists(), text[-4000:]
    return json.loads(sim_summary.read_text()), json.loads(ctrl_summary.read_text()), text


def test_the_sign_course_over_dds_acts_on_every_sign_as_the_in_process_run(tmp_path):
    sc = course_scenario()
    local = run_in_process(sc)
    assert local.passed, local.to_dict()
    # The in-process run ends 1.5 s after driving on from the stop sign; over DDS a little
    # longer, for the drift below.
    sim, ctrl, text = _run_profile(tmp_path, sc.name, local.time_s + 5.0)
    acted = [e["sign"] for e in ctrl["events"]]
    assert acted == [e["sign"] for e in local.events], (acted, text[-3000:])
    assert match_events(sc.expected_signs, acted) == (len(sc.expected_signs), 0, 0)
    assert sim["collisions"] == 0 and sim["lockstep_timeouts"] == 0, sim
    assert sim["checkpoints_passed"] == sim["checkpoints_total"] == len(sc.checkpoints), sim
    # The stop sign: still for its hold time, then on (the sign post ahead then holds it).
    stop = next(e for e in ctrl["events"] if e["sign"] == "stop")
    halt = next((h for h in sim["halts"] if abs(h[0] - stop["time"]) < 0.1), None)
    assert halt is not None and halt[1] is not None and halt[1] - halt[0] >= 2.9, sim["halts"]
    # Not step for step: stamps cross DDS in whole ns (a timer that ends exactly on a step, a
    # 3 s hold is 90 steps, can end one step apart), and /clock, odometry and the monitor's
    # state are other topics than the detections, whose order against them may vary from run
    # to run; the drive drifts from there. Measured: the same actions, 1.3-1.6 s apart at most.
    t_ros = [e["time"] for e in ctrl["events"]]
    t_local = [e["time"] for e in local.events]
    drift = max(abs(a - b) for a, b in zip(t_ros, t_local, strict=True))
    assert drift < 3.0, (t_ros, t_local)
    print(json.dumps({"over_ros": sim, "events": ctrl["events"], "max_event_drift_s": drift}))


def test_the_robot_stops_for_the_obstacle_and_drives_on_once_it_has_gone(tmp_path):
    sc = obstacle_scenario()
    sim, ctrl, _ = _run_profile(tmp_path, sc.name, sc.duration_s)
    leave_at = sc.world.obstacles[0].motion.start_time
    assert sim["collisions"] == 0, sim
    assert sim["lockstep_timeouts"] == 0, sim
    # Held before the box moved, until after it started moving; then on past its place.
    halts = [(a, b) for a, b in sim["halts"] if a < leave_at and (b is None or b > leave_at)]
    assert len(halts) == 1 and halts[0][1] is not None, sim["halts"]
    assert halts[0][1] - halts[0][0] > 3.0, sim["halts"]
    assert sim["checkpoints_passed"] == 1, sim  # past the box's place: it drove on
    assert sim["min_clearance_m"] is not None and 0.0 < sim["min_clearance_m"] < 0.5, sim
    local = run_in_process(sc)
    assert local.passed, local.to_dict()
    assert not ctrl["events"], ctrl  # no sign in this world


def test_the_signs_profiles_load():
    for name in ("signs", "signs-detector"):
        _, profile = load_profile(name)
        assert [n.node for n in profile.nodes][-2:] == ["sign_controller", "collision_monitor"]
        assert profile.use_sim_time
    assert os.path.basename(str(load_profile("signs")[0])) == "signs"
