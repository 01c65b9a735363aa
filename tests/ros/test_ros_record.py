"""``edgedrive record --ros``: live topics into a bag that reads back, builds a dataset, survives a kill."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ros_support import node_env, start_node, stop_node

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TOPICS = ["/image_raw", "/odom", "/scan", "/sim/ground_truth", "/clock"]


def _record(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "edgedrive.cli",
            "record",
            "--ros",
            *TOPICS,
            "--out",
            str(out),
            *extra,
        ],
        env=node_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _sim() -> subprocess.Popen:
    # Real time, no controller: the robot stands; every topic still flows at its rate.
    return start_node(
        "sim_bridge",
        "world:=oval",
        "lockstep:=false",
        "wait_for_subscribers:=false",
        "render_crop_only:=true",
    )


def test_a_live_recording_reads_back_and_builds_a_line_dataset(tmp_path: Path):
    from edgedrive.data.bag import bag_info
    from edgedrive.data.build import BuildOptions, build_from_bags

    sim = _sim()
    bag = tmp_path / "live1"
    rec = _record(bag, "--duration", "8")
    try:
        out, _ = rec.communicate(timeout=60)
    finally:
        stop_node(sim)
    assert rec.returncode == 0, out
    info = bag_info(bag)
    counts = {t: v["count"] for t, v in info["topics"].items()}
    assert set(counts) == set(TOPICS), out
    assert counts["/image_raw"] >= 30 and counts["/odom"] >= 30, counts
    assert not info["damaged"] and not info["interrupted"]
    report = build_from_bags(
        [bag], tmp_path / "ds", options=BuildOptions(val_fraction=0.5), task="line"
    )
    assert report.imported > 0, report.summary()


def test_sigterm_closes_the_bag_and_sigkill_loses_at_most_the_open_chunk(tmp_path: Path):
    from edgedrive.data.bag import bag_info, recover

    sim = _sim()
    try:
        term, kill = tmp_path / "term", tmp_path / "kill"
        rec_t, rec_k = _record(term), _record(kill, "--chunk-seconds", "0.5")
        # Until both have finished chunks of frames (a loaded machine starts the sim slowly).
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end and not all(
            (d / f"{d.name}_0.mcap").is_file() and (d / f"{d.name}_0.mcap").stat().st_size > 500_000
            for d in (term, kill)
        ):
            time.sleep(0.2)
        time.sleep(2)
        rec_t.send_signal(signal.SIGTERM)
        rec_k.send_signal(signal.SIGKILL)
        out_t, _ = rec_t.communicate(timeout=30)
        rec_k.communicate(timeout=30)
    finally:
        stop_node(sim)
    assert rec_t.returncode == 0, out_t
    info = bag_info(term)
    assert info["interrupted"] == "SIGTERM" and info["topics"]["/image_raw"]["count"] > 0
    assert not (kill / "metadata.yaml").exists()  # killed before it could close
    r = recover(kill, tmp_path / "kill_ok")
    assert r.counts.get("/image_raw", 0) > 0, r


def test_a_live_recording_to_a_bucket_uploads_each_file_while_it_goes_on(
    tmp_path: Path, monkeypatch
):
    pytest.importorskip("s3fs")
    pytest.importorskip("moto")
    from edgedrive.data.bag import bag_info
    from edgedrive.storage import download_tree, remote, staging_dir
    from storage_servers import moto_bucket

    url = "s3://fleet/bags/live1"
    # the recorder subprocess inherits the bucket's environment
    with moto_bucket(monkeypatch, tmp_path, "fleet"):
        sim = _sim()
        try:
            # Until three files are in the bucket (a bound, not a time the test needs: under
            # load discovery alone can take seconds), then stopped as a user would.
            rec = _record(url, "--max-bag-duration", "1")
            loc, early = remote(url), set()
            t_end = time.monotonic() + 120
            while rec.poll() is None and len(early) < 3 and time.monotonic() < t_end:
                if loc.fs.exists(loc.path):
                    loc.fs.invalidate_cache()
                    early |= {n for n in loc.fs.ls(loc.path, detail=False) if n.endswith(".mcap")}
                time.sleep(0.3)
            rec.send_signal(signal.SIGTERM)
            out, _ = rec.communicate(timeout=60)
        finally:
            stop_node(sim)
        assert rec.returncode == 0, out
        assert len(early) >= 2, (early, out)  # files in the bucket before the recording ended
        assert "dropped 0" in out and "/odom" in out and "(reliable)" in out, out
        download_tree(url, tmp_path / "back")
        info = bag_info(tmp_path / "back")
        assert info["topics"]["/image_raw"]["count"] >= 30 and not info["damaged"]
        # Split every 1 s of messages: the span sets the count.
        files = len(list((tmp_path / "back").glob("*.mcap")))
        assert files >= max(2, int(info["duration_s"])), (files, info["duration_s"])
        assert not staging_dir(url).exists()


def test_recording_qos_follows_the_publishers():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from edgedrive.ros.qos import RECORD_DEPTH, recording_qos

    def offered(rel, dur=DurabilityPolicy.VOLATILE):
        return QoSProfile(depth=1, reliability=rel, durability=dur)

    R, B = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    assert recording_qos([offered(R), offered(R)]).reliability == R
    # One best-effort publisher: a reliable reader would not match it.
    assert recording_qos([offered(R), offered(B)]).reliability == B
    assert recording_qos([]).reliability == B
    latched = recording_qos([offered(R, DurabilityPolicy.TRANSIENT_LOCAL)])
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert recording_qos([offered(B)]).depth == RECORD_DEPTH > 1
