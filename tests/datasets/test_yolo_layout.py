"""YOLO import as users have it: a Roboflow/Ultralytics root with data.yaml naming the splits."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgedrive.cli import main
from edgedrive.data.dataset import Dataset
from edgedrive.data.importers import EmptyImportError, import_dataset, parse_yolo_lines
from edgedrive.signs import SIGN_CLASSES

ROBOFLOW_SPLITS = {"train": "../train/images", "val": "../valid/images", "test": "../test/images"}


def write_split(root: Path, folder: str, labels: dict[str, str | None]) -> None:
    """``root/folder/images/<stem>.jpg`` (300x150) with ``root/folder/labels/<stem>.txt``."""
    for stem, text in labels.items():
        img = root / folder / "images" / f"{stem}.jpg"
        img.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(img), np.full((150, 300, 3), 128, np.uint8))
        if text is not None:
            (root / folder / "labels").mkdir(parents=True, exist_ok=True)
            (root / folder / "labels" / f"{stem}.txt").write_text(text)


def roboflow(root: Path, names: object, labels: dict[str, dict[str, str | None]], **extra) -> Path:
    for folder, files in labels.items():
        write_split(root, folder, files)
    (root / "data.yaml").write_text(yaml.safe_dump({**ROBOFLOW_SPLITS, **extra, "names": names}))
    return root


def test_the_splits_come_from_data_yaml_with_the_valid_folder(tmp_path: Path) -> None:
    src = roboflow(
        tmp_path / "signs",
        list(SIGN_CLASSES),
        {
            "train": {"a": "8 0.5 0.5 0.2 0.2\n", "b": "0 0.5 0.5 0.1 0.1\n", "c": ""},
            "valid": {"d": "9 0.5 0.5 0.2 0.2\n"},
            "test": {"e": "1 0.5 0.5 0.2 0.2\n", "f": ""},
        },
    )
    rep = import_dataset("yolo", [src], tmp_path / "ds")
    assert rep.imported == 6 and rep.num_skipped == 0
    assert rep.splits == {"train": 3, "val": 1, "test": 2}
    ds = Dataset.open(tmp_path / "ds")
    assert ds.classes == list(SIGN_CLASSES)
    assert ds.sessions() == {"signs/train": "train", "signs/valid": "val", "signs/test": "test"}
    (d,) = ds.split("val")
    assert d.boxes() == [pytest.approx((9, 120.0, 60.0, 180.0, 90.0))]


def test_ultralytics_paths_relative_to_path_and_lists(tmp_path: Path) -> None:
    root = tmp_path / "u"
    write_split(root, "data/train1", {"a": "8 0.5 0.5 0.2 0.2\n"})
    write_split(root, "data/train2", {"b": "8 0.5 0.5 0.2 0.2\n"})
    write_split(root, "data/val", {"c": "8 0.5 0.5 0.2 0.2\n"})
    spec = {
        "path": "data",
        "train": ["train1/images", "train2/images"],
        "val": "val/images",
        "names": {i: n for i, n in enumerate(SIGN_CLASSES)},
    }
    (root / "data.yaml").write_text(yaml.safe_dump(spec))
    rep = import_dataset("yolo", [root], tmp_path / "ds")
    assert rep.splits == {"train": 2, "val": 1, "test": 0}


def test_a_path_from_another_machine_and_a_split_outside_are_not_read(tmp_path: Path) -> None:
    root = tmp_path / "r"
    write_split(root, "train", {"a": "8 0.5 0.5 0.2 0.2\n"})
    write_split(tmp_path, "elsewhere", {"x": "8 0.5 0.5 0.2 0.2\n"})
    spec = {"path": "/content/datasets/r", "train": "train/images", "val": "../elsewhere/images"}
    (root / "data.yaml").write_text(yaml.safe_dump({**spec, "names": list(SIGN_CLASSES)}))
    rep = import_dataset("yolo", [root], tmp_path / "ds")
    assert rep.imported == 1 and rep.splits["val"] == 0
    notes = "\n".join(rep.notes)
    assert "path: /content/datasets/r is not inside" in notes
    assert "val: ../elsewhere/images: not found" in notes


def test_names_in_another_order_are_remapped_by_name(tmp_path: Path) -> None:
    # The user's class 0 is "Stop", class 1 "left-turn": the project's 8 and 1.
    src = roboflow(
        tmp_path / "y",
        ["Stop", "left-turn"],
        {"train": {"a": "0 0.5 0.5 0.2 0.2\n1 0.2 0.2 0.1 0.1\n"}, "valid": {}, "test": {}},
    )
    import_dataset("yolo", [src], tmp_path / "ds")
    (s,) = Dataset.open(tmp_path / "ds")
    assert [b[0] for b in s.boxes()] == [
        SIGN_CLASSES.index("stop"),
        SIGN_CLASSES.index("left_turn"),
    ]


def test_an_unknown_name_is_reported_and_its_boxes_left_out(tmp_path: Path, capsys) -> None:
    src = roboflow(
        tmp_path / "y",
        ["stop", "person"],
        {"train": {"a": "0 0.5 0.5 0.2 0.2\n1 0.2 0.2 0.1 0.1\n", "b": "1 0.5 0.5 0.2 0.2\n"}},
    )
    assert main(["dataset", "import", "yolo", str(src), "--out", str(tmp_path / "ds")]) == 0
    out = capsys.readouterr().out
    assert "boxes left out, class 'person' is not a dataset class: 2" in out
    assert "'person' match none of the dataset's classes" in out
    a, b = Dataset.open(tmp_path / "ds")
    assert [x[0] for x in a.boxes()] == [SIGN_CLASSES.index("stop")] and b.boxes() == []


def test_a_polygon_line_becomes_its_bounding_box_and_is_counted(tmp_path: Path) -> None:
    poly = "8 0.1 0.2 0.4 0.2 0.4 0.6 0.1 0.6\n"
    src = roboflow(
        tmp_path / "y", list(SIGN_CLASSES), {"train": {"a": poly + "9 0.5 0.5 0.2 0.2\n"}}
    )
    rep = import_dataset("yolo", [src], tmp_path / "ds")
    assert rep.polygons == 1
    assert "polygons turned into their bounding boxes: 1" in rep.summary()
    (s,) = Dataset.open(tmp_path / "ds")
    assert s.boxes()[0] == pytest.approx((8, 30.0, 30.0, 120.0, 90.0))
    with pytest.raises(ValueError, match="no area"):
        parse_yolo_lines("0 0.1 0.1 0.1 0.1 0.1 0.1\n", (300, 150), 10)
    with pytest.raises(ValueError, match="polygon"):
        parse_yolo_lines("0 0.1 0.1 0.2 0.2 0.3\n", (300, 150), 10)


def test_zero_samples_exit_non_zero_saying_why(tmp_path: Path, capsys) -> None:
    # The split folders' images with no labels/ anywhere: nothing to import.
    src = tmp_path / "y"
    for folder in ("train", "valid"):
        write_split(src, folder, {f"{folder}{i}": None for i in range(5)})
    (src / "data.yaml").write_text(yaml.safe_dump({**ROBOFLOW_SPLITS, "names": ["stop"]}))
    code = main(["dataset", "import", "yolo", str(src), "--out", str(tmp_path / "ds")])
    assert code != 0
    err = capsys.readouterr().err
    assert "0 samples: 10 images had no label file (missing_label)" in err
    assert "--missing-label empty" in err
    assert not (tmp_path / "ds").exists()
    with pytest.raises(EmptyImportError):
        import_dataset("yolo", [src], tmp_path / "ds")


def test_two_splits_naming_one_folder_are_refused(tmp_path: Path) -> None:
    root = tmp_path / "y"
    write_split(root, "all", {"a": "8 0.5 0.5 0.2 0.2\n"})
    spec = {"train": "all/images", "val": "all/images", "names": list(SIGN_CLASSES)}
    (root / "data.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(ValueError, match="one split only"):
        import_dataset("yolo", [root], tmp_path / "ds")
