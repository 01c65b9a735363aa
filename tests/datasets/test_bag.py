"""rosbag2/MCAP recording, reading with three readers, error reporting and crash recovery."""

from __future__ import annotations

import math
import os
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from edgedrive.config import ConfigError
from edgedrive.data import bag_messages as bm
from edgedrive.data.bag import BagError, BagRecorder, bag_info, read_bag, recover, recover_bag
from edgedrive.data.sync import sync_messages
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Pose2D, Twist
from kill_helpers import kill_after

H, W = 48, 64


def _frame(k: int) -> np.ndarray:
    """A compressible test frame, like a rendered floor with a guide line, that differs per k."""
    img = np.full((H, W, 3), (90, 110, 120), dtype=np.uint8)
    img[:, :, 1] += (np.arange(H, dtype=np.uint8) // 4)[:, None]
    img[:, 20 + k % 30 : 28 + k % 30] = (20, 20, 20)
    return img


def _scan(t: float) -> LaserScan:
    ranges = np.linspace(0.2, 5.0, 720, dtype=np.float32)
    ranges[10] = np.inf
    return LaserScan(t, -math.pi, math.pi, 2 * math.pi / 720, 0.12, 8.0, ranges, scan_time=0.1)


def _truth(k: int) -> dict:
    return {
        "pose": {"x": 1.0 + k, "y": -2.0, "yaw": 0.25},
        "cross_track_error_m": 0.01 * k,
        "heading_error_rad": -0.1,
        "progress_m": 0.5 * k,
        "lap": k // 5,
        "line_visible": k % 2 == 0,
        "line_x_px": 480.0 if k % 2 == 0 else math.nan,
        "line_y_px": 112.0 if k % 2 == 0 else math.nan,
        "world": "oval",
        "condition": "nominal",
    }


def _record(path: Path, n: int = 6, **kw) -> BagRecorder:
    with BagRecorder(path, **kw) as rec:
        for k in range(n):
            t = 10.0 + k / 30
            rec.write_image(t, Image(t, _frame(k)))
            rec.write_twist(t, Twist(0.1, 0.01 * k))
            rec.write_car(t, CarCommand(-0.2, 0.05 * k))
            rec.write_odom(t, Odometry(t, Pose2D(0.1 * k, 0.2, 0.3), 0.1, -0.2))
            rec.write_truth(t, _truth(k))
            if k % 3 == 0:
                rec.write_scan(t, _scan(t))
    return rec


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_round_trip_all_types(tmp_path: Path, compression: str) -> None:
    bag = tmp_path / "run"
    rec = _record(bag, compression=compression)
    summary = rec.summary()
    assert summary.dropped == 0
    assert summary.messages == {
        "/image_raw": 6,
        "/cmd_vel": 6,
        "/cmd_car": 6,
        "/odom": 6,
        "/sim/ground_truth": 6,
        "/scan": 2,
    }
    assert summary.bytes_written == (bag / "run_0.mcap").stat().st_size
    if compression == "none":
        assert summary.compression_ratio < 1.0
    else:
        assert summary.compression_ratio > 1.5

    msgs = list(read_bag(bag))
    assert len(msgs) == 32
    assert [m.stamp for m in msgs] == sorted(m.stamp for m in msgs)
    by_topic: dict[str, list] = {}
    for m in msgs:
        by_topic.setdefault(m.topic, []).append(m)
    for k, m in enumerate(by_topic["/image_raw"]):
        assert m.stamp == pytest.approx(10.0 + k / 30, abs=1e-9)
        assert isinstance(m.msg, Image) and m.msg.encoding == "bgr8"
        np.testing.assert_array_equal(m.msg.data, _frame(k))
        assert m.msg.stamp == pytest.approx(m.stamp, abs=1e-9)
    assert [m.msg for m in by_topic["/cmd_vel"]] == [Twist(0.1, 0.01 * k) for k in range(6)]
    assert [m.msg for m in by_topic["/cmd_car"]] == [CarCommand(-0.2, 0.05 * k) for k in range(6)]
    odom = by_topic["/odom"][4].msg
    assert isinstance(odom, Odometry)
    assert odom.pose.x == pytest.approx(0.4) and odom.pose.yaw == pytest.approx(0.3)
    assert odom.angular_z == pytest.approx(-0.2)
    scan = by_topic["/scan"][1].msg
    np.testing.assert_array_equal(scan.ranges, _scan(0.0).ranges)
    assert scan.range_max == pytest.approx(8.0) and scan.frame_id == "laser"
    truth = [m.msg for m in by_topic["/sim/ground_truth"]]
    assert truth[3]["x"] == 4.0 and truth[3]["lap"] == 0 and truth[5]["lap"] == 1
    assert truth[3]["line_visible"] is False and math.isnan(truth[3]["line_x_px"])
    assert truth[4]["line_x_px"] == 480.0 and truth[4]["world"] == "oval"

    info = bag_info(bag)
    assert info["messages"] == 32 and info["topics"]["/scan"]["count"] == 2
    assert info["duration_s"] == pytest.approx(5 / 30, abs=1e-6)


def test_metadata_and_mcap_are_rosbag2_compatible(tmp_path: Path) -> None:
    bag = tmp_path / "run"
    _record(bag, compression="zstd")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["run_0.mcap"]
    assert meta["message_count"] == 32
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts["/image_raw"] == 6 and counts["/scan"] == 2
    types = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
        for t in meta["topics_with_message_count"]
    }
    assert types["/sim/ground_truth"] == "edgedrive_msgs/msg/GroundTruth"
    assert all(
        t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
        for t in meta["topics_with_message_count"]
    )

    with open(bag / "run_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas[bm.GROUND_TRUTH].encoding == "ros2msg"
        assert b"float64 cross_track_error_m" in schemas[bm.GROUND_TRUTH].data
        decoded = list(reader.iter_decoded_messages())
    assert len(decoded) == 32
    truths = [d for _, c, _, d in decoded if c.topic == "/sim/ground_truth"]
    assert truths[2].x == 3.0 and truths[2].world == "oval"
    images = [d for _, c, _, d in decoded if c.topic == "/image_raw"]
    assert images[0].encoding == "bgr8" and images[0].width == W and images[0].step == 3 * W

    # rosbags' AnyReader, with the schemas from the bag only (no edgedrive typestore).
    with AnyReader([bag]) as reader:
        seen = {}
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
            if conn.msgtype == bm.CAR_COMMAND:
                assert msg.steering == pytest.approx(-0.2)
        assert seen == counts


def test_jpeg_images(tmp_path: Path) -> None:
    bag = tmp_path / "jpeg"
    with BagRecorder(bag, image_format="jpeg", jpeg_quality=95) as rec:
        rec.write_image(1.0, Image(1.0, _frame(0)))
        rgb = cv2.cvtColor(_frame(1), cv2.COLOR_BGR2RGB)
        rec.write_image(2.0, Image(2.0, rgb, encoding="rgb8"))
        rec.write_image(3.0, Image(3.0, _frame(2)[:, :, 0].copy(), encoding="mono8"))
    assert rec.summary().messages == {"/image_raw/compressed": 3}
    first, second, third = (m.msg for m in read_bag(bag))
    assert first.encoding == "bgr8" and first.data.shape == (H, W, 3)
    assert np.abs(first.data.astype(int) - _frame(0)).mean() < 3.0
    assert second.encoding == "rgb8"
    assert np.abs(second.data.astype(int) - rgb).mean() < 3.0
    assert third.encoding == "mono8" and third.data.shape == (H, W)


def test_raw_mono_and_nv12(tmp_path: Path) -> None:
    bag = tmp_path / "raw"
    mono = _frame(3)[:, :, 1].copy()
    nv12 = np.arange(H * 3 // 2 * W, dtype=np.uint8).reshape(H * 3 // 2, W)
    with BagRecorder(bag) as rec:
        rec.write_image(1.0, Image(1.0, mono, encoding="mono8"))
        rec.write_image(2.0, Image(2.0, nv12, encoding="nv12"))
    a, b = (m.msg for m in read_bag(bag))
    np.testing.assert_array_equal(a.data, mono)
    assert b.encoding == "nv12" and b.height == H
    np.testing.assert_array_equal(b.data, nv12)


def test_bad_messages_are_counted(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "strict") as rec:
        with pytest.raises(BagError, match="unknown field.*speed"):
            rec.write_truth(0.0, {"x": 0.0, "y": 0.0, "yaw": 0.0, "speed": 1.0})
        with pytest.raises(BagError, match="bgr8 image data must be"):
            rec.write_image(0.0, Image(0.0, np.zeros((4, 4), np.uint8)))
        rec.write_twist(0.0, Twist())
    assert rec.summary().dropped == 2
    assert rec.summary().dropped_by_topic == {"/sim/ground_truth": 1, "/image_raw": 1}

    with BagRecorder(tmp_path / "lenient", on_error="count") as rec:
        rec.write_truth(0.0, {"y": 0.0, "yaw": 0.0})  # x missing
        rec.write_twist(-1.0, Twist())  # negative time
        rec.write_twist(0.0, Twist())
    s = rec.summary()
    assert s.dropped == 2 and s.messages == {"/cmd_vel": 1}
    assert any("required field x" in e for e in s.errors)
    assert len(list(read_bag(tmp_path / "lenient"))) == 1


def test_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="compression"):
        BagRecorder(tmp_path / "a", compression="gzip")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="jpeg_quality"):
        BagRecorder(tmp_path / "b", jpeg_quality=0)
    with pytest.raises(BagError, match="unknown kind.*camera"):
        BagRecorder(tmp_path / "c", topics={"camera": "/x"})
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "keep.txt").write_text("x")
    with pytest.raises(BagError, match="not an empty directory"):
        BagRecorder(tmp_path / "d")


