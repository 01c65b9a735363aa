"""`edgedrive up line` as shipped follows the line, says so while it runs, and ends with a
verdict (issue 28: it used to lose the line after 25 s and say nothing but a JSON line)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import pytest

from edgedrive.ros.launch import load_profile, show, with_overrides
from ros_support import node_env


def test_overrides_set_a_nodes_parameter_and_name_what_is_wrong():
    from edgedrive.config import ConfigError

    _, profile = load_profile("line")
    got = with_overrides(profile, ["line_follower.threshold:=60", "sim.laps:=2", "sim.world:=oval"])
    params = {n.name: n.parameters for n in got.nodes}
    assert params["line_follower"]["threshold"] == 60 and params["sim"]["laps"] == 2
    assert params["sim"]["world"] == "oval"
    with pytest.raises(ConfigError, match=r"no node 'nope' in the profile \(nodes: sim, line_fo"):
        with_overrides(profile, ["nope.x:=1"])
    with pytest.raises(ConfigError, match="expected NODE.PARAM:=VALUE"):
        with_overrides(profile, ["sim.laps"])
    assert with_overrides(profile, []) is profile


def test_show_prints_the_profile_to_copy():
    text = show("line")
    assert "node: line_follower" in text and "threshold: 45" in text


@pytest.mark.ros
def test_up_line_completes_a_lap_and_reports_it(tmp_path):
    cmd = [sys.executable, "-m", "edgedrive.cli", "up", "line", "-p", "sim.laps:=1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=node_env(), cwd=tmp_path)  # fmt: skip
    lines: list[str] = []
    try:
        deadline = time.monotonic() + 240
        for line in proc.stdout:
            lines.append(line)
            if "run finished" in line or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
        lines += rest.splitlines(keepends=True)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = "".join(lines)
    assert proc.returncode == 0, text[-3000:]
    assert "[status] line_follower: in " in text  # status lines while it runs
    final = re.search(r"\[final\] sim: .*laps (\d+), cross-track mean ([\d.]+) cm", text)
    assert final, text[-3000:]
    assert int(final.group(1)) >= 1 and float(final.group(2)) <= 3.0, final.group(0)
    assert "[final] line_follower: in " in text
