"""The label server over HTTP (Starlette's TestClient): saves, conflicts, bad files, path
safety, request limits, the Host check and the CLI's --host warning."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("starlette", reason="the web extra (starlette, uvicorn) is not installed")
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

from starlette.testclient import TestClient  # noqa: E402

from edgedrive.data.dataset import Dataset  # noqa: E402
from edgedrive.label.server import MAX_BODY_BYTES, LabelApp, build_app  # noqa: E402
from edgedrive.label.sources import open_source  # noqa: E402
from edgedrive.label.store import LabelStore  # noqa: E402

SECRET = "top secret, outside the source"


def _frame(seed: int = 0, h: int = 544) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (h, 960, 3), dtype=np.uint8)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    src = tmp_path / "frames"
    (src / "s1").mkdir(parents=True)
    for k in range(2):
        cv2.imwrite(str(src / "s1" / f"f{k}.jpg"), _frame(k))
    good = cv2.imencode(".jpg", _frame(5))[1].tobytes()
    (src / "s1" / "g_truncated.jpg").write_bytes(good[: len(good) // 2])
    (src / "s1" / "h_text.jpg").write_text("not an image")
    (src / "s1" / "notes.txt").write_text("ignored")
    (tmp_path / "secret.jpg").write_text(SECRET)
    os.symlink(tmp_path / "secret.jpg", src / "s1" / "i_link.jpg")
    return src


def _client(src: Path, out: Path, mode: str = "point", task: str = "line") -> TestClient:
    source = open_source(src)
    store = LabelStore(out, task, sources=[src], split_overrides={"s1": "train"})
    return TestClient(build_app(LabelApp(source, store, mode), ["testserver"]))


def test_bad_files_are_listed_with_their_reason_and_skipped(folder, tmp_path):
    c = _client(folder, tmp_path / "ds")
    s = c.get("/api/session").json()
    names = [it["name"] for it in s["items"]]
    assert names == ["s1/f0.jpg", "s1/f1.jpg", "s1/g_truncated.jpg"]
    reasons = {p["file"]: p["reason"] for p in s["problems"]}
    assert reasons == {"s1/h_text.jpg": "corrupt_image", "s1/i_link.jpg": "symlink"}
    r = c.get("/api/item/2")
    assert r.status_code == 422 and r.json()["reason"] == "truncated_image"
    assert c.get("/api/frame/2.jpg").status_code == 422
    again = c.get("/api/session").json()
    assert {p["reason"] for p in again["problems"]} == {
        "corrupt_image",
        "symlink",
        "truncated_image",
    }
    assert again["items"][2]["bad"] == "truncated_image"
    assert c.get("/api/item/0").status_code == 200  # the good ones still serve


def test_save_conflict_and_undo_over_http(folder, tmp_path):
    c = _client(folder, tmp_path / "ds")
    body = {"i": 0, "rev": 0, "status": "labelled", "label": {"x": 480.0, "y": 112.0}}
    r = c.post("/api/save", json=body)
    assert r.status_code == 200 and r.json()["state"]["rev"] == 1
    other = c.post("/api/save", json={**body, "label": {"x": 1.0, "y": 1.0}})
    assert other.status_code == 409
    assert other.json()["current"]["label"] == {"x": 480.0, "y": 112.0}
    bad = c.post(
        "/api/save",
        json={"i": 1, "rev": 0, "status": "labelled", "label": {"x": 480.0, "y": 300.0}},
    )
    assert bad.status_code == 400 and "outside the 960x224 image" in bad.json()["error"]
    assert c.post("/api/save", json={"i": "0", "rev": 0}).status_code == 400
    assert c.post("/api/undo", json={"i": 0, "rev": 0}).status_code == 409
    assert c.post("/api/undo", json={"i": 0, "rev": 1}).json()["state"]["status"] == "unlabelled"
    assert c.post("/api/save", json={**body, "rev": 2}).status_code == 200
    ds = Dataset.open(tmp_path / "ds")
    assert [s.label for s in ds] == [{"x": 480.0, "y": 112.0}]
    img = ds.load_image(ds[0])
    assert img.shape == (224, 960, 3)
    # The dataset image is the crop, rows 160..384 of the frame (JPEG twice: loose bound).
    src = cv2.imread(str(folder / "s1" / "f0.jpg"))[160:384]
    assert np.abs(img.astype(int) - src.astype(int)).mean() < 12


@pytest.mark.parametrize(
    "path",
    [
        "/static/../../secret.jpg",
        "/static/..%2f..%2fsecret.jpg",
        "/static/%2e%2e/%2e%2e/secret.jpg",
        "/static/%252e%252e%252fsecret.jpg",
        "//etc/passwd",
        "/api/frame/..%2f..%2fsecret.jpg",
        "/api/frame/-1.jpg",
        "/api/frame/99999999999999.jpg",
        "/api/item/3",
        "/api/item/%2fetc%2fpasswd",
        "/api/item/%C2%B2",  # a superscript two: str.isdigit() says yes, int() says no
        "/api/frame/%D9%A3.jpg",  # an Arabic-Indic three
        "/static/index.html/../../../secret.jpg",
        "/etc/passwd",
    ],
)
def test_no_path_outside_the_source_is_served(folder, tmp_path, path):
    c = _client(folder, tmp_path / "ds")
    r = c.get(path)
    assert r.status_code in (404, 422), (path, r.status_code)
    assert SECRET not in r.text and "root:" not in r.text


def test_symlinked_frames_are_never_served(folder, tmp_path):
    c = _client(folder, tmp_path / "ds")
    for i in range(len(c.get("/api/session").json()["items"])):
        r = c.get(f"/api/frame/{i}.jpg")
        assert SECRET.encode() not in r.content


def test_request_limits_content_type_and_host(folder, tmp_path):
    c = _client(folder, tmp_path / "ds")
    big = json.dumps({"i": 0, "rev": 0, "pad": "x" * MAX_BODY_BYTES})
    r = c.post("/api/save", content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413

    def chunks():  # no Content-Length: the limit is counted as the body arrives
        for _ in range(20):
            yield b"x" * 8192

    r = c.post("/api/save", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    form = c.post("/api/save", content="i=0", headers={"Content-Type": "text/plain"})
    assert form.status_code == 415
    assert c.get("/api/session", headers={"Host": "evil.example:8765"}).status_code == 421
    assert c.get("/api/session").status_code == 200


def test_the_page_is_shipped_in_the_package_with_no_cdn(folder, tmp_path):
    c = _client(folder, tmp_path / "ds")
    page = c.get("/").text
    js = c.get("/static/app.js").text
    assert "/static/app.js" in page and "keydown" in js
    for text in (page, js, c.get("/static/app.css").text):
        assert "http://" not in text and "https://" not in text


def _args(tmp_path: Path, src: Path, **kw) -> argparse.Namespace:
    from edgedrive.cli import build_parser

    argv = ["label", str(src), "--out", str(tmp_path / "ds")]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return build_parser().parse_args(argv)


def test_cli_binds_loopback_and_warns_for_another_host(folder, tmp_path, monkeypatch, capsys):
    import types

    import edgedrive.web.server as web_server

    seen = {}

    def fake_server(app, host, port, **kw):
        seen.update(host=host, port=port)
        return types.SimpleNamespace(run=lambda: None)

    monkeypatch.setattr(web_server, "uvicorn_server", fake_server)
    a = _args(tmp_path, folder, port=8766)
    assert a.func(a) == 0
    assert seen["host"] == "127.0.0.1"
    assert "warning" not in capsys.readouterr().err
    a = _args(tmp_path, folder, host="0.0.0.0")
    assert a.func(a) == 0
    assert seen["host"] == "0.0.0.0"
    err = capsys.readouterr().err
    assert "warning: --host 0.0.0.0" in err and "no login" in err


def test_cli_refuses_a_foreign_out_folder(folder, tmp_path):
    from edgedrive.cli import main

    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "mine.txt").write_text("x")
    assert main(["label", str(folder), "--out", str(tmp_path / "ds")]) == 1


def test_killing_the_server_keeps_every_confirmed_label(folder, tmp_path):
    """The real `edgedrive label` process, SIGKILLed after its answers: all saves are there."""
    import signal
    import socket
    import subprocess
    import sys
    import time
    import urllib.request

    from edgedrive.data.inspect import validate

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "ds"
    cmd = [
        sys.executable,
        "-m",
        "edgedrive",
        "label",
        str(folder),
        "--out",
        str(out),
        "--port",
        str(port),
        "--train-session",
        "s1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        t0 = time.monotonic()
        while True:
            try:
                urllib.request.urlopen(url + "/api/session", timeout=1).read()
                break
            except OSError:
                assert time.monotonic() - t0 < 30 and proc.poll() is None, "server did not start"
                time.sleep(0.1)
        for i, x in enumerate((100.0, 200.0)):
            body = json.dumps(
                {"i": i, "rev": 0, "status": "labelled", "label": {"x": x, "y": 50.0}}
            ).encode()
            req = urllib.request.Request(
                url + "/api/save", body, {"Content-Type": "application/json"}
            )
            assert json.loads(urllib.request.urlopen(req, timeout=10).read())["state"]["rev"] == 1
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert validate(out).problems == []
    assert [s.label["x"] for s in Dataset.open(out)] == [100.0, 200.0]
    # The next start continues the folder (the killed one's lock went with it).
    store = LabelStore(out, "line", split_overrides={"s1": "train"})
    assert store.counts()["labelled"] == 2
    store.close()


def test_a_file_name_that_is_not_utf8_is_a_problem_not_a_dead_app(folder, tmp_path):
    bad = os.fsencode(folder / "s1") + b"/caf\xe9.jpg"  # Latin-1, as an old camera wrote it
    with open(bad, "wb") as f:
        f.write(cv2.imencode(".jpg", _frame(7))[1].tobytes())
    c = _client(folder, tmp_path / "ds")
    r = c.get("/api/session")
    assert r.status_code == 200
    s = r.json()
    assert [it["name"] for it in s["items"]] == ["s1/f0.jpg", "s1/f1.jpg", "s1/g_truncated.jpg"]
    problems = {p["file"]: p for p in s["problems"]}
    assert problems["s1/caf\\xe9.jpg"]["reason"] == "bad_name"
