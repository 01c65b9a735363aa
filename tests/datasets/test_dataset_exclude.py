"""dataset exclude / include: reversible excluded ranges that training and info honour."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edgedrive.cli import main
from edgedrive.data.dataset import EXCLUSIONS_FILE, Dataset, DatasetError, DatasetWriter
from edgedrive.data.dataset import exclusions as ex
from edgedrive.data.inspect import info


@pytest.fixture
def ds(tmp_path):
    """Two sessions of 20 frames at 10 Hz (stamps from 100 s and 500 s), drive labels."""
    root = tmp_path / "ds"
    img = np.full((24, 32, 3), 128, np.uint8)
    with DatasetWriter(root, "drive", split_overrides={"b": "val"}) as w:
        for session, t0 in (("a", 100.0), ("b", 500.0)):
            for i in range(20):
                w.add(
                    img,
                    {"steering": 0.0, "throttle": 0.3},
                    session,
                    {"stamp": t0 + i * 0.1},
                    sample_id=f"{session}{i:02d}",
                )
    return root


def ids(samples):
    return sorted(s.id for s in samples)


def test_a_range_is_left_out_kept_on_disk_and_comes_back(ds):
    before = Dataset.open(ds)
    rec, fresh = ex.exclude(ds, before.all_samples, "a", 0.5, 0.9, "bumped the wall")
    # 0.5 .. 0.9 s from the first frame, both ends included: frames 5..9.
    assert ids(fresh) == [f"a{i:02d}" for i in range(5, 10)]
    after = Dataset.open(ds)
    assert len(after) == 35 and len(after.excluded) == 5
    assert {xid for _, xid in after.excluded} == {rec.id}
    assert len(after.all_samples) == 40  # nothing deleted
    assert all((ds / s.image).is_file() for s, _ in after.excluded)
    ex.include(ds, rec.id)
    assert len(Dataset.open(ds)) == 40
    log = [json.loads(line) for line in (ds / EXCLUSIONS_FILE).read_text().splitlines()]
    assert [r["op"] for r in log] == ["exclude", "include"]
    assert log[0]["reason"] == "bumped the wall" and log[1]["reverses"] == rec.id


def test_the_whole_session_without_ends(ds):
    ex.exclude(ds, Dataset.open(ds).all_samples, "b", None, None, "blurry")
    d = Dataset.open(ds)
    assert {s.session for s in d} == {"a"} and d.split("val") == []


def test_bad_requests_name_what_exists(ds):
    samples = Dataset.open(ds).all_samples
    with pytest.raises(DatasetError, match="no session 'c'.*a, b"):
        ex.exclude(ds, samples, "c", None, None, "x")
    with pytest.raises(DatasetError, match=r"no frame.*0\.\.1\.9 s"):
        ex.exclude(ds, samples, "a", 5.0, 6.0, "x")
    with pytest.raises(DatasetError, match="not an exclusion in force"):
        ex.include(ds, "x7")
    rec, _ = ex.exclude(ds, samples, "a", None, 0.2, "x")
    ex.include(ds, rec.id)
    with pytest.raises(DatasetError, match="not an exclusion in force"):
        ex.include(ds, rec.id)  # twice


def test_a_dry_run_writes_nothing(ds):
    _, fresh = ex.exclude(ds, Dataset.open(ds).all_samples, "a", 1.0, None, "x", dry_run=True)
    assert len(fresh) == 10
    assert not (ds / EXCLUSIONS_FILE).exists() and len(Dataset.open(ds)) == 40


def test_a_damaged_log_is_an_error_naming_file_and_line(ds):
    (ds / EXCLUSIONS_FILE).write_text(
        '{"id": "x1", "op": "exclude", "at": "now", "reason": "r", "session": "a"}\n'
        '{"id": "x2", "op": "exclude", "at": "now", "reason": "r"}\n'
    )
    with pytest.raises(DatasetError, match=r"exclusions.jsonl:2: .*needs a session"):
        Dataset.open(ds)
    assert main(["dataset", "validate", str(ds)]) == 1


def test_info_counts_exclusions(ds):
    ex.exclude(ds, Dataset.open(ds).all_samples, "a", None, 0.95, "wrong turn")
    inf = info(ds)
    assert inf.num_samples == 30 and inf.excluded == {"a": 10}
    assert inf.per_session["a"] == ("train", 10)
    assert "wrong turn" in inf.exclusions[0]


def test_cli_exclude_list_preview_include(ds, tmp_path, capsys):
    png = tmp_path / "x.png"
    args = ["dataset", "exclude", str(ds), "--session", "a", "--from", "1", "--reason", "slow"]
    assert main([*args, "--dry-run", "--preview", str(png)]) == 0
    out = capsys.readouterr().out
    assert "would exclude 10 frames" in out and png.is_file()
    assert main(args) == 0
    assert "edgedrive dataset include" in capsys.readouterr().out
    assert main(["dataset", "exclude", str(ds), "--list"]) == 0
    assert "x1: session a 1..end (slow): 10 frames" in capsys.readouterr().out
    assert main(["dataset", "info", str(ds)]) == 0
    assert "10 excluded" in capsys.readouterr().out
    assert main(["dataset", "include", str(ds), "x1"]) == 0
    assert "40 frames in use" in capsys.readouterr().out
    assert main(["dataset", "exclude", str(ds), "--session", "a"]) == 1
    assert "--reason" in capsys.readouterr().err
