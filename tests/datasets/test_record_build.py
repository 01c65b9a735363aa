"""The simulator -> bag -> dataset path, through the command line as a user runs it."""

import json

import numpy as np
import pytest

from edgedrive.cli import main
from edgedrive.data.bag import bag_info, read_bag
from edgedrive.data.build import BuildOptions, build_from_bags
from edgedrive.data.dataset import Dataset
from edgedrive.sim.record import RecordConfig, record_sim


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "oval_nominal"
    summary, facts = record_sim(
        out, RecordConfig(world="oval", driver="wander", duration_s=3.0), progress=False
    )
    assert summary.dropped == 0
    return out


def test_record_writes_every_stream(bag):
    info = bag_info(bag)["topics"]
    assert info["/image_raw/compressed"]["count"] == 90  # 3 s at 30 Hz
    assert info["/sim/ground_truth"]["count"] == 90
    assert info["/cmd_vel"]["count"] == 90
    assert info["/odom"]["count"] == 90
    assert info["/scan"]["count"] == 30  # 10 Hz
    truth = [m.msg for m in read_bag(bag, ["/sim/ground_truth"])]
    assert truth[0]["world"] == "oval" and truth[0]["condition"] == "nominal"


def test_build_line_dataset_accounts_for_every_frame(bag, tmp_path):
    r = build_from_bags(
        [bag],
        tmp_path / "ds",
        options=BuildOptions(every=3, split_overrides={bag.name: "train"}),
        task="line",
    )
    assert r.imported + r.num_skipped + r.excluded["subsampled"] == 90
    ds = Dataset.open(tmp_path / "ds")
    s = ds.samples[0]
    assert (s.width, s.height) == (960, 224)
    assert s.provenance["world"] == "oval" and s.provenance["bag"] == str(bag)
    assert {x.session for x in ds.samples} == {bag.name}


def test_build_drive_dataset_pairs_commands(bag, tmp_path):
    r = build_from_bags(
        [bag], tmp_path / "drive", options=BuildOptions(val_fraction=0.0), task="drive"
    )
    ds = Dataset.open(tmp_path / "drive")
    assert r.imported == len(ds.samples) and r.imported >= 88
    lab = ds.samples[0].label
    assert set(lab) >= {"linear_x", "angular_z"}
    # The unmatched last frame is counted, not dropped silently.
    assert r.imported + r.num_skipped == 90


def test_build_refuses_bag_without_truth_for_line(tmp_path):
    from edgedrive.data.bag import BagRecorder
    from edgedrive.types import Twist

    with BagRecorder(tmp_path / "b") as rec:
        rec.write_twist(0.0, Twist(0.1, 0.0))
    with pytest.raises(ValueError, match="no camera topic"):
        build_from_bags([tmp_path / "b"], tmp_path / "ds")


