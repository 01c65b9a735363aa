"""The dataset format: writer, reader, label checks and session-level splits."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH, crop_to_norm
from edgedrive.data.dataset import (
    FORMAT_VERSION,
    SAMPLES_FILE,
    Dataset,
    DatasetError,
    DatasetWriter,
    DuplicateIdError,
    LabelError,
    check_label,
    line_target,
    split_for_session,
)
from edgedrive.signs import SIGN_CLASSES


def crop_image(value: int = 128, seed: int | None = None) -> np.ndarray:
    """A 960x224 BGR crop, flat or (with seed) smooth random texture."""
    if seed is None:
        return np.full((CROP_HEIGHT, CROP_WIDTH, 3), value, np.uint8)
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (7, 30, 3)).astype(np.uint8)
    import cv2

    return cv2.resize(small, (CROP_WIDTH, CROP_HEIGHT), interpolation=cv2.INTER_LINEAR)


def test_line_round_trip_keeps_labels_provenance_and_pixels(tmp_path: Path) -> None:
    img = crop_image(seed=1)
    with DatasetWriter(tmp_path / "ds", "line", image_format="png") as w:
        sid = w.add(
            img,
            {"x": 412.25, "y": 112},
            "oval1",
            {"bag": "runs/oval1", "stamp": 4.1, "world": "oval", "condition": "nominal"},
        )
        w.add(crop_image(30), {"x": 0, "y": 224}, "oval1")
    ds = Dataset.open(tmp_path / "ds")
    assert ds.task.value == "line" and ds.image_size == (CROP_WIDTH, CROP_HEIGHT)
    assert len(ds) == 2 and ds[0].id == sid
    s = ds[0]
    assert s.point() == (412.25, 112.0)
    assert s.provenance == {
        "bag": "runs/oval1",
        "stamp": 4.1,
        "world": "oval",
        "condition": "nominal",
    }
    assert ds[1].provenance["bag"] is None
    assert s.target() == crop_to_norm(412.25, 112.0) == line_target(s.label)
    loaded = ds.load_image(s)
    assert loaded.dtype == np.uint8 and loaded.shape == (CROP_HEIGHT, CROP_WIDTH, 3)
    np.testing.assert_array_equal(loaded, img)  # PNG is lossless
    header = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert header["format"] == "edgedrive-dataset" and header["version"] == FORMAT_VERSION
    assert header["counts"]["samples"] == 2


def test_jpeg_quality_is_configurable(tmp_path: Path) -> None:
    img = crop_image(seed=2)
    sizes = {}
    for q in (30, 95):
        with DatasetWriter(tmp_path / f"q{q}", "line", jpeg_quality=q) as w:
            w.add(img, {"x": 1, "y": 1}, "s")
        ds = Dataset.open(tmp_path / f"q{q}")
        sizes[q] = ds.image_path(ds[0]).stat().st_size
        err = np.abs(ds.load_image(ds[0]).astype(int) - img.astype(int)).mean()
        assert err < (12 if q == 30 else 3)
    assert sizes[30] < sizes[95]


def test_boxes_default_to_sign_classes_and_drive_accepts_both_forms(tmp_path: Path) -> None:
    img = np.zeros((150, 300, 3), np.uint8)
    with DatasetWriter(tmp_path / "b", "boxes") as w:
        w.add(img, {"boxes": [{"class_id": 8, "x1": 10, "y1": 20, "x2": 40, "y2": 52}]}, "s")
        w.add(img, {"boxes": []}, "s")
    ds = Dataset.open(tmp_path / "b")
    assert ds.classes == list(SIGN_CLASSES) and ds.classes[8] == "stop"
    assert ds[0].boxes() == [(8, 10.0, 20.0, 40.0, 52.0)] and ds[1].boxes() == []
    with DatasetWriter(tmp_path / "d", "drive") as w:
        w.add(img, {"steering": -0.2, "throttle": 0.5}, "s")
        w.add(img, {"linear_x": 0.1, "angular_z": 0.3}, "s")
        w.add(img, {"steering": 0.1, "throttle": 0.2, "linear_x": 0.1, "angular_z": 0.3}, "s")
    labels = [s.label for s in Dataset.open(tmp_path / "d")]
    assert labels[0] == {"steering": -0.2, "throttle": 0.5}
    assert labels[1] == {"linear_x": 0.1, "angular_z": 0.3}
    assert len(labels[2]) == 4


@pytest.mark.parametrize(
    ("task", "label", "needle"),
    [
        ("line", {"x": 961, "y": 10}, "outside"),
        ("line", {"x": -1, "y": 10}, "outside"),
        ("line", {"x": "5", "y": 10}, "x"),
        ("line", {"x": float("nan"), "y": 10}, "finite"),
        ("line", {"x": 5, "y": 10, "z": 1}, "unknown key"),
        ("drive", {"steering": 0.1}, "together"),
        ("drive", {"steering": 1.5, "throttle": 0.0}, "steering"),
        (
            "boxes",
            {"boxes": [{"class_id": 10, "x1": 0, "y1": 0, "x2": 5, "y2": 5}]},
            "unknown class",
        ),
        ("boxes", {"boxes": [{"class_id": 1, "x1": 9, "y1": 0, "x2": 5, "y2": 5}]}, "x1 < x2"),
        ("boxes", {"boxes": [{"class_id": 1, "x1": 0, "y1": 0, "x2": 961, "y2": 5}]}, "outside"),
    ],
)
def test_bad_labels_are_refused_with_the_field(task: str, label: dict, needle: str) -> None:
    with pytest.raises(LabelError, match=needle):
        check_label(task, label, (CROP_WIDTH, CROP_HEIGHT), 10)


def test_writer_refuses_wrong_sizes_duplicates_and_existing_datasets(tmp_path: Path) -> None:
    w = DatasetWriter(tmp_path / "ds", "line")
    with pytest.raises(ValueError, match="960x224"):
        w.add(np.zeros((224, 224, 3), np.uint8), {"x": 1, "y": 1}, "s")
    w.add(crop_image(), {"x": 1, "y": 1}, "s", sample_id="a")
    with pytest.raises(DuplicateIdError):
        w.add(crop_image(), {"x": 1, "y": 1}, "s", sample_id="a")
    w.close()
    assert len(Dataset.open(tmp_path / "ds")) == 1
    with pytest.raises(FileExistsError):
        DatasetWriter(tmp_path / "ds", "line")
    with pytest.raises(ValueError, match="task"):
        DatasetWriter(tmp_path / "x", "lines")


def test_a_crash_leaves_nothing_and_the_rerun_is_not_blocked(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), DatasetWriter(tmp_path / "ds", "line") as w:
        w.add(crop_image(), {"x": 1, "y": 1}, "s")
        raise RuntimeError("builder crashed")
    # The run wrote into a hidden sibling, which the failure removed: no ds, no leftovers.
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    with pytest.raises(DatasetError, match="not a directory"):
        Dataset.open(tmp_path / "ds")
    with DatasetWriter(tmp_path / "ds", "line") as w:  # the corrected rerun, no --overwrite
        w.add(crop_image(), {"x": 1, "y": 1}, "s")
    assert len(Dataset.open(tmp_path / "ds")) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_an_existing_dataset_names_the_flag_and_overwrite_refuses_foreign_files(
    tmp_path: Path,
) -> None:
    root = tmp_path / "ds"
    with DatasetWriter(root, "line") as w:
        w.add(crop_image(), {"x": 1, "y": 1}, "old")
    with pytest.raises(FileExistsError, match=r"already holds a dataset; pass --overwrite"):
        DatasetWriter(root, "line")
    with DatasetWriter(root, "line", overwrite=True) as w:
        assert len(Dataset.open(root)) == 1  # the old dataset stays readable until close()
        w.add(crop_image(), {"x": 2, "y": 2}, "new")
        w.add(crop_image(), {"x": 3, "y": 3}, "new")
    ds = Dataset.open(root)
    assert {s.session for s in ds} == {"new"} and len(ds) == 2
    assert not (root / "images" / "old").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    # A file the writer did not write is never replaced: --overwrite is refused, naming it.
    (root / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=r"ds: holds files .*\(notes.txt\).*--out"):
        DatasetWriter(root, "line", overwrite=True)
    assert (root / "notes.txt").read_text() == "mine" and len(Dataset.open(root)) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_the_remains_of_an_old_unfinished_dataset_are_named_as_such(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    (root / "images").mkdir(parents=True)
    (root / "samples.jsonl.partial").write_text("")
    with pytest.raises(FileExistsError, match=r"unfinished dataset .*--overwrite"):
        DatasetWriter(root, "line")
    with DatasetWriter(root, "line", overwrite=True) as w:
        w.add(crop_image(), {"x": 1, "y": 1}, "s")
    assert not (root / "samples.jsonl.partial").exists() and len(Dataset.open(root)) == 1


# ---- splits -------------------------------------------------------------------------------


def _build_sessions(root: Path, sessions: list[str], frames: int = 3) -> Dataset:
    """Sessions of near-duplicate frames plus an 'augmented' copy of each (the Donkey leak)."""
    with DatasetWriter(root, "line", val_fraction=0.3, test_fraction=0.2) as w:
        for k, name in enumerate(sessions):
            base = crop_image(seed=100 + k).astype(np.int16)
            rng = np.random.default_rng(k)
            for f in range(frames):
                frame = np.clip(base + rng.integers(-3, 4, base.shape), 0, 255).astype(np.uint8)
                w.add(frame, {"x": 400 + f, "y": 112}, name, {"condition": "nominal"})
                aug = np.clip(frame.astype(np.int16) + 20, 0, 255).astype(np.uint8)
                w.add(aug, {"x": 400 + f, "y": 112}, name, {"condition": "augmented"})
    return Dataset.open(root)


def test_sessions_land_wholly_in_one_split_and_no_near_duplicate_crosses(tmp_path: Path) -> None:
    names = [f"session{k:02d}" for k in range(16)]
    ds = _build_sessions(tmp_path / "ds", names, frames=2)
    per_session: dict[str, set[str]] = {}
    for s in ds:
        per_session.setdefault(s.session, set()).add(s.split)
    assert all(len(v) == 1 for v in per_session.values())
    train, held = ds.split("train"), ds.select(split=["val", "test"])
    assert train and held, "16 sessions at 0.3/0.2 should fill both sides"
    thumbs = {s.id: ds.load_image(s)[::8, ::8].astype(np.int16) for s in ds}

    def nearest(s_id: str, pool: list) -> float:
        return min(np.abs(thumbs[s_id] - thumbs[o.id]).mean() for o in pool if o.id != s_id)

    for s in held:
        same = [o for o in ds if o.session == s.session]
        # A near duplicate exists in its own session (so the check can see one) ...
        assert nearest(s.id, same) < 25
        # ... but never among the training frames.
        assert nearest(s.id, train) > 25


def test_adding_a_session_moves_no_other(tmp_path: Path) -> None:
    names = [f"run{k}" for k in range(10)]
    a = _build_sessions(tmp_path / "a", names, frames=1).sessions()
    b = _build_sessions(tmp_path / "b", ["new_one", *reversed(names)], frames=1).sessions()
    assert {k: b[k] for k in names} == a


def test_split_is_stable_across_processes_and_hash_seeds() -> None:
    names = [f"bag_{k}/episode_{k % 7}" for k in range(60)]
    local = [split_for_session(n, 0.2, 0.1, "salty") for n in names]
    code = (
        "import json,sys; from edgedrive.data.dataset import split_for_session as f;"
        "print(json.dumps([f(n, 0.2, 0.1, 'salty') for n in json.loads(sys.argv[1])]))"
    )
    for seed in ("0", "12345"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        out = subprocess.run(
            [sys.executable, "-c", code, json.dumps(names)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        assert json.loads(out.stdout) == local
    assert split_for_session("x", 0.2, 0.1, "salty") in ("train", "val", "test")


def test_split_fractions_count_sessions_and_salt_matters() -> None:
    names = [f"s{k}" for k in range(4000)]
    splits = [split_for_session(n, 0.1, 0.2) for n in names]
    assert abs(splits.count("val") / 4000 - 0.1) < 0.02
    assert abs(splits.count("test") / 4000 - 0.2) < 0.02
    other = [split_for_session(n, 0.1, 0.2, salt="other") for n in names]
    assert sum(a != b for a, b in zip(splits, other, strict=True)) > 400
    assert {split_for_session(n, 0.0, 0.0) for n in names[:100]} == {"train"}
    with pytest.raises(ValueError):
        split_for_session("s", 0.7, 0.5)


def test_split_overrides_pin_a_session(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "ds", "line", split_overrides={"hold": "test"}) as w:
        w.add(crop_image(), {"x": 1, "y": 1}, "hold")
    assert Dataset.open(tmp_path / "ds")[0].split == "test"


def test_reader_refuses_a_session_straddling_splits(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "ds", "line", val_fraction=0.0) as w:
        w.add(crop_image(), {"x": 1, "y": 1}, "s")
        w.add(crop_image(), {"x": 2, "y": 1}, "s")
    p = tmp_path / "ds" / SAMPLES_FILE
    lines = p.read_text().splitlines()
    rec = json.loads(lines[1])
    rec["split"] = "val"  # a per-frame split, as the Donkey write-up did
    p.write_text(lines[0] + "\n" + json.dumps(rec) + "\n")
    with pytest.raises(DatasetError, match=r"samples.jsonl:2: split_leak"):
        Dataset.open(tmp_path / "ds")


def test_reader_names_file_line_and_field(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "ds", "line") as w:
        w.add(crop_image(), {"x": 1, "y": 1}, "s")
    p = tmp_path / "ds" / SAMPLES_FILE
    rec = json.loads(p.read_text())
    rec["label"] = {"x": 1}
    p.write_text(p.read_text() + json.dumps({**rec, "id": "other"}) + "\n")
    with pytest.raises(DatasetError, match=r"samples.jsonl:2: bad_label: .*y"):
        Dataset.open(tmp_path / "ds")


def test_robot_side_data_modules_do_not_import_torch() -> None:
    code = (
        "import sys; import edgedrive.data.dataset, edgedrive.data.importers, "
        "edgedrive.data.exporters, edgedrive.data.inspect; print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_sessions_with_the_same_safe_name_do_not_collide(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "ds", "line") as w:
        a = w.add(crop_image(), {"x": 1, "y": 1}, "run 1")
        b = w.add(crop_image(), {"x": 2, "y": 1}, "run_1")
    ds = Dataset.open(tmp_path / "ds")
    assert a != b and len({s.image for s in ds}) == 2
    assert {s.session for s in ds} == {"run 1", "run_1"}
