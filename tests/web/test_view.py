"""The live view without ROS: the simulator loop's channels reach a Foxglove WebSocket client on
127.0.0.1, each decoded by its advertised schema, and the server goes away with the run."""

from __future__ import annotations

import io
import json
import math
import re
import subprocess
import sys
from contextlib import redirect_stdout
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from edgedrive.errors import UserError  # noqa: E402
from edgedrive.sim.expert import PurePursuitExpert  # noqa: E402
from edgedrive.sim.simulator import Simulator  # noqa: E402
from edgedrive.types import Twist  # noqa: E402
from edgedrive.view.channels import TOPICS, twist_json  # noqa: E402
from edgedrive.view.server import ViewServer, view_warning  # noqa: E402
from edgedrive.view.sim import SimView  # noqa: E402
from view_support import ViewClient  # noqa: E402

STEPS = 24


def _subscribed(view: SimView, client: ViewClient) -> bool:
    """Every channel advertised to the client, and the server has its subscriptions."""
    return len(client.channels) == len(TOPICS) and all(view.channels.wanted(k) for k in TOPICS)


def _drive(world: str = "signs_course", steps: int = STEPS, **sim_kw):
    """A SimView on a free port with a subscribed client; the loop is stepped in lock-step with
    the client (each step's camera frame received before the next), so nothing waits in the
    server's per-client queue and every message sent must arrive."""
    server = ViewServer(port=0).start()
    sim = Simulator(world, **sim_kw)
    view = SimView(sim, server, speed=0)
    client = ViewClient(server.port)
    assert client.wait_for(lambda c: _subscribed(view, c), 30), client.topics()
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    log = []
    for i in range(steps):
        cmd = expert.step(obs, obs.stamp)
        view.step(obs, cmd)
        log.append((obs, cmd))
        assert client.wait_for(lambda c, n=i + 1: len(c.messages["/camera/image"]) >= n, 30)
        obs = sim.step(cmd)
    sent = {TOPICS[k]: n for k, n in view.channels.sent.items()}
    client.wait_for(lambda c: all(len(c.messages[t]) >= n for t, n in sent.items()), 30)
    return server, sim, view, client, log, sent


def test_every_channel_arrives_and_decodes_by_its_schema():
    server, sim, view, client, log, sent = _drive()
    try:
        got = {t: len(client.messages[t]) for t in TOPICS.values()}
        assert got == sent  # exactly what was sent while subscribed: nothing lost, no extra
        for topic in TOPICS.values():
            assert got[topic] >= 1, (topic, got)
        assert got["/camera/image"] == STEPS and got["/cmd_vel/in"] == STEPS
        names = client.topics()
        assert names["/camera/image"] == "foxglove.CompressedImage"
        assert names["/scan"] == "foxglove.LaserScan"
        assert names["/map"] == "foxglove.SceneUpdate"
        assert names["/cmd_vel/out"] == "edgedrive.Twist"

        # The camera frame is the simulator's frame, as JPEG.
        last_obs, last_cmd = log[-1]
        frame = client.messages["/camera/image"][-1]
        assert frame.format == "jpeg"
        pixels = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR)
        assert pixels.shape == last_obs.image.data.shape
        diff = np.abs(pixels.astype(int) - last_obs.image.data.astype(int)).mean()
        assert diff < 6, diff  # JPEG quality 80

        # The crop band on its rows, the line point moved into frame pixels.
        ann = client.messages["/camera/line"][-1]
        top, bottom = sim.crop_rows
        assert sorted({p.y for p in ann.points[0].points}) == [top, bottom]
        truth = last_obs.truth
        assert truth.line_visible
        c = ann.circles[0].position
        assert (c.x, c.y) == pytest.approx((truth.line_x_px, truth.line_y_px + top), abs=1e-3)

        # Odometry and the command of the same step.
        odom = client.messages["/odom"][-1]
        assert odom.pose.position.x == pytest.approx(last_obs.odom.pose.x)
        assert odom.pose.position.y == pytest.approx(last_obs.odom.pose.y)
        cmd_in = client.messages["/cmd_vel/in"][-1]
        assert cmd_in["linear_x"] == pytest.approx(last_cmd.linear_x)
        assert cmd_in["angular_z"] == pytest.approx(last_cmd.angular_z)
        tf = client.messages["/tf"][-1]
        assert [(t.parent_frame_id, t.child_frame_id) for t in tf.transforms] == [
            ("map", "base_link"),
            ("base_link", sim.lidar_spec.frame_id),
        ]

        # Scans as the lidar sent them: one per lidar period.
        scans = [o.scan for o, _ in log if o.scan is not None]
        assert got["/scan"] == len(scans)
        assert len(client.messages["/scan"][-1].ranges) == len(scans[-1].ranges)

        # The path grows, the monitor's zones are the profile's, its state is advisory.
        assert len(client.messages["/path"][-1].poses) > len(client.messages["/path"][0].poses)
        zone_ids = {e.id for e in client.messages["/collision_monitor/zones"][-1].entities}
        assert zone_ids == {f"zone/{z.name}" for z in view.monitor.config.zones}
        state = client.messages["/collision_monitor/state"][-1]
        assert state["advisory"] is True and state["action"]

        # The map: the world's signs by name; its moving obstacle on its own entity.
        scenes = client.messages["/map"]
        static = next(e for s in scenes for e in s.entities if e.id == "map/static")
        signs = sorted(t.text for t in static.texts)
        assert signs == sorted(s.class_name for s in sim.world.signs)
        assert any(e.id == "map/moving" for s in scenes for e in s.entities)

        diag = client.messages["/diagnostics"][-1]
        assert diag["statuses"][0]["name"] == "sim"
        assert diag["statuses"][0]["values"]["world"] == "signs_course"
    finally:
        client.close()
        server.stop()


