"""`edgedrive up`: profiles validated; nodes started, watched, stopped; a dead node stops the robot."""

from __future__ import annotations

import io
import os
import threading
import time
from pathlib import Path

import pytest

from edgedrive.config import ConfigError
from edgedrive.ros.launch import Launcher, LaunchProfile, load_profile, node_command
from ros_support import node_env

TESTS = str(Path(__file__).parent)


def _profile(nodes: list[dict], **kw) -> LaunchProfile:
    return LaunchProfile.model_validate({"nodes": nodes, "grace_s": 5.0, **kw})


def test_profile_errors_name_the_field(tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("nodes:\n  - name: a\n    node: x:Y\n    parmeters: {}\n")
    with pytest.raises(ConfigError, match=r"p\.yaml.*parmeters"):
        load_profile(bad)
    bad.write_text("nodes:\n  - {name: a, node: 'x:Y'}\n  - {name: a, node: 'x:Z'}\n")
    with pytest.raises(ConfigError, match="repeated: a"):
        load_profile(bad)
    with pytest.raises(ConfigError, match="no such launch profile"):
        load_profile("no_such_profile")


def test_node_command_carries_name_remaps_and_sim_time(tmp_path):
    spec = _profile([{"name": "lf", "node": "m:C", "remap": {"image_raw": "/cam/image"}}]).nodes[0]
    cmd = node_command(spec, tmp_path / "lf.yaml", use_sim_time=True)
    text = " ".join(cmd)
    assert "-m edgedrive.cli node m:C --ros-args -r __node:=lf" in text
    assert "-r image_raw:=/cam/image" in text and "-p use_sim_time:=true" in text


def _launcher(nodes: list[dict], stopped: list[str]) -> tuple[Launcher, io.StringIO]:
    out = io.StringIO()
    env = node_env(PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]))
    launcher = Launcher(_profile(nodes), env=env, out=out, stop_robot=stopped.append)
    return launcher, out


@pytest.mark.ros
def test_a_dead_node_is_reported_and_the_robot_stopped():
    stopped: list[str] = []
    launcher, out = _launcher(
        [
            {"name": "talker", "node": "ros_test_nodes:Talker", "parameters": {"speed": 0.3}},
            {"name": "crasher", "node": "ros_test_nodes:Crasher", "parameters": {"after_s": 1.0}},
        ],
        stopped,
    )
    t0 = time.monotonic()
    status = launcher.run(threading.Event())
    text = out.getvalue()
    assert status == 1, text
    assert stopped == ["/cmd_vel"], text
    assert "crasher exited with 1: stopping the robot" in text
    assert "[talker] talker up, speed 0.3" in text  # the parameter file reached the node
    assert "a bug in a callback" in text  # the crash's traceback, prefixed by its node
    codes = {r.spec.name: r.exit_code for r in launcher.running}
    assert codes == {"talker": 0, "crasher": 1}, text  # the talker stopped cleanly on SIGINT
    assert time.monotonic() - t0 < 30


@pytest.mark.ros
def test_stop_asks_every_node_to_stop_and_each_exits_0():
    stopped: list[str] = []
    launcher, out = _launcher([{"name": "talker", "node": "ros_test_nodes:Talker"}], stopped)
    stop = threading.Event()
    threading.Timer(4.0, stop.set).start()
    status = launcher.run(stop)
    assert status == 0 and stopped == [], out.getvalue()
    assert [r.exit_code for r in launcher.running] == [0], out.getvalue()
