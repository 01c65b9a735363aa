"""A bag split into several MCAP files (rosbag2's --max-bag-duration / --max-bag-size): every
finished file is complete on its own, the bag reads back whole, and recovery keeps the order."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edgedrive.data.bag import BagRecorder, bag_info, read_bag, recover
from edgedrive.data.bag.layout import mcap_files
from edgedrive.data.bag_messages import BagError
from edgedrive.types import Image, Twist


def _frame(i: int) -> Image:
    rng = np.random.default_rng(i)
    return Image(stamp=i * 0.1, data=rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))


def test_split_by_duration_finishes_complete_files_as_it_goes(tmp_path: Path) -> None:
    finished: list[Path] = []

    def on_file(p: Path) -> None:
        # Each file handed over is a whole MCAP file: magic at both ends.
        data = p.read_bytes()
        assert data[:8] == data[-8:] == b"\x89MCAP0\r\n"
        finished.append(p)

    with BagRecorder(tmp_path / "b", chunk_seconds=0.5, split_seconds=2.0, on_file=on_file) as rec:
        for i in range(120):  # 12 s of log time, 10 Hz
            rec.write_image(i * 0.1, _frame(i))
            rec.write_twist(i * 0.1, Twist(0.1, 0.01 * i))
            if i == 60:
                assert len(finished) >= 2  # handed over while the recording goes on
    names = [p.name for p in finished]
    assert names == [f"b_{k}.mcap" for k in range(len(names))] and len(names) >= 5
    assert [p.name for p in mcap_files(tmp_path / "b")] == names
    info = bag_info(tmp_path / "b")
    assert info["topics"]["/image_raw"]["count"] == 120 and not info["damaged"]
    stamps = [m.stamp for m in read_bag(tmp_path / "b", ["/cmd_vel"])]
    assert stamps == pytest.approx([i * 0.1 for i in range(120)])
    # Each file's own span is at most the split plus one chunk.
    import yaml

    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    files = meta["rosbag2_bagfile_information"]["files"]
    assert sum(f["message_count"] for f in files) == 240
    assert all(f["duration"]["nanoseconds"] <= 2.6e9 for f in files)


def test_split_by_size_and_bad_limits(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "s", compression="none", split_bytes=40_000) as rec:
        for i in range(40):
            rec.write_image(i * 0.1, _frame(i))  # 9 kB a frame
            rec.flush()
    files = mcap_files(tmp_path / "s")
    assert len(files) >= 5
    # A file goes past the limit by at most one chunk.
    assert all(f.stat().st_size < 40_000 + 12_000 for f in files)
    assert bag_info(tmp_path / "s")["messages"] == 40
    with pytest.raises(Exception, match="split_seconds"):
        BagRecorder(tmp_path / "bad", split_seconds=0.0)
    with pytest.raises(Exception, match="split_bytes"):
        BagRecorder(tmp_path / "bad2", split_bytes=10)


def test_a_killed_split_recording_recovers_in_order(tmp_path: Path) -> None:
    script = f"""
import time, numpy as np
from edgedrive.data.bag import BagRecorder
from edgedrive.types import Twist
rec = BagRecorder({str(tmp_path / "k")!r}, chunk_seconds=0.2, split_seconds=1.0)
i = 0
while True:
    rec.write_twist(i * 0.05, Twist(0.1, float(i)))
    i += 1
    if i == 300:
        print("ready", flush=True)
    time.sleep(0.001)
"""
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        time.sleep(0.2)
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
    files = mcap_files(tmp_path / "k")
    assert len(files) >= 12  # 15 s of log time in 1 s files: beyond _9, so name order matters
    with pytest.raises(BagError, match="bag recover"):
        bag_info(tmp_path / "k")
    r = recover(tmp_path / "k", tmp_path / "k_ok")
    n = r.counts["/cmd_vel"]
    assert n >= 280
    values = [m.msg.angular_z for m in list(read_bag(tmp_path / "k_ok", ["/cmd_vel"]))]
    assert values == [float(i) for i in range(n)]  # nothing lost before the open chunk, in order