def test_topic_overrides_and_filter(tmp_path: Path) -> None:
    bag = tmp_path / "ov"
    with BagRecorder(bag, topics={"image": "/camera/image_raw"}) as rec:
        rec.write_image(0.0, Image(0.0, _frame(0)))
        rec.write_twist(0.0, Twist(0.2, 0.0))
    assert [m.topic for m in read_bag(bag, topics=["/camera/image_raw"])] == ["/camera/image_raw"]
    with pytest.raises(BagError, match="no topic.*/image_raw"):
        list(read_bag(bag, topics=["/image_raw"]))


def test_foreign_and_broken_bags_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no such file"):
        list(read_bag(tmp_path / "missing"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="not a rosbag2 directory"):
        list(read_bag(tmp_path / "empty"))
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match="not a bag"):
        list(read_bag(tmp_path / "notes.txt"))
    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"PK\x03\x04" + b"\0" * 100)
    with pytest.raises(BagError, match="not an MCAP file"):
        list(read_bag(fake))
    with pytest.raises(BagError, match="not an MCAP file"):
        recover_bag(fake)

    bag = tmp_path / "cut"
    _record(bag)
    mcap_file = bag / "cut_0.mcap"
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="truncated MCAP.*bag recover"):
        list(read_bag(bag))
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="missing metadata.yaml.*bag recover"):
        list(read_bag(bag))
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: tape\n")
    with pytest.raises(BagError, match="storage_identifier 'tape'"):
        list(read_bag(bag))
    (bag / "metadata.yaml").write_text(": : :\n  - [")
    with pytest.raises(BagError, match="not a rosbag2 metadata file"):
        list(read_bag(bag))


