"""Bags that were damaged, killed or interrupted: recovery keeps every intact chunk, `bag info`
says what is wrong, a kill costs at most about a second, an interruption is marked (issue 13,
part 3)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from edgedrive.cli import main
from edgedrive.data.bag import (
    INTERRUPTED_KEY,
    RECOVERED_KEY,
    BagRecorder,
    bag_info,
    check_mcap,
    read_bag,
    recover,
)
from edgedrive.types import Image, Twist
from kill_helpers import kill_after

H, W = 48, 64
FPS = 30


def _frame(k: int) -> np.ndarray:
    """Incompressible, so chunk sizes are predictable; differs per k."""
    return np.random.default_rng(k).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _record(path: Path, n: int = 90, **kw) -> Path:
    """``n`` frames and commands at 30 Hz; with the default 1 s chunks, n / 30 chunks."""
    with BagRecorder(path, **kw) as rec:
        for k in range(n):
            t = k / FPS
            rec.write_image(t, Image(t, _frame(k)))
            rec.write_twist(t, Twist(0.1, 0.01 * k))
    return path / f"{path.name}_0.mcap"


def _chunks(mcap: Path) -> list:
    with open(mcap, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def _flip(mcap: Path, offset: int) -> None:
    with open(mcap, "r+b") as fh:
        fh.seek(offset)
        b = fh.read(1)
        fh.seek(offset)
        fh.write(bytes([b[0] ^ 0xFF]))


def _frames_in(bag: Path) -> list[int]:
    """The k of every frame in a bag, checked to be bit-identical to what was written."""
    ks = []
    for m in read_bag(bag, topics=["/image_raw"]):
        k = round(m.stamp * FPS)
        np.testing.assert_array_equal(m.msg.data, _frame(k))
        ks.append(k)
    return ks


def test_chunks_span_at_most_chunk_seconds_and_each_is_self_describing(tmp_path):
    mcap = _record(tmp_path / "b", n=90)
    chunks = _chunks(mcap)
    assert len(chunks) == 3  # 0-1 s, 1-2 s, 2-3 s: closed by time, not by the 4 MiB size
    for c in chunks:
        assert (c.message_end_time - c.message_start_time) * 1e-9 <= 1.0 + 1e-9
    assert check_mcap(mcap).ok


def test_a_flipped_byte_loses_one_chunk_not_the_bag(tmp_path, capsys):
    bag = tmp_path / "run"
    mcap = _record(bag, n=90)
    first, second, third = _chunks(mcap)
    _flip(mcap, first.chunk_start_offset + first.chunk_length // 2)  # inside its data

    t0 = time.perf_counter()
    assert main(["bag", "info", str(bag)]) == 1
    out = capsys.readouterr().out
    assert "DAMAGED: 1 span(s)" in out and "crc validation failed" in out
    assert "messages 0.000-1.000 s" in out and f"bag recover {bag}" in out

    fixed = tmp_path / "fixed"
    assert main(["bag", "recover", str(bag), "--out", str(fixed)]) == 0
    out = capsys.readouterr().out
    assert time.perf_counter() - t0 < 10
    r_frames = _frames_in(fixed)
    # Every frame of the second and third chunks, none of the first.
    assert r_frames == list(range(31, 90))
    # 31 frames and 30 commands: the frame at 1.0 s closes the chunk, its command opens the next.
    assert "skipped 1 damaged span(s), 61 messages lost" in out
    info = bag_info(fixed)
    assert not info["damaged"] and "1 damaged span(s) skipped" in info["recovered"]
    assert second.message_start_time < third.message_start_time  # (the layout assumed above)


def test_a_damaged_chunk_length_resynchronizes_on_the_next_chunk(tmp_path):
    mcap = _record(tmp_path / "run", n=90)
    first, _, _ = _chunks(mcap)
    _flip(mcap, first.chunk_start_offset + 3)  # a high byte of the chunk's record length
    check = check_mcap(mcap)
    assert len(check.damaged) == 1 and "resumed at offset" in check.damaged[0].reason
    report = recover(tmp_path / "run", tmp_path / "fixed")
    assert _frames_in(tmp_path / "fixed") == list(range(31, 90))
    assert report.lost == {}


def test_a_killed_recording_with_its_first_chunk_damaged_keeps_the_rest(tmp_path):
    """No summary to take the channel definitions from: the copies before each chunk serve."""
    mcap = _record(tmp_path / "run", n=90)
    first, _, third = _chunks(mcap)
    data = bytearray(mcap.read_bytes()[: third.chunk_start_offset + third.chunk_length // 2])
    data[first.chunk_start_offset + first.chunk_length // 2] ^= 0xFF
    (tmp_path / "run" / "metadata.yaml").unlink()
    mcap.write_bytes(bytes(data))
    report = recover(tmp_path / "run", tmp_path / "fixed")
    assert _frames_in(tmp_path / "fixed") == list(range(31, 61))
    assert len(report.damaged) == 1 and report.discarded_tail_bytes > 0
    assert report.lost_in_damage is None  # without a summary it cannot be known
    assert "unfinished record" in report.stop_reason


def test_garbage_is_scanned_in_bounded_time_and_nothing_salvaged_exits_1(tmp_path, capsys):
    bad = tmp_path / "junk.mcap"
    rng = np.random.default_rng(0)
    bad.write_bytes(b"\x89MCAP0\r\n" + rng.integers(0, 256, 8 << 20, dtype=np.uint8).tobytes())
    t0 = time.perf_counter()
    assert main(["bag", "recover", str(bad), "--out", str(tmp_path / "out")]) == 1
    assert time.perf_counter() - t0 < 10
    captured = capsys.readouterr()
    assert "nothing could be salvaged" in captured.err and "damaged span" in captured.out
    assert not (tmp_path / "out").exists()  # no empty bag left to be read as one
    assert main(["bag", "recover", str(bad)]) == 1  # the default sibling is removed as well
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap"]


def test_an_intact_bag_reports_no_damage_and_exits_0(tmp_path, capsys):
    _record(tmp_path / "ok", n=10)
    assert main(["bag", "info", str(tmp_path / "ok")]) == 0
    out = capsys.readouterr().out
    assert "DAMAGED" not in out and "INTERRUPTED" not in out
    info = bag_info(tmp_path / "ok")
    assert info["damaged"] is False and info["interrupted"] is None


def test_leaving_the_recorder_on_ctrl_c_marks_the_bag_interrupted(tmp_path, caplog):
    from edgedrive.sim.record import Terminated

    for exc, how in ((KeyboardInterrupt(), "SIGINT"), (Terminated(), "SIGTERM")):
        bag = tmp_path / how
        with pytest.raises(KeyboardInterrupt), BagRecorder(bag) as rec:
            rec.write_twist(0.0, Twist(0.1, 0.0))
            raise exc
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
        assert meta["rosbag2_bagfile_information"]["custom_data"][INTERRUPTED_KEY] == how
        assert bag_info(bag)["interrupted"] == how
        assert f"recording interrupted ({how})" in caplog.text


_KILLED_CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from edgedrive.data.bag import BagRecorder
    from edgedrive.types import Image

    rec = BagRecorder(sys.argv[1], compression="zstd")  # the defaults: 4 MiB, 1 s chunks
    frame = np.zeros((48, 64, 3), np.uint8)
    k = 0
    while True:  # far faster than real time: only the 1 s of log time closes chunks
        rec.write_image(k / 30, Image(k / 30, frame))
        k += 1
        if k % 10 == 0:
            print(k, flush=True)
    """
)


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
def test_a_kill_loses_at_most_about_one_second(tmp_path):
    bag = tmp_path / "killed"
    written = kill_after(_KILLED_CHILD, str(bag), 300)  # 10 s of recording
    report = recover(bag)
    kept = report.counts["/image_raw"]
    # The child wrote at least `written` frames; the open chunk holds at most 1 s (30 frames)
    # plus the one that would have closed it.
    assert kept >= written - 31, (kept, written)


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
def test_sigint_during_record_marks_the_bag_and_bag_info_shows_it(tmp_path):
    bag = tmp_path / "bag"
    edgedrive = Path(sys.executable).with_name("edgedrive")
    proc = subprocess.Popen(
        [str(edgedrive), "record", "--duration", "3600", "--out", str(bag)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        mcap = bag / "bag_0.mcap"
        while time.monotonic() < deadline and (not mcap.exists() or mcap.stat().st_size < 50_000):
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "marked as an interrupted (incomplete) session" in err
    assert "recording interrupted (SIGINT at" in err  # the log line
    how = bag_info(bag)["interrupted"]
    assert how.startswith("SIGINT at ") and how.endswith("of 3600 s simulated")
    out = subprocess.run(
        [str(edgedrive), "bag", "info", str(bag)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0 and "INTERRUPTED: SIGINT at" in out.stdout
    assert f"{RECOVERED_KEY}" not in out.stdout


def test_a_linked_metadata_file_is_never_read(tmp_path: Path) -> None:
    from edgedrive.data.bag_messages import BagError

    _record(tmp_path / "b", n=3)
    secret = tmp_path / "secret.yaml"
    secret.write_text("rosbag2_bagfile_information: {not: yours}\n")
    (tmp_path / "b" / "metadata.yaml").unlink()
    (tmp_path / "b" / "metadata.yaml").symlink_to(secret)
    with pytest.raises(BagError, match="metadata.yaml: symlink"):
        bag_info(tmp_path / "b")
