"""validate / info / preview: every failure mode is caught and names its file."""

from __future__ import annotations

import json
import shutil
import uuid
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgedrive.cli import main as cli
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import SAMPLES_FILE, Dataset, DatasetWriter
from edgedrive.data.inspect import (
    detect_format,
    format_info,
    info,
    preview,
    text_histogram,
    validate,
)
from edgedrive.signs import SIGN_CLASSES


def crop(value: int = 120) -> np.ndarray:
    img = np.full((CROP_HEIGHT, CROP_WIDTH, 3), value, np.uint8)
    img[:50, :200] = 255 - value
    return img


@pytest.fixture
def line_ds(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    with DatasetWriter(root, "line", split_overrides={"a": "train", "b": "val"}) as w:
        w.add(crop(), {"x": 100, "y": 112}, "a", {"condition": "nominal"})
        w.add(crop(60), {"x": 480, "y": 100}, "a", {"condition": "nominal"})
        w.add(crop(200), {"x": 900, "y": 120}, "b", {"condition": "dusk"})
    return root


def boxes_ds(root: Path) -> Path:
    img = np.full((150, 300, 3), 80, np.uint8)
    with DatasetWriter(root, "boxes") as w:
        w.add(img, {"boxes": [{"class_id": 8, "x1": 10, "y1": 20, "x2": 40, "y2": 52}]}, "s")
        w.add(img, {"boxes": [{"class_id": 2, "x1": 100, "y1": 20, "x2": 160, "y2": 80}]}, "s")
    return root


def lines_of(root: Path) -> list[dict]:
    return [json.loads(t) for t in (root / SAMPLES_FILE).read_text().splitlines()]


def write_lines(root: Path, recs: list[dict]) -> None:
    (root / SAMPLES_FILE).write_text("".join(json.dumps(r) + "\n" for r in recs))


def reasons(report) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for p in report.problems:
        out.setdefault(p.reason, []).append(p.file)
    return out


def test_a_good_dataset_validates(line_ds: Path, capsys) -> None:
    report = validate(line_ds)
    assert report.fmt == "edgedrive" and report.ok and report.checked == 3
    assert cli(["dataset", "validate", str(line_ds)]) == 0 and "OK" in capsys.readouterr().out


def test_corrupt_and_truncated_images_are_decoded_and_caught(line_ds: Path, capsys) -> None:
    ds = Dataset.open(line_ds)
    corrupt, truncated = ds.image_path(ds[0]), ds.image_path(ds[1])
    corrupt.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg" * 4)
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    report = validate(line_ds)
    r = reasons(report)
    assert r["corrupt_image"] == [str(corrupt)] and r["truncated_image"] == [str(truncated)]
    assert cli(["dataset", "validate", str(line_ds)]) == 1
    out = capsys.readouterr().out
    assert str(corrupt) in out and str(truncated) in out


def test_missing_image_and_label_outside_image(line_ds: Path) -> None:
    ds = Dataset.open(line_ds)
    ds.image_path(ds[0]).unlink()
    recs = lines_of(line_ds)
    recs[2]["label"]["x"] = 1500.0
    write_lines(line_ds, recs)
    r = reasons(validate(line_ds))
    assert r["missing_image"] == [str(ds.image_path(ds[0]))]
    assert r["label_outside_image"] == [str(line_ds / SAMPLES_FILE)]
    (outside,) = [p for p in validate(line_ds).problems if p.reason == "label_outside_image"]
    assert outside.line == 3 and "1500" in outside.detail


def test_duplicate_ids_name_both_lines(line_ds: Path) -> None:
    recs = lines_of(line_ds)
    recs[1]["id"] = recs[0]["id"]
    write_lines(line_ds, recs)
    (dup,) = [p for p in validate(line_ds).problems if p.reason == "duplicate_id"]
    assert dup.line == 2 and "line 1" in dup.detail


def test_unknown_class(tmp_path: Path) -> None:
    root = boxes_ds(tmp_path / "b")
    recs = lines_of(root)
    recs[1]["label"]["boxes"][0]["class_id"] = 10
    write_lines(root, recs)
    (p,) = validate(root).problems
    assert p.reason == "unknown_class" and p.line == 2 and "10" in p.detail


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        ({"version": 2}, "bad_version"),
        ({"format": "coco"}, "bad_format"),
        ({"task": "segmentation"}, "bad_header"),
    ],
)
def test_header_format_and_version(line_ds: Path, edit: dict, reason: str) -> None:
    hp = line_ds / "dataset.json"
    hp.write_text(json.dumps({**json.loads(hp.read_text()), **edit}))
    (p,) = validate(line_ds).problems
    assert p.reason == reason and p.file == str(hp)