def test_recover_complete_bag_keeps_everything(tmp_path: Path) -> None:
    bag = tmp_path / "whole"
    _record(bag)
    report = recover(bag, tmp_path / "again")
    assert report.counts == _record_counts()
    assert report.discarded_tail_bytes == 0 and report.undecodable == {}
    assert len(list(read_bag(tmp_path / "again"))) == 32


def _record_counts() -> dict[str, int]:
    return {
        "/image_raw": 6,
        "/cmd_vel": 6,
        "/cmd_car": 6,
        "/odom": 6,
        "/sim/ground_truth": 6,
        "/scan": 2,
    }


def test_recover_after_truncation_keeps_complete_chunks(tmp_path: Path) -> None:
    bag = tmp_path / "cut"
    _record(bag, n=30, chunk_size=4096)
    mcap_file = bag / "cut_0.mcap"
    data = mcap_file.read_bytes()
    (bag / "metadata.yaml").unlink()
    mcap_file.write_bytes(data[: len(data) * 2 // 3])
    report = recover(bag)
    assert report.out_dir == tmp_path / "cut_recovered"
    n = report.counts["/image_raw"]
    assert 5 < n < 30
    assert report.discarded_tail_bytes > 0 and "cut_0.mcap" in report.stop_reason
    frames = [m.msg.data for m in read_bag(report.out_dir, topics=["/image_raw"])]
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(f, _frame(k))


_CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from edgedrive.data.bag import BagRecorder
    from edgedrive.types import Image, Twist

    H, W = {H}, {W}
    rec = BagRecorder(sys.argv[1], compression="zstd", chunk_size=16384)
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < 60:  # the parent kills it long before
        t = k / 30
        frame = np.random.default_rng(k).integers(0, 256, (H, W, 3), dtype=np.uint8)
        rec.write_image(t, Image(t, frame))
        rec.write_twist(t, Twist(0.1, k * 0.01))
        k += 1
        if k % 50 == 0:
            print(k, flush=True)
    """
).format(H=H, W=W)


def test_sigkill_recording_is_recovered(tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    kill_after(_CHILD, str(bag), 300, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError, match="bag recover"):
        list(read_bag(bag))

    counts = recover_bag(bag)
    n_img, n_cmd = counts["/image_raw"], counts["/cmd_vel"]
    # ~2 frames per 16 KiB chunk: all but the chunk in memory (and what came after the
    # parent read the count) are on disk.
    assert n_img >= 300 - 10 and abs(n_img - n_cmd) <= 1

    out = tmp_path / "killed_recovered"
    with AnyReader([out]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        k = 0
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/image_raw":
                expected = np.random.default_rng(k).integers(0, 256, (H, W, 3), dtype=np.uint8)
                np.testing.assert_array_equal(np.asarray(msg.data).reshape(H, W, 3), expected)
                k += 1
    assert k == n_img
    with open(out / "killed_recovered_0.mcap", "rb") as f:
        decoded = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert len(decoded) == n_img + n_cmd
    cmds = [d.angular.z for _, c, _, d in decoded if c.topic == "/cmd_vel"]
    assert cmds == pytest.approx([0.01 * k for k in range(n_cmd)])


def test_sync_over_a_bag(tmp_path: Path) -> None:
    bag = tmp_path / "s"
    with BagRecorder(bag) as rec:
        for k in range(30):
            t = k / 30
            rec.write_image(t, Image(t, _frame(k)))
            # Commands at 10 Hz, 5 ms after a frame.
            if k % 3 == 0:
                rec.write_twist(t + 0.005, Twist(0.1, 0.01 * k))
    sets = list(sync_messages(read_bag(bag), ["/image_raw", "/cmd_vel"], slop_s=0.2))
    assert len(sets) == 10
    for s in sets:
        img, cmd = s["/image_raw"], s["/cmd_vel"]
        k = round(img.stamp * 30)
        assert cmd.angular_z == pytest.approx(0.01 * k)
        assert s.span <= 0.2


def test_recover_counts_undecodable_messages(tmp_path: Path) -> None:
    from edgedrive.data.bag.writer import BagWriter, msgdef_text

    w = BagWriter(tmp_path / "raw", "none", 4096)
    ch = w.add_channel(
        "/cmd_vel", bm.TWIST, msgdef_text(bm.TWIST), bm.typestore().hash_rihs01(bm.TWIST)
    )
    w.write(ch, 1, b"\x00\x01\x00\x00\x01")  # a CDR header and one byte: far too short
    w.write(ch, 2, bm.typestore().serialize_cdr(bm.twist_to_msg(Twist(1.0, 2.0)), bm.TWIST))
    w.close()
    report = recover(tmp_path / "raw", tmp_path / "fixed")
    assert report.counts == {"/cmd_vel": 1} and report.undecodable == {"/cmd_vel": 1}
    assert [m.msg for m in read_bag(tmp_path / "fixed")] == [Twist(1.0, 2.0)]


def test_truth_accepts_a_dataclass(tmp_path: Path) -> None:
    from dataclasses import dataclass

    @dataclass
    class Truth:
        pose: Pose2D
        cross_track_error_m: float
        lap: int

    with BagRecorder(tmp_path / "t") as rec:
        rec.write_truth(1.0, Truth(Pose2D(1.0, 2.0, 0.5), -0.03, 2))
    (m,) = read_bag(tmp_path / "t")
    assert m.msg["stamp"] == 1.0 and m.msg["y"] == 2.0 and m.msg["yaw"] == 0.5
    assert m.msg["cross_track_error_m"] == -0.03 and m.msg["lap"] == 2
    assert math.isnan(m.msg["progress_m"]) and m.msg["world"] == ""
