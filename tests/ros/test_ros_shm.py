"""Fast DDS segments of killed processes are removed from /dev/shm; live ones never are."""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edgedrive.ros.shm import MIN_AGE_S, remove_stale_segments


def _segment(directory: Path, hexid: str, size: int = 4096, age_s: float = 60.0) -> Path:
    segment = directory / f"fastrtps_{hexid}"
    segment.write_bytes(b"\0" * size)
    lock = directory / f"fastrtps_{hexid}_el"
    lock.touch()
    old = time.time() - age_s
    os.utime(lock, (old, old))
    return lock


def test_only_unlocked_old_segments_go_and_are_counted(tmp_path):
    dead = _segment(tmp_path, "00a088b524863b57", size=8192)
    live = _segment(tmp_path, "11b8b5c37c7d0b74")
    young = _segment(tmp_path, "2223fc4cd8f8e573", age_s=MIN_AGE_S / 2)
    port = tmp_path / "fastrtps_port7411"  # ports are reused by the next participant: kept
    port.write_bytes(b"p")
    (tmp_path / "fastrtps_port7411_el").touch()
    other = tmp_path / "lttng-ust-wait-6"
    other.touch()
    fd = os.open(live, os.O_RDONLY)  # a live participant's lock: another open file's flock
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        found = remove_stale_segments(tmp_path)
        again = remove_stale_segments(tmp_path)
    finally:
        os.close(fd)
    assert (found.removed, found.size_bytes, found.failed) == (1, 8192, [])
    assert not dead.exists() and not (tmp_path / "fastrtps_00a088b524863b57").exists()
    for kept in (live, young, port, other, tmp_path / "fastrtps_11b8b5c37c7d0b74"):
        assert kept.exists(), kept
    assert "removed 1 stale Fast DDS shared-memory segment (0 MB" in found.message()
    assert again.message() is None  # nothing left to say


def test_a_missing_directory_is_nothing_to_do(tmp_path):
    found = remove_stale_segments(tmp_path / "absent")
    assert (found.removed, found.failed, found.message()) == (0, [], None)


def test_a_lock_that_cannot_be_read_is_left_alone_and_not_called_stale(tmp_path, monkeypatch):
    import edgedrive.ros.shm as shm

    lock = _segment(tmp_path, "44a088b524863b57")

    def refuse(path):
        raise PermissionError(13, "Permission denied")  # another user's lock file

    monkeypatch.setattr(shm, "_held", refuse)
    found = remove_stale_segments(tmp_path)
    assert (found.removed, found.failed, found.message()) == (0, [], None)
    assert lock.exists() and (tmp_path / "fastrtps_44a088b524863b57").exists()


def test_a_segment_that_cannot_be_removed_is_named(tmp_path, monkeypatch):
    _segment(tmp_path, "33a088b524863b57")

    def refuse(self, missing_ok=False):
        raise PermissionError(13, "Operation not permitted")

    monkeypatch.setattr(Path, "unlink", refuse)
    found = remove_stale_segments(tmp_path)
    assert found.removed == 0
    assert found.failed == [("fastrtps_33a088b524863b57", "Operation not permitted")]
    assert "could not remove 1 stale segment (first: fastrtps_33a088b524863b57" in (found.message())


def _segments() -> set[str]:
    return {n for n in os.listdir("/dev/shm") if n.startswith("fastrtps_") and len(n) == 25}


def _locked_by(pid: int) -> set[str]:
    """The segments whose ``_el`` lock ``pid`` holds (from /proc/locks, by inode): that
    process's own, not those other test processes make meanwhile."""
    inodes = set()
    for line in Path("/proc/locks").read_text().splitlines():
        f = line.split()
        if len(f) >= 6 and f[1] == "FLOCK" and f[4] == str(pid):
            inodes.add(int(f[5].rsplit(":", 1)[1]))
    mine = set()
    for name in _segments():
        with contextlib.suppress(FileNotFoundError):
            if os.stat(f"/dev/shm/{name}_el").st_ino in inodes:
                mine.add(name)
    return mine


@pytest.mark.ros
def test_a_killed_node_s_segment_is_removed_by_the_next_context():
    """A real Fast DDS participant killed with SIGKILL leaves its segment; the next
    edgedrive context (in a process of its own, as a restarted node is) removes it."""
    from ros_support import node_env, start_python

    code = (
        "import time\n"
        "from edgedrive.ros.context import ros_context\n"
        "import rclpy\n"
        "with ros_context() as ctx:\n"
        "    node = rclpy.create_node('doomed', context=ctx)\n"
        "    print('up', flush=True)\n"
        "    time.sleep(60)\n"
    )
    proc = start_python(code)
    try:
        assert proc.stdout.readline().strip() == "up", proc.stderr.read()
        left = _locked_by(proc.pid)
        assert left, f"the participant locked no shared-memory segment: {_segments()}"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    assert left <= _segments()  # still there: nothing in Fast DDS removes them
    past = time.time() - 2 * MIN_AGE_S  # old enough to be judged without waiting
    for name in left:
        os.utime(f"/dev/shm/{name}_el", (past, past))
    out = subprocess.run(
        [sys.executable, "-c", code.replace("time.sleep(60)", "pass")],
        capture_output=True, text=True, timeout=60, env=node_env(),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    # Gone; another worker's node starting meanwhile may have been the one to remove them.
    assert not (left & _segments()), (left, out.stderr)
