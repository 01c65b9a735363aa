"""Shard tars with members a shard never holds: refused by name before anything is written."""

from __future__ import annotations

import io
import tarfile
from pathlib import Path

import pytest

from edgedrive.storage.shards import _extract
from edgedrive.storage.urls import StorageError


def _tar(path: Path, *members: tarfile.TarInfo) -> Path:
    with tarfile.open(path, "w") as tar:
        ok = tarfile.TarInfo("samples.jsonl")
        ok.size = 2
        tar.addfile(ok, io.BytesIO(b"{}"))
        for m in members:
            tar.addfile(m, io.BytesIO(b"x" * m.size) if m.isfile() else None)
    return path


def _member(name: str, kind: bytes = tarfile.REGTYPE, target: str = "") -> tarfile.TarInfo:
    m = tarfile.TarInfo(name)
    m.type = kind
    m.linkname = target
    m.size = 1 if kind == tarfile.REGTYPE else 0
    return m


@pytest.mark.parametrize(
    ("member", "match"),
    [
        (_member("../escape.txt"), "points outside it"),
        (_member("/etc/evil"), "points outside it"),
        (_member("images/../../x"), "points outside it"),
        (_member("images/link.jpg", tarfile.SYMTYPE, "/etc/passwd"), "is a link"),
        (_member("images/inside.jpg", tarfile.SYMTYPE, "samples.jsonl"), "is a link"),
        (_member("images/hard.jpg", tarfile.LNKTYPE, "samples.jsonl"), "is a link"),
        (_member("dev/null", tarfile.CHRTYPE), "not a plain file"),
        (_member("fifo", tarfile.FIFOTYPE), "not a plain file"),
    ],
)
def test_a_hostile_member_is_refused_and_nothing_is_written(tmp_path, member, match):
    tar = _tar(tmp_path / "s.tar", member)
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(StorageError, match=rf"s3://b/ds/shards/s\.tar: shard member .*{match}"):
        _extract(tar, out, "s3://b/ds/shards/s.tar")
    assert list(out.iterdir()) == []
    assert not (tmp_path / "escape.txt").exists()


def test_a_damaged_tar_is_a_storage_error(tmp_path):
    bad = tmp_path / "s.tar"
    bad.write_bytes(b"\x00" * 100 + b"not a tar")
    with pytest.raises(StorageError, match="not a readable shard"):
        _extract(bad, tmp_path, "s3://b/s.tar")


def test_a_plain_shard_unpacks(tmp_path):
    tar = _tar(tmp_path / "s.tar", _member("images/a.jpg"))
    _extract(tar, tmp_path / "out", "s3://b/s.tar")
    assert (tmp_path / "out" / "images" / "a.jpg").read_bytes() == b"x"
