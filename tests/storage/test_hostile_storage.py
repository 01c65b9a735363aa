"""Uploads that did not arrive whole, and manifests damaged by hand, against a moto S3 server
on 127.0.0.1 (issue 28): a push says it succeeded only after listing what arrived; a manifest
entry without its sha256 is one line naming the URL and the entry."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")

from edgedrive.storage import transfer  # noqa: E402
from edgedrive.storage.transfer import (  # noqa: E402
    UPLOAD_MANIFEST,
    read_manifest,
    upload_tree,
)
from edgedrive.storage.urls import StorageError, remote  # noqa: E402
from storage_servers import MotoS3, s3_env  # noqa: E402


@pytest.fixture(scope="module")
def server():
    srv = MotoS3()
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture
def bucket(server, monkeypatch, tmp_path):
    s3_env(monkeypatch, server.endpoint, tmp_path)
    name = f"h{tmp_path.name.replace('_', '-').lower()[-40:]}".strip("-")
    server.make_bucket(name)
    return f"s3://{name}"


def _folder(root: Path) -> Path:
    (root / "sub").mkdir(parents=True)
    (root / "a.bin").write_bytes(b"a" * 3000)
    (root / "sub" / "b.bin").write_bytes(b"b" * 5000)
    return root


def test_every_file_over_one_key_is_caught_and_no_manifest_written(
    bucket, tmp_path, monkeypatch, capsys
) -> None:
    """What the URL query bug did: every file stored as the same object. The push fails
    naming the missing files, exits 1 and leaves no manifest."""
    from edgedrive.cli import main

    src = _folder(tmp_path / "run1")

    def one_key(dest, path, rel, entry, journal_file):
        dest.fs.put_file(str(path), dest.path)  # every file onto the folder's own key

    monkeypatch.setattr(transfer, "_put", one_key)
    rc = main(["storage", "push", str(src), f"{bucket}/run1"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "2 of 2 uploaded file(s) did not arrive whole" in err, err
    assert "a.bin is missing" in err and "sub/b.bin is missing" in err
    assert "uploaded 2 files" not in capsys.readouterr().out
    loc = remote(f"{bucket}/run1")
    assert not loc.fs.exists(loc.child(UPLOAD_MANIFEST).path)


def test_a_short_object_is_named_with_its_sizes_and_a_rerun_repairs_it(
    bucket, tmp_path, monkeypatch
) -> None:
    src = _folder(tmp_path / "run2")
    real_put = transfer._put

    def short(dest, path, rel, entry, journal_file):
        real_put(dest, path, rel, entry, journal_file)
        if rel == "sub/b.bin":  # the store kept only part of it
            dest.fs.pipe_file(dest.child(rel).path, b"b" * 100)

    monkeypatch.setattr(transfer, "_put", short)
    with pytest.raises(StorageError, match=r"sub/b\.bin holds 100 bytes, 5000 were sent"):
        upload_tree(src, f"{bucket}/run2")
    monkeypatch.setattr(transfer, "_put", real_put)
    r = upload_tree(src, f"{bucket}/run2")  # the journal's skip checks the remote size
    assert r.sent == ["sub/b.bin"] and r.skipped == ["a.bin"]
    assert [e["rel"] for e in read_manifest(f"{bucket}/run2")["files"]] == ["a.bin", "sub/b.bin"]


def test_a_whole_upload_passes_the_check(bucket, tmp_path) -> None:
    r = upload_tree(_folder(tmp_path / "run3"), f"{bucket}/run3")
    assert sorted(r.sent) == ["a.bin", "sub/b.bin"]


@pytest.mark.parametrize(
    ("damage", "why"),
    [
        (lambda e: e.pop("sha256"), "no sha256 (expected 64 hex digits)"),
        (lambda e: e.update(sha256="xyz"), "sha256 must be 64 hex digits, got 'xyz'"),
        (lambda e: e.update(sha256=None), "sha256 must be 64 hex digits, got 'None'"),
        (lambda e: e.update(size="12"), "size must be an integer >= 0, got '12'"),
        (lambda e: e.update(size=-1), "size must be an integer >= 0, got -1"),
        (lambda e: e.pop("rel"), "no rel"),
    ],
    ids=["no-sha256", "bad-sha256", "null-sha256", "string-size", "negative-size", "no-rel"],
)
def test_a_hand_damaged_manifest_entry_is_one_line_naming_the_url_and_entry(
    bucket, tmp_path, damage, why, capsys
) -> None:
    from edgedrive.cli import main

    url = f"{bucket}/m"
    upload_tree(_folder(tmp_path / "src"), url)
    loc = remote(url)
    manifest = json.loads(loc.fs.cat_file(loc.child(UPLOAD_MANIFEST).path))
    damage(manifest["files"][1])
    loc.fs.pipe_file(loc.child(UPLOAD_MANIFEST).path, json.dumps(manifest).encode())
    with pytest.raises(StorageError) as info:
        read_manifest(url)
    msg = str(info.value)
    assert msg.startswith(f"{url}/{UPLOAD_MANIFEST}: file entry 1") and why in msg, msg
    rc = main(["storage", "pull", url, str(tmp_path / "back")])
    err = capsys.readouterr().err
    assert rc == 1 and why in err and "a bug" not in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "back").exists()


def test_an_unfinished_recording_is_not_pushed_as_a_whole_one(tmp_path, bucket, capsys):
    """A recording killed before its writer closed the file: the MCAP has no end magic. Pushed
    as it is, a reader would take the cut-off file for the whole recording."""
    from edgedrive.cli import main

    src = tmp_path / "killed"
    src.mkdir()
    (src / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (src / "killed_0.mcap").write_bytes(b"\x89MCAP0\r\n" + b"chunk" * 100 + b"\x89MCAP0\r\n")
    (src / "killed_1.mcap").write_bytes(b"\x89MCAP0\r\n" + b"chunk" * 100)  # still being written
    assert main(["storage", "push", str(src), f"{bucket}/killed"]) == 1
    err = capsys.readouterr().err
    assert "killed_1.mcap is unfinished MCAP" in err and "edgedrive bag recover" in err
    assert "killed_0.mcap" not in err
    loc = remote(f"{bucket}/killed")
    assert not loc.fs.exists(loc.path)  # nothing sent: the check runs before any upload
