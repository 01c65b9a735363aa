"""``--view`` on ``edgedrive up``: the view_bridge node joins the launched set, set from the
profile (its camera, world, remaps); a real ``up line --view`` serves the simulated drive, the
line follower's estimate included, to a Foxglove client on 127.0.0.1, and closes with it.

The launch test waits on states (messages decoded, lines printed), never on tuned sleeps.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time

import pytest
import yaml

from edgedrive.cli import main
from edgedrive.config import ConfigError
from edgedrive.ros.launch import load_profile, with_view

SERVING = re.compile(r"\[view_bridge\] edgedrive view: serving ws://127\.0\.0\.1:(\d+)")


def _shown(capsys, *args: str) -> dict:
    assert main(["up", "--show", *args]) == 0
    return yaml.safe_load(capsys.readouterr().out)


def _view_node(profile: dict) -> dict:
    (node,) = [n for n in profile["nodes"] if n["node"] == "view_bridge"]
    return node


def test_up_show_view_lists_the_bridge_with_the_default_address(capsys):
    plain = _shown(capsys, "line")
    assert not [n for n in plain["nodes"] if n["node"] == "view_bridge"]
    shown = _shown(capsys, "line", "--view")
    assert [n["name"] for n in shown["nodes"]] == ["sim", "line_follower", "view_bridge"]
    node = _view_node(shown)
    assert node["parameters"]["host"] == "127.0.0.1" and node["parameters"]["port"] == 8765
    assert node["parameters"]["world"] == "oval"  # the sim bridge's world is the map
    assert shown["use_sim_time"] is True  # the bridge runs on the simulator's clock too
    # The flags and -p reach it; the profile itself stays valid.
    shown = _shown(
        capsys, "line", "--view", "--view-port", "0", "-p", "view_bridge.jpeg_quality:=50"
    )
    assert _view_node(shown)["parameters"]["port"] == 0
    assert _view_node(shown)["parameters"]["jpeg_quality"] == 50


def test_the_bridge_reads_what_the_profile_remaps(capsys):
    node = _view_node(_shown(capsys, "tb4-line", "--view"))
    # The camera the follower reads; the commands into and out of the collision monitor.
    assert node["remap"] == {
        "image_raw": "/oakd/rgb/preview/image_raw",
        "scan": "/scan",
        "cmd_vel_in": "/line_follower/cmd_vel",
        "cmd_vel": "/cmd_vel",
    }
    assert node["parameters"]["camera"] == "oakd_preview"
    assert node["parameters"]["collision_profile"] == "front_sector"
    node = _view_node(_shown(capsys, "signs", "--view"))
    assert node["parameters"]["scenario"] == "sign_course"  # its world is the map


def test_view_flags_need_view_and_a_second_bridge_is_refused(capsys):
    assert main(["up", "--show", "line", "--view-port", "9000"]) == 1
    assert "--view-host and --view-port go with --view" in capsys.readouterr().err
    _, profile = load_profile("line")
    twice = with_view(profile, "127.0.0.1", 8765)
    with pytest.raises(ConfigError, match="already runs view_bridge"):
        with_view(twice, "127.0.0.1", 8766)
    assert main(["up", "line", "--view", "--install-service", "--dry-run"]) == 1
    assert "not a boot service" in capsys.readouterr().err


@pytest.mark.ros
@pytest.mark.slow
def test_up_line_view_serves_the_drive_and_the_line_estimate():
    pytest.importorskip("foxglove")
    from ros_support import node_env
    from view_support import ViewClient

    cmd = [sys.executable, "-m", "edgedrive.cli", "up", "line", "--view", "--view-port", "0"]
    proc = subprocess.Popen(
        cmd, env=node_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )  # fmt: skip
    lines: list[str] = []
    served = threading.Event()

    def read() -> None:
        for line in proc.stdout:
            lines.append(line)
            if SERVING.search(line):
                served.set()

    drain = threading.Thread(target=read, daemon=True)
    drain.start()
    try:
        # Bounded: an up that never starts the bridge, or ends, fails here.
        end = time.monotonic() + 120
        while not served.wait(0.2) and proc.poll() is None and time.monotonic() < end:
            pass
        assert served.is_set(), "".join(lines)
        port = int(next(SERVING.search(ln) for ln in lines if SERVING.search(ln)).group(1))
        client = ViewClient(port)

        def estimated(c: ViewClient) -> bool:
            line = c.messages["/camera/line"]
            drive = all(len(c.messages[t]) >= 3 for t in ("/camera/image", "/odom", "/map"))
            return drive and any(t.text.startswith("line ") for msg in line for t in msg.texts)

        assert client.wait_for(estimated, 240), (
            {t: len(v) for t, v in client.messages.items()},
            "".join(lines),
        )
        msg = next(m for m in client.messages["/camera/line"] if m.circles and m.texts)
        assert 160 <= msg.circles[-1].position.y <= 384  # in the originbot frame's crop
        static = [e for s in client.messages["/map"] for e in s.entities if e.id == "map/static"]
        assert static and static[0].metadata[0].value == "oval"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0, "".join(lines)
        assert client.wait_for(lambda c: c.closed, 20), "the view outlived up"
        drain.join(timeout=20)
        # The launcher's last table: the bridge stopped cleanly with the others.
        assert re.search(r"view_bridge +view_bridge +pid \d+ +exited 0", "".join(lines)), lines
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_drive_view_serves_each_step_of_the_drive_page_s_simulator():
    """drive --view's source: every step's frame reaches the client, with the command the
    drive loop chose on it (a differential robot's Twist), in lock-step with the client."""
    pytest.importorskip("foxglove")
    from edgedrive.types import CarCommand
    from edgedrive.view.drive import ViewedSimSource
    from edgedrive.view.server import ViewServer
    from view_support import ViewClient

    with ViewServer(port=0) as server:
        source = ViewedSimSource("oval", "originbot", "donkey_160x120", server=server)
        client = ViewClient(server.port)
        try:
            want = ("camera", "cmd_in", "odom")
            ok = client.wait_for(lambda c: all(source.view.channels.wanted(k) for k in want), 30)
            assert ok, client.topics()
            source.first()
            steps = 6
            for i in range(steps):
                source.step(CarCommand(steering=0.2, throttle=0.5))
                n = i + 1
                assert client.wait_for(lambda c, n=n: len(c.messages["/camera/image"]) >= n, 30)
            assert client.wait_for(lambda c: len(c.messages["/cmd_vel/in"]) >= steps, 30)
            twist = source.command(CarCommand(steering=0.2, throttle=0.5))
            got = client.messages["/cmd_vel/in"][-1]
            assert got["linear_x"] == pytest.approx(twist.linear_x)
            assert got["angular_z"] == pytest.approx(twist.angular_z)
            assert len(client.messages["/camera/image"]) == steps  # one per step, none extra
        finally:
            source.close()
            client.close()


def test_drive_view_with_ros_points_to_edgedrive_view(capsys):
    pytest.importorskip("starlette")
    assert main(["drive", "--ros", "--view"]) == 1
    assert "run `edgedrive view` beside this" in capsys.readouterr().err
