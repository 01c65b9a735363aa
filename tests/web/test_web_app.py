"""The drive app's HTTP and websocket surface (web/drive_app.py, web/files.py, web/server.py):
what it serves, what it refuses, and the websocket's control loop."""

from __future__ import annotations

import json
import time
import warnings

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note about httpx2
    from starlette.testclient import TestClient

from starlette.websockets import WebSocketDisconnect  # noqa: E402

from edgedrive.cli import main  # noqa: E402
from edgedrive.web.drive_app import create_app  # noqa: E402
from edgedrive.web.drive_session import DriveSession  # noqa: E402
from edgedrive.web.files import resolve_under  # noqa: E402
from edgedrive.web.server import BackgroundServer, is_loopback, network_warning  # noqa: E402
from edgedrive.web.sources import SimSource  # noqa: E402

BASE = "http://127.0.0.1:8887"
WS = "ws://127.0.0.1:8887/ws"


@pytest.fixture(scope="module")
def session():
    return DriveSession(SimSource("oval"))


@pytest.fixture()
def run_dir(tmp_path):
    (tmp_path / "s1").mkdir()
    (tmp_path / "s1" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (tmp_path.parent / "secret.yaml").write_text("secret: 1\n")
    return tmp_path


@pytest.fixture()
def client(session, run_dir):
    return TestClient(create_app(session, run_dir=run_dir), base_url=BASE)


def test_the_page_and_its_files_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "/static/drive.js" in page.text
    assert "default-src 'self'" in page.headers["content-security-policy"]
    js = client.get("/static/drive.js")
    assert js.status_code == 200 and "getGamepads" in js.text
    assert client.get("/static/drive.css").status_code == 200
    assert client.get("/files/s1/metadata.yaml").text.startswith("rosbag2")
    assert client.get("/api/state").json()["mode"] == "user"


@pytest.mark.parametrize(
    "path",
    [
        "/static/../drive_app.py",
        "/static/%2e%2e/drive_app.py",
        "/static/%2E%2E%2Fdrive_app.py",
        "/static/..%2f..%2fpyproject.toml",
        "/static/%252e%252e/drive_app.py",
        "/static//etc/passwd",
        "/static/%2fetc%2fpasswd",
        "/static/..\\drive_app.py",
        "/static/drive.js%00.css",
        "/files/../secret.yaml",
        "/files/%2e%2e/secret.yaml",
        "/files/s1/../../secret.yaml",
        "/files//etc/passwd",
        "/files/",
        "/static/",
        "/static/__init__.py",
    ],
)
def test_no_path_reaches_outside_the_static_folder_and_the_run_dir(client, path):
    r = client.get(path)
    assert r.status_code == 404, (path, r.status_code, r.text[:80])


@pytest.mark.parametrize(
    "rel",
    [
        "../x.txt",
        "a/../../x.txt",
        "/etc/passwd",
        "..",
        ".",
        "a//b",
        "a\\..\\x",
        "%2e%2e/x",
        "a\x00",
    ],
)
def test_resolve_under_refuses_raw_traversal(tmp_path, rel):
    # The raw strings, as an ASGI server could pass them (an HTTP client normalizes some).
    (tmp_path / "x.txt").write_text("x")
    assert resolve_under(tmp_path / "sub", rel) is None


def test_resolve_under_refuses_symlinks_out(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    (tmp_path / "outside.txt").write_text("x")
    (root / "link.txt").symlink_to(tmp_path / "outside.txt")
    (root / "in.txt").write_text("y")
    assert resolve_under(root, "link.txt") is None
    assert resolve_under(root, "in.txt") == (root / "in.txt").resolve()
    assert resolve_under(root, "C:/windows") is None


def test_request_limits_and_methods(client):
    assert client.post("/api/state", content=b"x").status_code == 405
    assert client.request("GET", "/api/state", content=b"x" * 10).status_code == 413
    assert client.get("/static/" + "a" * 2000).status_code == 414
    other = TestClient(client.app, base_url="http://evil.example:8887")
    assert other.get("/").status_code == 400  # DNS rebinding: not our Host


def test_the_websocket_refuses_other_origins_and_hosts(client):
    with (
        pytest.raises(WebSocketDisconnect) as err,
        client.websocket_connect(WS, headers={"origin": "http://evil.example"}),
    ):
        pass
    assert err.value.code == 1008
    with pytest.raises(WebSocketDisconnect), client.websocket_connect("ws://evil.example:8887/ws"):
        pass


def _wait(pred, timeout=10.0):  # s; generous: a loaded 2-core CI machine
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_websocket_controls_the_mux_sends_frames_and_closing_stops(session, client):
    with client.websocket_connect(WS, headers={"origin": BASE}) as ws:
        ws.send_text(json.dumps({"steering": 0.4, "throttle": 0.6}))
        assert _wait(lambda: session.mux.last_input and session.mux.last_input.throttle == 0.6)
        session.tick()
        assert session.command().throttle == 0.6
        kinds = set()
        for _ in range(6):
            m = ws.receive()
            if m.get("bytes"):
                kinds.add(m["bytes"][:1])
                assert m["bytes"][1:3] == b"\xff\xd8"  # a JPEG
            elif m.get("text"):
                kinds.add(json.loads(m["text"])["type"])
        assert {b"C", "state"} <= kinds
        ws.send_bytes(b"\x00binary")
        ws.send_text("{" + " " * 5000 + "}")
        # counted while the page is there (what a closing page still had in flight may go)
        assert _wait(lambda: session.counts["bad_messages"] >= 2)
    # the page went away: stopped at once, not after the heartbeat timeout
    assert _wait(lambda: session.state()["pages"] == 0)
    assert session.tick().throttle == 0.0
    assert session.state()["stop_reason"] == "deadman"


def test_binds_loopback_and_warns_otherwise(session, capsys):
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    assert network_warning("127.0.0.1", 8887) is None
    assert "reachable from the network" in network_warning("0.0.0.0", 8887)
    with BackgroundServer(create_app(session)) as srv:
        assert srv.server.config.host == "127.0.0.1"
        assert srv.server.servers[0].sockets[0].getsockname()[0] == "127.0.0.1"


def test_drive_help_and_bad_flags(capsys):
    with pytest.raises(SystemExit):
        main(["drive", "--help"])
    out = capsys.readouterr().out
    assert "(default: 8887)" in out and "edgedrive drive --world oval" in out
    with pytest.raises(SystemExit):
        main(["drive", "--auto-record-throttle", "1.5"])
    assert "auto-record-throttle" in capsys.readouterr().err
    assert main(["drive", "--auto-record-throttle", "0.1"]) == 1
    assert "needs --record-dir" in capsys.readouterr().err
