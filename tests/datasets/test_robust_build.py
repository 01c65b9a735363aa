"""`dataset build` never yields a silent nothing and never drops frames by a name clash
(issue 13, part 4)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from edgedrive.cli import main
from edgedrive.data.bag import INTERRUPTED_KEY, BagRecorder
from edgedrive.data.build import BuildOptions, build_from_bags
from edgedrive.data.dataset import Dataset
from edgedrive.sim.record import RecordConfig, record_sim
from edgedrive.types import Image

FRAMES = 30


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "run"
    summary, _ = record_sim(out, RecordConfig(world="oval", duration_s=FRAMES / 30), progress=False)
    assert summary.dropped == 0
    return out


def _copy(bag: Path, dst: Path) -> Path:
    """The bag under another folder name (its .mcap renamed to match, as rosbag2 names it)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(bag, dst)
    old = f"{bag.name}_0.mcap"
    new = f"{dst.name}_0.mcap"
    if old != new:
        (dst / old).rename(dst / new)
        meta = dst / "metadata.yaml"
        meta.write_text(meta.read_text().replace(old, new))
    return dst


def _edit_metadata(bag: Path, edit) -> None:
    meta = bag / "metadata.yaml"
    data = yaml.safe_load(meta.read_text())
    edit(data["rosbag2_bagfile_information"])
    meta.write_text(yaml.safe_dump(data, sort_keys=False))


def test_every_topic_of_the_wrong_type_is_an_error_naming_them(sim_bag, tmp_path, capsys):
    bag = _copy(sim_bag, tmp_path / "imu")

    def all_imu(info: dict) -> None:
        for t in info["topics_with_message_count"]:
            t["topic_metadata"]["type"] = "sensor_msgs/msg/Imu"

    _edit_metadata(bag, all_imu)
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(bag), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "/image_raw/compressed is a sensor_msgs/msg/Imu" in err
    assert "a camera topic is one of sensor_msgs/msg/Image" in err and "--image-topic" in err
    assert "/sim/ground_truth (sensor_msgs/Imu)" in err  # every topic found, with its type
    assert not out.exists()


def test_a_ground_truth_topic_of_the_wrong_type_is_an_error(sim_bag, tmp_path):
    bag = _copy(sim_bag, tmp_path / "gt")

    def wrong_truth(info: dict) -> None:
        for t in info["topics_with_message_count"]:
            if t["topic_metadata"]["name"] == "/sim/ground_truth":
                t["topic_metadata"]["type"] = "std_msgs/msg/String"

    _edit_metadata(bag, wrong_truth)
    with pytest.raises(ValueError, match=r"/sim/ground_truth is a std_msgs/msg/String, not a"):
        build_from_bags([bag], tmp_path / "ds")


def test_frames_listed_but_not_read_are_counted(sim_bag, tmp_path):
    bag = _copy(sim_bag, tmp_path / "short")

    def more_frames(info: dict) -> None:  # metadata.yaml promises frames the file lacks
        for t in info["topics_with_message_count"]:
            if t["topic_metadata"]["name"] == "/image_raw/compressed":
                t["message_count"] += 5

    _edit_metadata(bag, more_frames)
    r = build_from_bags([bag], tmp_path / "ds", options=BuildOptions(val_fraction=0.0))
    assert r.skipped["unread"] == 5 and r.imported + r.num_skipped == FRAMES + 5


def test_a_build_with_no_usable_frame_exits_1_with_the_reasons(tmp_path, capsys):
    bag = tmp_path / "blind"
    frame = np.zeros((544, 960, 3), np.uint8)
    truth = {
        **dict.fromkeys(("x", "y", "yaw", "cross_track_error_m", "heading_error_rad"), 0.0),
        **{"progress_m": 0.0, "lap": 0, "world": "oval", "condition": "nominal"},
        **{"line_visible": False, "line_x_px": math.nan, "line_y_px": math.nan},
    }
    with BagRecorder(bag) as rec:
        for k in range(5):
            rec.write_image(k / 30, Image(k / 30, frame))
            rec.write_truth(k / 30, truth)
    out = tmp_path / "ds"
    assert main(["dataset", "build", str(bag), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "no sample could be built from 1 bag(s)" in err
    assert "/image_raw with /sim/ground_truth" in err and "line_not_visible" in err
    assert not out.exists()


def test_bags_in_folders_of_one_name_are_separate_sessions(sim_bag, tmp_path, capsys):
    a = _copy(sim_bag, tmp_path / "day1" / "run")
    b = _copy(sim_bag, tmp_path / "day2" / "run")
    out = tmp_path / "ds"
    args = ["dataset", "build", str(a), str(b), "--out", str(out), "--val-session", "day2_run"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert f"{a} is session day1_run" in printed and f"{b} is session day2_run" in printed
    assert "0 skipped" in printed
    ds = Dataset.open(out)
    sessions = {s.session for s in ds.samples}
    assert sessions == {"day1_run", "day2_run"}
    per = {n: sum(s.session == n for s in ds.samples) for n in sessions}
    assert per == {"day1_run": FRAMES, "day2_run": FRAMES}  # nothing dropped or merged
    assert {s.split for s in ds.samples if s.session == "day2_run"} == {"val"}


def test_the_same_bag_twice_is_an_error(sim_bag, tmp_path):
    with pytest.raises(ValueError, match="bag given twice"):
        build_from_bags([sim_bag, sim_bag], tmp_path / "ds")


def test_an_interrupted_bag_is_built_with_a_note(sim_bag, tmp_path):
    bag = _copy(sim_bag, tmp_path / "cut")
    _edit_metadata(bag, lambda info: info["custom_data"].update({INTERRUPTED_KEY: "SIGINT"}))
    r = build_from_bags([bag], tmp_path / "ds", options=BuildOptions(val_fraction=0.0))
    assert r.imported == FRAMES
    assert any("interrupted (SIGINT): session cut is incomplete" in n for n in r.notes)