def test_malformed_samples_line_is_named_by_number(line_ds: Path) -> None:
    text = (line_ds / SAMPLES_FILE).read_text().splitlines()
    text[1] = text[1][:-10]  # cut mid-object
    (line_ds / SAMPLES_FILE).write_text("\n".join(text) + "\n")
    (p,) = validate(line_ds).problems
    assert p.reason == "bad_line" and p.line == 2
    assert f"{line_ds / SAMPLES_FILE}:2: bad_line" in str(p)


def test_session_split_leak_is_caught(line_ds: Path) -> None:
    recs = lines_of(line_ds)
    recs[1]["split"] = "val" if recs[0]["split"] != "val" else "train"
    write_lines(line_ds, recs)
    assert [p.reason for p in validate(line_ds).problems] == ["split_leak"]


def test_unindexed_images_are_warnings_not_errors(line_ds: Path) -> None:
    shutil.copy(next((line_ds / "images" / "a").iterdir()), line_ds / "images" / "a" / "stray.jpg")
    report = validate(line_ds)
    assert report.ok and [w.reason for w in report.warnings] == ["unindexed_image"]


def test_validate_xy_folder_directly(tmp_path: Path) -> None:
    src = tmp_path / "xy"
    src.mkdir()
    uid = str(uuid.uuid1())
    ok = src / f"xy_100_112_{uid}.jpg"
    cv2.imwrite(str(ok), crop())
    cv2.imwrite(str(src / f"xy_200_112_{uid}.jpg"), crop())  # same uuid: duplicate id
    cv2.imwrite(str(src / "xy_12_oops.jpg"), crop())
    cv2.imwrite(str(src / f"xy_100_300_{uuid.uuid1()}.jpg"), crop())
    (src / f"xy_1_1_{uuid.uuid1()}.jpg").write_bytes(b"junk")
    assert detect_format(src) == "xy"
    r = reasons(validate(src))
    assert set(r) == {"duplicate_id", "bad_name", "label_outside_image", "corrupt_image"}
    assert r["bad_name"] == [str(src / "xy_12_oops.jpg")]
    assert cli(["dataset", "validate", str(src)]) == 1


def test_validate_yolo_folder_directly(tmp_path: Path) -> None:
    src = tmp_path / "y"
    (src / "images").mkdir(parents=True)
    (src / "labels").mkdir()
    for stem in ("a", "b", "c", "d"):
        cv2.imwrite(str(src / "images" / f"{stem}.jpg"), np.zeros((150, 300, 3), np.uint8))
    (src / "labels" / "a.txt").write_text("8 0.5 0.5 0.2 0.2\n")
    (src / "labels" / "b.txt").write_text("12 0.5 0.5 0.2 0.2\n")
    (src / "labels" / "d.txt").write_text("1 1.4 0.5 0.2 0.2\n")
    (src / "labels" / "e.txt").write_text("1 0.5 0.5 0.2 0.2\n")
    (src / "data.yaml").write_text(yaml.safe_dump({"names": list(SIGN_CLASSES)}))
    assert detect_format(src) == "yolo"
    report = validate(src)
    r = reasons(report)
    assert r == {
        "missing_image": [str(src / "labels" / "e.txt")],
        "unknown_class": [str(src / "labels" / "b.txt")],
        "missing_label": [str(src / "images" / "c.jpg")],
        "label_outside_image": [str(src / "labels" / "d.txt")],
    }
    assert report.checked == 1


