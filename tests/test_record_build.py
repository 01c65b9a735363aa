"""The simulator -> bag -> dataset path, through the command line as a user runs it."""

import json

import pytest

from edgedrive.cli import main
from edgedrive.data.bag import bag_info, read_bag
from edgedrive.data.build import build_from_bags
from edgedrive.data.dataset import Dataset
from edgedrive.data.record import record_sim


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "oval_nominal"
    summary, facts = record_sim(out, world="oval", driver="wander", duration_s=3.0, progress=False)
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
        [bag], tmp_path / "ds", task="line", every=3, split_overrides={bag.name: "train"}
    )
    assert r.imported + r.num_skipped + r.excluded["subsampled"] == 90
    ds = Dataset.open(tmp_path / "ds")
    s = ds.samples[0]
    assert (s.width, s.height) == (960, 224)
    assert s.provenance["world"] == "oval" and s.provenance["bag"] == str(bag)
    assert {x.session for x in ds.samples} == {bag.name}


def test_build_drive_dataset_pairs_commands(bag, tmp_path):
    r = build_from_bags([bag], tmp_path / "drive", task="drive")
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
