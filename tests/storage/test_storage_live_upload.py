"""LiveUpload's failure paths: an endpoint that accepts connections and never answers, and a
handed-over file that is gone before the uploader reads it. Both end in a StorageError that
names the URL and the staging folder, within the stated bound; neither loses a file silently."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")

from edgedrive.storage import UPLOAD_MANIFEST, StorageError, remote  # noqa: E402
from edgedrive.storage.transfer import LiveUpload  # noqa: E402
from storage_servers import moto_bucket, s3_env  # noqa: E402


def _folder(tmp_path: Path) -> Path:
    src = tmp_path / "stage" / "bag"
    src.mkdir(parents=True)
    (src / "bag_0.mcap").write_bytes(b"m" * 1000)
    return src


def test_finish_returns_within_its_bound_when_the_server_never_answers(monkeypatch, tmp_path):
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)  # the kernel completes the handshakes; nothing ever reads or answers
    try:
        s3_env(monkeypatch, f"http://127.0.0.1:{silent.getsockname()[1]}", tmp_path)
        src = _folder(tmp_path)
        up = LiveUpload(src, "s3://fleet/bags/silent").start()
        up.finished(src / "bag_0.mcap")
        t0 = time.monotonic()
        with pytest.raises(StorageError) as err:
            up.finish(timeout_s=0.5, stop_wait_s=0.5)
        took = time.monotonic() - t0
    finally:
        silent.close()  # resets the waiting connections: the daemon thread fails and ends
    text = str(err.value)
    assert took < 3.0, took  # 0.5 s + 0.5 s, not the client's 60 s read timeout
    assert "s3://fleet/bags/silent" in text and str(src) in text
    assert "hangs" in text and "1 of 1 finished files not uploaded" in text


def test_a_file_removed_before_its_upload_is_reported_not_lost(monkeypatch, tmp_path):
    with moto_bucket(monkeypatch, tmp_path, "fleet") as (_, root):
        src = _folder(tmp_path)
        url = f"{root}/bags/gone"
        up = LiveUpload(src, url).start()
        up.finished(src / "bag_9.mcap")  # never there: stat fails in the uploader thread
        up.finished(src / "bag_0.mcap")  # the thread lives on and stores the next one
        with pytest.raises(StorageError) as err:
            up.finish(timeout_s=20)
        text = str(err.value)
        assert "1 finished file(s) could not be read" in text and "bag_9.mcap" in text
        assert "FileNotFoundError" in text and str(src) in text
        assert up.sent == ["bag_0.mcap"] and list(up.unreadable) == ["bag_9.mcap"]
        loc = remote(url)
        assert not loc.fs.exists(loc.child(UPLOAD_MANIFEST).path)  # unfinished: readers refuse
