"""``edgedrive drive`` end to end: the real command serving the simulator, a real ONNX pilot
(tests/pilot_models.py) driving in local mode, the heartbeat stop, recording and Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

pytest.importorskip("starlette")
pytest.importorskip("onnx")
from websockets.sync.client import connect  # noqa: E402

from edgedrive.cli.drive import _pilot  # noqa: E402
from edgedrive.control.teleop import TeleopMux  # noqa: E402
from edgedrive.web.drive_session import DriveSession  # noqa: E402
from edgedrive.web.sources import SimSource  # noqa: E402
from pilot_models import line_pilot, nan_pilot  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _states(ws, seconds: float, send: dict | None):
    """Messages for ``seconds``, sending ``send`` every 100 ms (None: a silent page)."""
    out, deadline, next_send = [], time.monotonic() + seconds, 0.0
    while time.monotonic() < deadline:
        if send is not None and time.monotonic() >= next_send:
            ws.send(json.dumps(send))
            send = {k: v for k, v in send.items() if k != "actions"}  # actions once
            next_send = time.monotonic() + 0.1
        try:
            msg = ws.recv(timeout=0.05)
        except TimeoutError:
            continue
        if isinstance(msg, str):
            out.append(json.loads(msg))
    return [m for m in out if m.get("type") == "state"]


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_drive_command_with_a_real_pilot_heartbeat_stop_recording_and_exit(tmp_path, stop_signal):
    model = line_pilot(tmp_path / "pilot.onnx", throttle=0.4)
    port = _free_port()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "edgedrive.cli", "drive", "--world", "oval", "--port", str(port)]
        + [
            "--model",
            str(model),
            "--ai-throttle-mult",
            "0.5",
            "--record-dir",
            str(tmp_path / "rec"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                page = urllib.request.urlopen(url + "/", timeout=1).read().decode()
                break
            except OSError:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "edgedrive drive did not start"
                time.sleep(0.1)
        assert "drive.js" in page
        with connect(f"ws://127.0.0.1:{port}/ws", max_size=2**20) as ws:
            states = _states(ws, 1.0, {"throttle": 0.0, "actions": ["mode_local", "record_start"]})
            last = states[-1]
            assert last["mode"] == "local" and last["stop_reason"] == ""
            assert last["pilot_output"]["valid"] is True
            assert last["throttle"] == pytest.approx(0.2)  # 0.4 x --ai-throttle-mult 0.5
            assert last["recording"] and last["frames_recorded"] > 5
            assert last["speed_m_s"] > 0
            silent = _states(ws, 0.9, None)  # the page goes quiet: no heartbeat
            assert silent[-1]["stop_reason"] == "stale_input" and silent[-1]["throttle"] == 0.0
    finally:
        proc.send_signal(stop_signal)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "open http://127.0.0.1:" in out
    assert "session drive_" in out and "frames in" in out
    (bag,) = (tmp_path / "rec").iterdir()
    meta = (bag / "metadata.yaml").read_text()  # closed properly, not left for bag recover
    assert "drive_" in meta


def test_a_nan_pilot_onnx_stops_the_car(tmp_path):
    pilot, steering_only = _pilot(str(nan_pilot(tmp_path / "nan.onnx")), None)
    assert steering_only  # the NaN model predicts steering only: local is refused
    clock = [0.0]
    s = DriveSession(
        SimSource("oval"),
        TeleopMux(),
        pilot=pilot,
        pilot_steering_only=steering_only,
        clock=lambda: clock[0],
    )
    cid = s.connect()
    assert s.on_message(cid, json.dumps({"actions": ["mode_local"]})).startswith("local:")
    assert s.on_message(cid, json.dumps({"throttle": 0.4, "actions": ["mode_local_angle"]})) is None
    assert s.tick().throttle == 0.0
    st = s.state()
    assert st["stop_reason"] == "nonfinite_pilot" and st["pilot_output"]["valid"] is False


@pytest.mark.parametrize(
    ("on_stop", "topic", "silent"),
    [
        ("auto", "/cmd_vel", False),  # a robot driven directly: zeros are its stop
        ("auto", "/cmd_car", False),
        ("auto", "/teleop", True),  # the pilot node's human input
        ("auto", "/car1/teleop", True),
        ("auto", "teleop", True),
        ("auto", "/teleop_raw", False),
        ("zero", "/teleop", False),
        ("silent", "/cmd_vel", True),
    ],
)
def test_on_stop_resolves_to_silence_only_in_front_of_a_pilot_or_when_asked(on_stop, topic, silent):
    from edgedrive.control.teleop import silent_on_stop

    assert silent_on_stop(on_stop, topic) is silent