def test_info_counts_and_histograms(line_ds: Path, tmp_path: Path, capsys) -> None:
    inf = info(line_ds)
    assert inf.num_samples == 3 and inf.per_split["val"] == 1
    assert inf.per_session == {"a": ("train", 2), "b": ("val", 1)} or inf.per_session["b"] == (
        "val",
        1,
    )
    assert inf.per_condition == {"dusk": 1, "nominal": 2}
    assert sorted(inf.values["x"]) == [100.0, 480.0, 900.0]
    text = format_info(inf)
    assert "x (crop px)" in text and "dusk" in text
    b = info(boxes_ds(tmp_path / "b"))
    assert (
        b.class_counts["stop"] == 1
        and b.class_counts["left_Uturn"] == 1
        and b.class_counts["bump"] == 0
    )
    assert cli(["dataset", "info", str(tmp_path / "b")]) == 0 and "stop" in capsys.readouterr().out
    assert cli(["dataset", "info", str(tmp_path / "nope")]) == 1
    assert "nope" in capsys.readouterr().err


def test_text_histogram_bars_scale_with_counts() -> None:
    lines = text_histogram([0.1, 0.1, 0.1, 0.9], bins=2, value_range=(0.0, 1.0), width=30)
    assert lines[0].count("#") == 30 and lines[1].count("#") == 10
    assert "3" in lines[0].split(")")[1] and text_histogram([]) == ["  (no values)"]


def test_preview_draws_the_point_and_boxes(line_ds: Path, tmp_path: Path) -> None:
    out = preview(line_ds, tmp_path / "sheet.png", n=1, thumb_width=480)
    sheet = cv2.imread(str(out))
    assert sheet.shape[1] == 480 and sheet.shape[0] == 112 + 16
    b, g, r = (int(v) for v in sheet[56, 50])  # label (100, 112) at half scale
    assert r > 200 and b < 60 and g < 60
    # Boxes: green outline at the box edge, caption strip under each tile.
    bp = preview(boxes_ds(tmp_path / "b"), tmp_path / "boxes.png", n=2, cols=2, thumb_width=300)
    bs = cv2.imread(str(bp))
    assert bs.shape == (150 + 16, 600, 3)
    b, g, r = (int(v) for v in bs[36, 10])  # left edge of the stop box (x1=10, y mid)
    assert g > 150 and r < 80
    assert (
        cli(["dataset", "preview", str(line_ds), "--out", str(tmp_path / "p.png"), "-n", "2"]) == 0
    )
    assert (tmp_path / "p.png").is_file()


@pytest.mark.parametrize("size", [(CROP_WIDTH, CROP_HEIGHT), (224, 224)])
def test_preview_takes_an_xy_folder_that_validate_takes(tmp_path: Path, size) -> None:
    w, h = size
    src = tmp_path / "xy"
    src.mkdir()
    img = np.full((h, w, 3), 120, np.uint8)
    x, y = w // 4, h // 2  # a quarter in from the left: (240, 112) on the 960x224 crop
    assert cv2.imwrite(str(src / f"xy_{x:03d}_{y:03d}_{uuid.uuid1()}.jpg"), img)
    if size == (CROP_WIDTH, CROP_HEIGHT):
        assert validate(src).ok  # JetBot's 224x224 needs --rescale to import; preview shows it
    out = preview(src, tmp_path / "sheet.png", n=4, thumb_width=480)
    sheet = cv2.imread(str(out))
    assert sheet.shape == (112 + 16, 480, 3)
    b, g, r = (int(v) for v in sheet[56, 120])  # the label, at half the crop's scale
    assert r > 200 and b < 60 and g < 60
    with pytest.raises(ValueError, match="--split is for edgedrive datasets"):
        preview(src, tmp_path / "s2.png", split="val")


def test_preview_takes_a_yolo_folder(tmp_path: Path) -> None:
    src = tmp_path / "yolo"
    (src / "images").mkdir(parents=True)
    (src / "labels").mkdir()
    assert cv2.imwrite(str(src / "images" / "a.jpg"), np.full((150, 300, 3), 80, np.uint8))
    (src / "labels" / "a.txt").write_text("8 0.5 0.5 0.2 0.4\n")
    out = preview(src, tmp_path / "sheet.png", n=1, thumb_width=300)
    sheet = cv2.imread(str(out))
    b, g, r = (int(v) for v in sheet[75, 120])  # the box's left edge: x1 = 0.4 * 300
    assert g > 150 and r < 80