def test_sign_boxes_are_the_signs_in_view():
    # Start in front of the course's first sign, so that it is in view.
    server, sim, view, client, log, _ = _drive(steps=3)
    try:
        seen = [o for o, _ in log if any(s.visible_fraction >= 0.3 for s in o.signs)]
        msgs = client.messages["/camera/signs"]
        assert len(msgs) == 3
        for (obs, _), msg in zip(log, msgs, strict=True):
            want = sorted(s.class_name for s in obs.signs if s.visible_fraction >= 0.3)
            assert sorted(t.text.split()[0] for t in msg.texts) == want
            assert len(msg.points) == len(want)
        assert seen  # the course starts in front of its first signs
    finally:
        client.close()
        server.stop()


def test_the_connection_closes_when_the_server_stops():
    server, _sim, _view, client, _log, _ = _drive(world="oval", steps=2)
    server.stop()
    assert client.wait_for(lambda c: c.closed, 20)
    assert not server.running


def test_nothing_is_converted_while_no_client_watches(monkeypatch):
    from edgedrive.view import channels as ch

    def fail(*_a, **_k):
        raise AssertionError("encoded a frame nobody watches")

    monkeypatch.setattr(ch, "jpeg_of", fail)
    with ViewServer(port=0) as server:
        sim = Simulator("oval")
        view = SimView(sim, server, speed=0)
        obs = sim.reset()
        for _ in range(5):
            view.step(obs, Twist(0.1, 0.0))
            obs = sim.step(Twist(0.1, 0.0))
        assert sum(view.channels.sent.values()) == 0


def test_a_port_in_use_is_a_clear_error():
    with ViewServer(port=0) as first, pytest.raises(UserError, match=rf":{first.port}.*--port"):
        ViewServer(port=first.port).start()


def test_any_address_but_loopback_warns_as_the_web_apps_do():
    assert view_warning("127.0.0.1", 8765) is None
    assert view_warning("localhost", 8765) is None
    text = view_warning("0.0.0.0", 8765)
    assert text is not None
    assert "--host 0.0.0.0" in text and "reachable from the network" in text and "8765" in text


def test_non_finite_numbers_go_out_as_json_null():
    msg = twist_json(1.0, Twist(math.nan, math.inf))
    assert msg == {"stamp": 1.0, "linear_x": None, "angular_z": None}
    json.dumps(msg, allow_nan=False)


def test_the_layout_shows_the_view_channels(tmp_path: Path):
    from edgedrive.cli import main

    out = tmp_path / "edgedrive.json"
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["view", "--layout", str(out)]) == 0
    assert str(out) in buf.getvalue()
    layout = json.loads(out.read_text())
    config = layout["configById"]

    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(config)
    text = json.dumps(config)
    named = set(re.findall(r'"(/[a-z_/]+)', text))
    topics = {n.split(".")[0] for n in named}
    assert topics <= set(TOPICS.values()), topics - set(TOPICS.values())
    for key in ("camera", "line", "signs", "scan", "path", "map", "zones", "monitor"):
        assert TOPICS[key] in topics, key
    assert config["Image!edgedrive-camera"]["imageMode"]["imageTopic"] == TOPICS["camera"]


@pytest.mark.slow
def test_sim_view_shows_a_drive_and_ends_with_it(tmp_path: Path):
    """``edgedrive sim --view``: the drive waits for the client, every channel arrives, and the
    connection closes when the run ends (exit 0). Paced at real time, as a user watches it.
    Twice (load 7-9, and in CI) a client got no camera frame while every line and scan message
    arrived, which a full backlog (it drops by count, across channels) does not explain; most
    likely the camera channel, made first, was added while the client connected and missed its
    advertise. The server now makes its channels before it serves, and the summary's
    ``view.client_at_start`` tells the two apart."""
    cmd = [sys.executable, "-m", "edgedrive.cli", "sim", "--world", "oval", "--laps", "1",
           "--view", "--view-port", "0", "--view-speed", "1", "--view-wait", "120",
           "--out", str(tmp_path / "sim")]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        port = None
        for line in proc.stdout:
            found = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
            if found:
                port = int(found.group(1))
                break
        assert port, "no view URL printed"
        client = ViewClient(port)
        assert client.wait_for(lambda c: c.closed, 300), "the view did not close with the run"
        out = proc.stdout.read()
        assert proc.wait(timeout=60) == 0, out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    got = {t: len(client.messages[t]) for t in TOPICS.values()}
    assert all(n >= 1 for n in got.values()), (got, client.topics(), summary["view"], out)
    assert summary["view"]["client_at_start"] is True
    # The drive waited for the client: no step before it subscribed. Frames are dropped only
    # if this client falls 256 messages behind (a loaded machine), never more than sent.
    assert got["/camera/image"] <= summary["steps"]
    assert summary["laps_completed"] == 1
