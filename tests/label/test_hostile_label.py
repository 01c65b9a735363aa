"""The label app under careless and hostile input (issue 28): a labels.jsonl damaged by hand is
one line naming the file, the line and the field; a refused save leaves no image behind; the
counts at exit count the source's unlabelled frames; a frame of the wrong size says the size
expected; the address printed is the one bound."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive.data.dataset import LabelError
from edgedrive.errors import UserError
from edgedrive.label.store import LOG_FILE, LabelStore

CROP = np.full((224, 960, 3), 80, np.uint8)


def _store(root: Path) -> LabelStore:
    return LabelStore(root, "line", split_overrides={"a": "train"})


def _labelled_folder(root: Path) -> Path:
    st = _store(root)
    st.save("a/1.png", 0, "labelled", {"x": 412.0, "y": 100.0}, image=CROP, session="a")
    st.save("a/2.png", 0, "labelled", {"x": 10.0, "y": 5.0}, image=CROP, session="a")
    st.close()
    return root


def _edit_line(log: Path, n: int, edit) -> None:
    lines = log.read_text(encoding="utf-8").splitlines()
    rec = json.loads(lines[n - 1])
    edit(rec)
    lines[n - 1] = json.dumps(rec)
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")


DAMAGE = [
    ("no-key", lambda r: r.pop("key"), "field 'key' is missing"),
    ("rev-text", lambda r: r.update(rev="two"), "field 'rev': expected the revision"),
    ("rev-float", lambda r: r.update(rev=1.5), "field 'rev'"),
    ("rev-bool", lambda r: r.update(rev=True), "field 'rev'"),
    ("width-text", lambda r: r.update(width="abc"), "field 'width'"),
    ("provenance-list", lambda r: r.update(provenance=[1, 2]), "field 'provenance'"),
    ("status", lambda r: r.update(status="done"), "field 'status': expected one of"),
    ("op", lambda r: r.update(op="lable"), "op: expected 'start' or 'label'"),
    ("label-null", lambda r: r.update(label=None), "a labelled item needs a label"),
    ("label-text", lambda r: r.update(label={"x": "a", "y": 1.0}), "field 'label'"),
    ("label-outside", lambda r: r.update(label={"x": 5000.0, "y": 1.0}), "field 'label'"),
    ("image-number", lambda r: r.update(image=7), "field 'image'"),
]


@pytest.mark.parametrize(("edit", "why"), [d[1:] for d in DAMAGE], ids=[d[0] for d in DAMAGE])
def test_a_hand_damaged_log_line_names_file_line_and_field(tmp_path, edit, why) -> None:
    root = _labelled_folder(tmp_path / "ds")
    log = root / LOG_FILE
    _edit_line(log, 3, edit)  # line 1 is the header, 2 and 3 the saves
    before = log.read_bytes()
    with pytest.raises(UserError) as info:
        _store(root)
    msg = str(info.value)
    assert msg.startswith(f"{log}:3: ") and why in msg, msg
    assert "\n" not in msg
    assert log.read_bytes() == before  # the user's file is theirs to repair: left as it was


def test_the_label_verb_prints_one_line_for_a_damaged_log(tmp_path, capsys) -> None:
    from edgedrive.cli import main

    src = tmp_path / "frames" / "a"
    src.mkdir(parents=True)
    cv2.imwrite(str(src / "1.png"), np.full((544, 960, 3), 90, np.uint8))
    out = tmp_path / "ds"
    st = LabelStore(out, "line", sources=[src.parent])
    st.save("a/1.png", 0, "labelled", {"x": 1.0, "y": 1.0}, image=CROP, session="a")
    st.close()
    _edit_line(out / LOG_FILE, 2, lambda r: r.update(rev="x"))
    assert main(["label", str(src.parent), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{out / LOG_FILE}:2: field 'rev'" in err, err
    assert "a bug" not in err


def test_dataset_verbs_name_the_line_and_field_of_a_damaged_samples_file(tmp_path, capsys):
    from edgedrive.cli import main

    root = _labelled_folder(tmp_path / "ds")
    samples = root / "samples.jsonl"
    _edit_line(samples, 2, lambda r: r.update(width="wide"))
    for verb in ("validate", "info"):
        rc = main(["dataset", verb, str(root)])
        out = capsys.readouterr()
        text = out.out + out.err
        assert rc == 1 and "a bug" not in text and "Traceback" not in text, text
        assert f"{samples}:2: bad_line: width:" in text, text


def test_a_refused_first_save_leaves_no_image_and_no_reserved_id(tmp_path) -> None:
    st = _store(tmp_path / "ds")
    with pytest.raises(LabelError):
        st.save("a/1.png", 0, "labelled", {"x": 5000.0, "y": 1.0}, image=CROP, session="a")
    with pytest.raises(UserError):
        st.save("a/1.png", 0, "labelled", {"x": 1.0, "y": 1.0}, image=CROP, session="a",
                provenance={"note": float("nan")})  # fmt: skip
    assert not [p for p in (st.root / "images").rglob("*") if p.is_file()]
    s = st.save("a/1.png", 0, "labelled", {"x": 1.0, "y": 1.0}, image=CROP, session="a")
    assert s.sample_id == "a-000000"
    assert [p.name for p in (st.root / "images").rglob("*.jpg")] == ["a-000000.jpg"]


pytest.importorskip("starlette", reason="the web extra (starlette, uvicorn) is not installed")

from starlette.testclient import TestClient  # noqa: E402

from edgedrive.label.server import LabelApp, build_app  # noqa: E402
from edgedrive.label.sources import open_source  # noqa: E402


def _frames(root: Path, n: int, size=(960, 544)) -> Path:
    (root / "s1").mkdir(parents=True)
    for k in range(n):
        img = np.random.default_rng(k).integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
        cv2.imwrite(str(root / "s1" / f"f{k}.png"), img)
    return root


def _app(src: Path, out: Path) -> LabelApp:
    store = LabelStore(out, "line", sources=[src], split_overrides={"s1": "train"})
    return LabelApp(open_source(src), store, "point")


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_unlabelled_counts_the_source_frames_not_yet_labelled(tmp_path) -> None:
    app = _app(_frames(tmp_path / "frames", 4), tmp_path / "ds")
    c = TestClient(build_app(app, ["testserver"]))
    assert c.get("/api/session").json()["counts"]["unlabelled"] == 4
    body = {"i": 0, "rev": 0, "status": "labelled", "label": {"x": 480.0, "y": 112.0}}
    r = c.post("/api/save", json=body).json()
    assert r["counts"] == {"labelled": 1, "no_line": 0, "skipped": 0, "unlabelled": 3}
    c.post("/api/save", json={"i": 1, "rev": 0, "status": "skipped"})
    assert app.counts() == {"labelled": 1, "no_line": 0, "skipped": 1, "unlabelled": 2}
    c.post("/api/undo", json={"i": 0, "rev": 1})  # back to unlabelled, once
    assert app.counts()["unlabelled"] == 3


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_a_frame_of_the_wrong_size_says_the_size_expected(tmp_path) -> None:
    app = _app(_frames(tmp_path / "frames", 1, size=(640, 480)), tmp_path / "ds")
    c = TestClient(build_app(app, ["testserver"]))
    r = c.get("/api/item/0")
    assert r.status_code == 422 and r.json()["reason"] == "wrong_size"
    assert "640x480" in r.json()["error"] and "960x544" in r.json()["error"], r.json()
    r = c.post("/api/save", json={"i": 0, "rev": 0, "status": "skipped"})
    assert r.status_code == 422 and "960x544" in r.json()["error"]
    assert not [p for p in (tmp_path / "ds" / "images").rglob("*") if p.is_file()]


def test_the_label_verb_prints_the_address_it_binds_and_counts_at_exit(
    tmp_path, monkeypatch, capsys
) -> None:
    import types

    import edgedrive.web.server as web_server
    from edgedrive.cli import build_parser

    src = _frames(tmp_path / "frames", 3)
    seen = {}

    def fake_server(app, host, port, **kw):
        seen.update(host=host)
        return types.SimpleNamespace(run=lambda: None)

    monkeypatch.setattr(web_server, "uvicorn_server", fake_server)
    a = build_parser().parse_args(["label", str(src), "--out", str(tmp_path / "ds"), "--port",
                                   "8799"])  # fmt: skip
    assert isinstance(a, argparse.Namespace) and a.func(a) == 0
    out = capsys.readouterr().out
    assert seen["host"] == "127.0.0.1"
    assert "open http://127.0.0.1:8799/" in out and "localhost" not in out
    assert "'unlabelled': 3" in out.splitlines()[-1], out


def test_the_http_api_is_documented(tmp_path) -> None:
    """Every route the server has is in docs/labelling.md's HTTP API section."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "labelling.md").read_text()
    assert "## HTTP API" in doc
    section = doc[doc.index("## HTTP API") :]
    app = _app(_frames(tmp_path / "frames", 1), tmp_path / "ds")
    routes = [r.path for r in build_app(app, ["testserver"]).app.routes]
    assert "/api/save" in routes
    for path in routes:
        shown = path.replace("{i}", "I").replace("{name}", "NAME")
        assert f"`{shown}" in section or f"{shown}`" in section, (
            f"{path} is not in docs/labelling.md's HTTP API section"
        )