def test_cli_record_build_info_validate(tmp_path, capsys):
    bag = tmp_path / "b1"
    assert main(["record", "--world", "oval", "--duration", "1", "--out", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "dropped: 0" in out and "/image_raw/compressed" in out
    ds = tmp_path / "ds"
    assert main(["dataset", "build", str(bag), "--out", str(ds), "--val-session", "b1"]) == 0
    assert main(["dataset", "validate", str(ds)]) == 0
    assert main(["dataset", "info", str(ds)]) == 0
    header = json.loads((ds / "dataset.json").read_text())
    assert header["task"] == "line"
    # A user error is a message and an exit code, not a traceback.
    assert main(["dataset", "build", str(tmp_path / "nope"), "--out", str(tmp_path / "x")]) == 1
    assert "nope" in capsys.readouterr().err


def test_one_bag_is_split_by_time_with_a_gap_and_says_so(bag, tmp_path):
    # One session: no hash puts it in val, so build cuts its last 20% off as a val session.
    r = build_from_bags(
        [bag], tmp_path / "ds", options=BuildOptions(every=1, val_gap_s=0.5), progress=False
    )
    ds = Dataset.open(tmp_path / "ds")
    splits = {s.session: s.split for s in ds}
    assert splits == {bag.name: "train", f"{bag.name}-tail": "val"}
    train = [s.provenance["stamp"] for s in ds if s.split == "train"]
    val = [s.provenance["stamp"] for s in ds if s.split == "val"]
    assert min(val) - max(train) >= 0.5  # the gap: no near-duplicate frames across the cut
    assert 12 <= len(val) <= 20  # about 20% of 3 s at 30 Hz
    assert r.excluded["val_gap"] >= 14  # 0.5 s at 30 Hz
    assert r.imported + r.num_skipped + r.excluded["val_gap"] == 90
    assert "split by time" in r.summary() and "--val-session" in r.summary()
    assert "val " in r.summary()  # the split counts are shown


def test_a_session_placed_in_val_is_not_split(bag, tmp_path):
    r = build_from_bags(
        [bag],
        tmp_path / "ds",
        options=BuildOptions(split_overrides={bag.name: "val"}),
        progress=False,
    )
    assert not r.notes
    assert {s.split for s in Dataset.open(tmp_path / "ds")} == {"val"}
    with pytest.raises(ValueError, match=r"--val-session nope: no such session.*oval_nominal"):
        build_from_bags(
            [bag], tmp_path / "ds2", options=BuildOptions(split_overrides={"nope": "val"})
        )


def test_a_failed_build_leaves_nothing_and_the_rerun_needs_no_overwrite(bag, tmp_path, capsys):
    empty = tmp_path / "emptydir"
    empty.mkdir()
    out = tmp_path / "ds1"
    assert main(["dataset", "build", str(empty), "--out", str(out)]) == 1
    assert str(empty) in capsys.readouterr().err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["emptydir"]
    assert main(["dataset", "build", str(bag), "--out", str(out)]) == 0
    assert main(["dataset", "build", str(bag), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "already holds a dataset" in err and "--overwrite" in err and "overwrite=" not in err


def _robot_bag(path, frames=15, image_topic="/oakd/rgb/preview/image_raw"):
    """A robot's bag: its camera topic name, commands and odometry, no ground truth."""
    from edgedrive.data.bag import BagRecorder
    from edgedrive.types import Image, Twist

    img = np.full((544, 960, 3), 128, np.uint8)
    with BagRecorder(path, topics={"image": image_topic}) as rec:
        for i in range(frames):
            t = i / 15
            rec.write_image(t, Image(t, img))
            rec.write_twist(t, Twist(0.1, 0.0))
    return path


def test_a_robot_bag_for_the_line_task_says_what_exists(tmp_path, capsys):
    bag = _robot_bag(tmp_path / "tb4")
    args = ["dataset", "build", str(bag), "--image-topic", "/oakd/rgb/preview/image_raw"]
    assert main([*args, "--out", str(tmp_path / "ds")]) == 1
    err = capsys.readouterr().err
    assert "no /sim/ground_truth topic" in err and "no labelling tool" in err
    assert "--task drive" in err and "dataset import xy" in err
    assert "label them with the labeling tool" not in err


def test_robot_topic_names_are_found_listed_and_chosen_by_flag(tmp_path, capsys):
    bag = _robot_bag(tmp_path / "tb4")
    with pytest.raises(ValueError) as err:
        build_from_bags([bag], tmp_path / "ds", task="drive")
    msg = str(err.value)
    assert "/oakd/rgb/preview/image_raw (sensor_msgs/Image)" in msg and "--image-topic" in msg
    with pytest.raises(ValueError, match=r"no topic /nope \(--cmd-topic\); the bag's topics: "):
        build_from_bags(
            [bag],
            tmp_path / "ds",
            options=BuildOptions(image_topic="/oakd/rgb/preview/image_raw", cmd_topic="/nope"),
            task="drive",
        )
    args = ["dataset", "build", str(bag), "--task", "drive", "--out", str(tmp_path / "ds")]
    assert main([*args, "--image-topic", "/oakd/rgb/preview/image_raw"]) == 0
    # 15 frames: 3 of them are the gap of the time split (one bag: see the test above).
    assert len(Dataset.open(tmp_path / "ds")) == 12
