"""Recording to a bucket (moto on 127.0.0.1): each finished MCAP file of a split bag is uploaded
while the recording goes on, a lost connection resumes, and a SIGKILL leaves every finished
file in the bucket or in the staging folder, from where `bag recover` + `storage push` finish."""

from __future__ import annotations

import hashlib
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")

from edgedrive.data.bag import BagRecorder, bag_info  # noqa: E402
from edgedrive.data.bag.layout import mcap_files  # noqa: E402
from edgedrive.storage import UPLOAD_MANIFEST, download_tree, remote, staging_dir  # noqa: E402
from edgedrive.storage.paths import output_recording  # noqa: E402
from edgedrive.types import Image  # noqa: E402
from storage_servers import moto_bucket  # noqa: E402


@pytest.fixture
def bucket(monkeypatch, tmp_path):
    with moto_bucket(monkeypatch, tmp_path, "fleet") as (srv, url):
        yield srv, url


def _objects(url: str) -> dict[str, str]:
    """Object name -> SHA-256 of everything under ``url``."""
    loc = remote(url)
    if not loc.fs.exists(loc.path):
        return {}
    loc.fs.invalidate_cache()
    names = loc.fs.ls(loc.path, detail=False, refresh=True)
    return {n.rsplit("/", 1)[-1]: hashlib.sha256(loc.fs.cat_file(n)).hexdigest() for n in names}


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _frame(i: int) -> Image:
    data = np.random.default_rng(i).integers(0, 255, (60, 80, 3), dtype=np.uint8)
    return Image(stamp=i * 0.1, data=data)


def _until(cond: Callable[[], bool], what: str, timeout_s: float = 60.0) -> None:
    """Wait for ``cond`` (polled), failing with ``what`` after ``timeout_s``."""
    t_end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < t_end, f"{what} within {timeout_s:g} s"
        time.sleep(0.02)


def _start_after(server, cond: Callable[[], bool], timeout_s: float = 60.0) -> threading.Thread:
    """Start the stopped ``server`` again once ``cond`` holds (at the latest after
    ``timeout_s``, so that the test ends and its assertions say what was missed)."""

    def run() -> None:
        t_end = time.monotonic() + timeout_s
        while not cond() and time.monotonic() < t_end:
            time.sleep(0.02)
        server.start()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_a_lost_connection_mid_recording_resumes(bucket, tmp_path, caplog) -> None:
    server, root = bucket
    url = f"{root}/bags/cut"
    with output_recording(url) as dest:
        rec = BagRecorder(dest.path, split_seconds=1.0, chunk_seconds=0.5, on_file=dest.on_file)
        for i in range(30):  # 3 s: files _0, _1 finished
            rec.write_image(i * 0.1, _frame(i))
        t_end = time.monotonic() + 20
        while "cut_0.mcap" not in _objects(url) and time.monotonic() < t_end:
            time.sleep(0.1)
        assert "cut_0.mcap" in _objects(url)  # uploaded while the recording goes on
        server.stop()  # the connection is lost; the recording goes on, its uploads wait
        for i in range(30, 60):
            rec.write_image(i * 0.1, _frame(i))
        # Back once an upload has failed (and is retried): not after a time that a loaded
        # machine may spend before the uploader even tries.
        _until(lambda: "failed, retrying in" in caplog.text, "no upload failed while offline")
        server.start()
        for i in range(60, 80):
            rec.write_image(i * 0.1, _frame(i))
        # Lost again as the recording ends: the last uploads wait for it to come back.
        failed = caplog.text.count("retrying in")
        server.stop()
        back = _start_after(server, lambda: caplog.text.count("retrying in") > failed)
        rec.close()
        back.join()
    assert "failed, retrying in" in caplog.text  # the outages were met and waited out
    names = _objects(url)
    assert UPLOAD_MANIFEST in names and "metadata.yaml" in names
    assert sum(n.endswith(".mcap") for n in names) >= 7
    assert not staging_dir(url).exists()  # all uploaded: the staging folder goes
    download_tree(url, tmp_path / "back")
    info = bag_info(tmp_path / "back")
    assert info["topics"]["/image_raw"]["count"] == 80 and not info["damaged"]


def test_the_end_of_an_upload_waits_for_the_connection_then_gives_up_clearly(
    bucket, tmp_path, caplog
) -> None:
    from edgedrive.storage import StorageError
    from edgedrive.storage.transfer import LiveUpload

    server, root = bucket
    src = tmp_path / "bag"
    src.mkdir()
    (src / "metadata.yaml").write_text("x")
    up = LiveUpload(src, f"{root}/bags/end").start()
    server.stop()
    back = _start_after(server, lambda: up.failures > 0)  # back once finish() has failed once
    report = up.finish(timeout_s=30)  # the manifest waits until the server is back
    back.join()
    assert "; retrying in" in caplog.text and report.sent == ["metadata.yaml"]
    server.stop()
    up = LiveUpload(src, f"{root}/bags/end2").start()
    with pytest.raises(StorageError, match="still failing after 1 s"):
        up.finish(timeout_s=1)
    server.start()


def test_sigkill_mid_recording_leaves_every_finished_file_uploaded_or_staged(bucket, tmp_path):
    from edgedrive.cli import main

    _, root = bucket
    url = f"{root}/bags/killed"
    cmd = [sys.executable, "-m", "edgedrive.cli", "record", "--world", "oval", "--duration"]
    cmd += ["600", "--max-bag-duration", "1", "--chunk-seconds", "0.5", "--out", url]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        t_end = time.monotonic() + 60
        while sum(n.endswith(".mcap") for n in _objects(url)) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < t_end, "no file reached the bucket within 60 s"
            time.sleep(0.2)
        # Files are in the bucket while the recording goes on (600 s simulated: far from done).
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    stage = staging_dir(url)
    # In recording order: by text, killed_12 (still being written) sorts before killed_2 once a
    # slow upload lets the recording reach 10 files.
    staged = mcap_files(stage)
    uploaded = _objects(url)
    assert UPLOAD_MANIFEST not in uploaded and not (stage / "metadata.yaml").exists()
    # The last file was being written (or, killed between two files, just opened): never handed
    # to the uploader, since a file is handed over only once it is finished.
    finished, last = staged[:-1], staged[-1]
    assert len(finished) >= 2
    assert last.name not in uploaded, f"{last.name}, still being written, was uploaded"
    for f in finished:  # each whole in staging (and, once uploaded, the same bytes up there)
        data = f.read_bytes()
        assert data[-8:] == b"\x89MCAP0\r\n", f.name
        if f.name in uploaded:
            assert uploaded[f.name] == _sha(f), f.name
    # Nothing in the bucket but the finished files (so every object there is a whole MCAP file).
    assert {n for n in uploaded if n.endswith(".mcap")} <= {f.name for f in finished}, uploaded
    # Recovery: a complete bag from the staged files, pushed under the same URL.
    fixed = tmp_path / "killed"
    assert main(["bag", "recover", str(stage), "--out", str(fixed)]) == 0
    assert main(["storage", "push", str(fixed), url]) == 0
    download_tree(url, tmp_path / "back")
    info = bag_info(tmp_path / "back")
    assert not info["damaged"] and info["topics"]["/image_raw/compressed"]["count"] >= 60
