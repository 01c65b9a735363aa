"""Importers (xy_, YOLO, Donkey tub v2, the Donkey write-up's pickle) and exporters (xy_, YOLO)."""

from __future__ import annotations

import json
import os
import pickle
import time
import uuid
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import Dataset, DatasetWriter
from edgedrive.data.exporters import export_xy, export_yolo
from edgedrive.data.importers import (
    ImportSkipError,
    UnsafePickleError,
    import_dataset,
    import_donkey_tub,
    import_pickle_index,
    import_xy_folder,
    import_yolo_folder,
    load_data_pickle,
    parse_xy_name,
    round_half_up,
    uuid1_stamp,
)
from edgedrive.signs import SIGN_CLASSES


def write_jpg(path: Path, w: int, h: int, value: int = 100) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full((h, w, 3), value, np.uint8)
    img[: h // 2, : w // 3] = 255 - value  # some structure, so decoding is not trivial
    assert cv2.imwrite(str(path), img)
    return path


def make_xy_folder(
    root: Path, labels: dict[str, list[tuple[int, int]]]
) -> dict[str, tuple[int, int]]:
    """Sub-folder per session of xy_ files; returns uuid -> (x, y)."""
    out = {}
    for session, points in labels.items():
        for x, y in points:
            uid = str(uuid.uuid1())
            write_jpg(
                root / session / f"xy_{x:03d}_{y:03d}_{uid}.jpg",
                CROP_WIDTH,
                CROP_HEIGHT,
                60 + x % 100,
            )
            out[uid] = (x, y)
    return out


# ---- xy_ ------------------------------------------------------------------------------------


def test_parse_xy_name_follows_the_seed() -> None:
    uid = str(uuid.uuid1())
    assert parse_xy_name(f"xy_045_112_{uid}.jpg") == (45, 112, uid)
    assert parse_xy_name(f"xy_-01_112_{uid}.JPG")[0] == -1
    with pytest.raises(ValueError, match="xy_<x>_<y>_<uuid>"):
        parse_xy_name("frame_0001.jpg")
    assert abs(uuid1_stamp(uid) - time.time()) < 60
    assert uuid1_stamp(str(uuid.uuid4())) is None


def test_xy_import_counts_every_skip_with_its_file(tmp_path: Path) -> None:
    src = tmp_path / "xy"
    truth = make_xy_folder(src, {"oval1": [(100, 112), (480, 110)], "oval2": [(900, 100)]})
    uid = str(uuid.uuid1())
    write_jpg(src / "oval2" / "not_a_label.jpg", CROP_WIDTH, CROP_HEIGHT)
    (src / "oval2" / f"xy_010_010_{uid}.jpg").write_bytes(b"\xff\xd8 garbage")
    write_jpg(src / "oval2" / f"xy_970_100_{uuid.uuid1()}.jpg", CROP_WIDTH, CROP_HEIGHT)
    write_jpg(src / "oval2" / f"xy_100_100_{uuid.uuid1()}.jpg", 640, 480)
    with DatasetWriter(tmp_path / "ds", "line") as w:
        report = import_xy_folder(src, w, condition="lab")
    assert report.imported == 3
    assert dict(report.skipped) == {
        "bad_name": 1,
        "corrupt_image": 1,
        "label_outside_image": 1,
        "wrong_size": 1,
    }
    assert {Path(p.file).name for p in report.problems} >= {
        "not_a_label.jpg",
        f"xy_010_010_{uid}.jpg",
    }
    assert "bad_name: 1" in report.summary()
    ds = Dataset.open(tmp_path / "ds")
    got = {s.provenance["uuid"]: (s.point(), s.session) for s in ds}
    assert got == {
        u: ((float(x), float(y)), "oval1" if x < 800 else "oval2") for u, (x, y) in truth.items()
    }
    assert all(s.provenance["condition"] == "lab" and s.provenance["stamp"] > 1e9 for s in ds)
    # Bytes are copied, not re-encoded.
    s = ds[0]
    assert ds.image_path(s).read_bytes() == (src / s.provenance["source"]).read_bytes()


def test_xy_strict_turns_a_skip_into_an_error(tmp_path: Path) -> None:
    src = tmp_path / "xy"
    make_xy_folder(src, {"a": [(10, 10)]})
    write_jpg(src / "a" / "bad.jpg", CROP_WIDTH, CROP_HEIGHT)
    with (
        pytest.raises(ImportSkipError, match="bad.jpg"),
        DatasetWriter(tmp_path / "ds", "line") as w,
    ):
        import_xy_folder(src, w, strict=True)


def test_xy_rescale_maps_jetbot_224_images_onto_the_crop(tmp_path: Path) -> None:
    src = tmp_path / "jetbot"
    write_jpg(src / f"xy_112_056_{uuid.uuid1()}.jpg", 224, 224)
    with DatasetWriter(tmp_path / "ds", "line") as w:
        report = import_xy_folder(src, w, rescale=True, session="jb")
    assert report.imported == 1
    ds = Dataset.open(tmp_path / "ds")
    assert ds[0].point() == (480.0, 56.0) and ds[0].session == "jb"
    assert ds.load_image(ds[0]).shape == (CROP_HEIGHT, CROP_WIDTH, 3)


def test_xy_export_then_import_gives_back_labels_and_sessions(tmp_path: Path) -> None:
    truth = make_xy_folder(tmp_path / "xy", {"s1": [(0, 0), (959, 223)], "s2": [(480, 112)]})
    with DatasetWriter(tmp_path / "ds", "line") as w:
        import_xy_folder(tmp_path / "xy", w)
    rep = export_xy(tmp_path / "ds", tmp_path / "out")
    assert rep.exported == 3 and rep.rounded == 0
    with DatasetWriter(tmp_path / "ds2", "line") as w:
        back = import_xy_folder(tmp_path / "out", w)
    assert back.imported == 3 and back.num_skipped == 0
    a = {
        s.provenance["uuid"]: (s.point(), s.session, s.split) for s in Dataset.open(tmp_path / "ds")
    }
    b = {
        s.provenance["uuid"]: (s.point(), s.session, s.split)
        for s in Dataset.open(tmp_path / "ds2")
    }
    assert a == b and set(a) == set(truth)


def test_xy_export_rounds_half_up_and_reports_it(tmp_path: Path) -> None:
    assert [round_half_up(v) for v in (412.5, 412.49, 0.5, 2.5, -0.5, 959.6)] == [
        413,
        412,
        1,
        3,
        0,
        960,
    ]
    img = np.full((CROP_HEIGHT, CROP_WIDTH, 3), 90, np.uint8)
    with DatasetWriter(tmp_path / "ds", "line") as w:
        w.add(img, {"x": 412.5, "y": 111.7}, "s")
        w.add(img, {"x": 10, "y": 20}, "s")
    rep = export_xy(tmp_path / "ds", tmp_path / "out", by_session=False)
    assert rep.exported == 2 and rep.rounded == 1 and rep.max_rounding_px == pytest.approx(0.5)
    names = sorted(p.name.split("_")[1:3] for p in (tmp_path / "out").glob("xy_*.jpg"))
    assert names == [["010", "020"], ["413", "112"]]


# ---- YOLO -----------------------------------------------------------------------------------


def make_yolo(root: Path, labels: dict[str, str], names: object = None) -> None:
    for stem, text in labels.items():
        write_jpg(root / "images" / f"{stem}.jpg", 300, 150)
        if text is not None:
            (root / "labels").mkdir(parents=True, exist_ok=True)
            (root / "labels" / f"{stem}.txt").write_text(text)
    if names is not None:
        (root / "data.yaml").write_text(yaml.safe_dump({"names": names}))


def test_yolo_import_converts_to_pixels_and_counts_problems(tmp_path: Path) -> None:
    src = tmp_path / "signs"
    make_yolo(
        src,
        {
            "a": "8 0.5 0.5 0.2 0.4\n0 0.1 0.1 0.2 0.2\n",
            "neg": "",
            "nolabel": None,
            "badline": "8 0.5 0.5\n",
            "badclass": "10 0.5 0.5 0.1 0.1\n",
            "outside": "3 0.95 0.5 0.3 0.1\n",
        },
        names=dict(enumerate(SIGN_CLASSES)),
    )
    (src / "labels" / "orphan.txt").write_text("1 0.5 0.5 0.1 0.1\n")
    with DatasetWriter(tmp_path / "ds", "boxes") as w:
        report = import_yolo_folder(src, w)
    assert report.imported == 2
    assert dict(report.skipped) == {
        "missing_label": 1,
        "bad_label_line": 1,
        "unknown_class": 1,
        "label_outside_image": 1,
        "missing_image": 1,
    }
    by_id = {s.provenance["source"]: s for s in Dataset.open(tmp_path / "ds")}
    boxes = by_id["images/a.jpg"].boxes()
    assert boxes[0] == pytest.approx((8, 120.0, 45.0, 180.0, 105.0))
    assert boxes[1] == pytest.approx((0, 0.0, 0.0, 60.0, 30.0))
    assert by_id["images/neg.jpg"].boxes() == []


def test_yolo_import_refuses_a_different_class_list(tmp_path: Path) -> None:
    make_yolo(tmp_path / "y", {"a": "0 0.5 0.5 0.1 0.1\n"}, names=["stop", "bump"])
    with DatasetWriter(tmp_path / "ds", "boxes") as w, pytest.raises(ValueError, match="differ"):
        import_yolo_folder(tmp_path / "y", w)


def test_yolo_classes_txt_and_missing_label_as_negative(tmp_path: Path) -> None:
    src = tmp_path / "y"
    make_yolo(src, {"a": "1 0.5 0.5 0.1 0.1\n", "b": None})
    (src / "classes.txt").write_text("cone\nduck\n")
    report = import_dataset("yolo", [src], tmp_path / "ds", missing_label="empty")
    assert report.imported == 2 and report.num_skipped == 0
    ds = Dataset.open(tmp_path / "ds")
    assert ds.classes == ["cone", "duck"]


def test_yolo_export_then_import_gives_back_the_boxes(tmp_path: Path) -> None:
    img = np.zeros((150, 300, 3), np.uint8)
    boxes = [
        {"boxes": [{"class_id": 8, "x1": 10.5, "y1": 20.25, "x2": 40.0, "y2": 52.0}]},
        {
            "boxes": [
                {"class_id": 0, "x1": 0, "y1": 0, "x2": 300, "y2": 150},
                {"class_id": 9, "x1": 1, "y1": 2, "x2": 3, "y2": 4},
            ]
        },
        {"boxes": []},
    ]
    with DatasetWriter(tmp_path / "ds", "boxes", val_fraction=0.5) as w:
        for i, b in enumerate(boxes):
            w.add(img, b, f"sess{i}")
    rep = export_yolo(tmp_path / "ds", tmp_path / "yolo")
    assert rep.exported == 3
    data = yaml.safe_load((tmp_path / "yolo" / "data.yaml").read_text())
    assert data["names"] == dict(enumerate(SIGN_CLASSES)) and data["nc"] == 10
    with DatasetWriter(tmp_path / "ds2", "boxes") as w:
        back = import_yolo_folder(tmp_path / "yolo", w)
    assert back.imported == 3 and back.num_skipped == 0
    orig = {s.id: s.boxes() for s in Dataset.open(tmp_path / "ds")}
    for s in Dataset.open(tmp_path / "ds2"):
        stem = Path(s.provenance["source"]).stem
        got, want = s.boxes(), orig[stem]
        assert len(got) == len(want)
        for g, e in zip(got, want, strict=True):
            assert g[0] == e[0] and g[1:] == pytest.approx(e[1:], abs=1e-3)


# ---- Donkey tub v2 --------------------------------------------------------------------------


def make_tub(root: Path, records: list[dict], deleted: list[int]) -> None:
    (root / "images").mkdir(parents=True)
    lines = [
        json.dumps(["cam/image_array", "user/angle", "user/throttle", "user/mode"]),
        json.dumps(["image_array", "float", "float", "str"]),
        json.dumps({}),
        json.dumps({"created_at": 1700000000.0}),
        json.dumps(
            {
                "paths": ["catalog_0.catalog"],
                "current_index": len(records),
                "max_len": 1000,
                "deleted_indexes": deleted,
            }
        ),
    ]
    (root / "manifest.json").write_text("".join(ln + "\r\n" for ln in lines))
    cat = []
    for rec in records:
        cat.append(json.dumps(rec, sort_keys=True))
    (root / "catalog_0.catalog").write_text("".join(ln + "\r\n" for ln in cat))


def test_donkey_tub_honours_deleted_indexes_and_flips_steering(tmp_path: Path) -> None:
    tub = tmp_path / "tub"
    records = []
    for i in range(5):
        name = f"{i}_cam_image_array_.jpg"
        records.append(
            {
                "_index": i,
                "_session_id": "21-01-01_0" if i < 3 else "21-01-01_1",
                "_timestamp_ms": 1_600_000_000_000 + 50 * i,
                "cam/image_array": name,
                "user/angle": 0.25 * (i - 2),
                "user/throttle": 0.3,
                "user/mode": "user",
            }
        )
    make_tub(tub, records, deleted=[1])
    for i in range(5):
        if i != 3:  # record 3's image is missing
            write_jpg(tub / "images" / f"{i}_cam_image_array_.jpg", 160, 120)
    with DatasetWriter(tmp_path / "ds", "drive") as w:
        report = import_donkey_tub(tub, w)
    assert report.imported == 3
    assert dict(report.excluded) == {"deleted": 1}
    assert dict(report.skipped) == {"missing_image": 1}
    assert "3_cam_image_array_.jpg" in report.problems[0].file
    ds = Dataset.open(tmp_path / "ds")
    got = {s.provenance["index"]: s for s in ds}
    assert sorted(got) == [0, 2, 4]
    # Donkey's +angle is right; edgedrive's +steering is left.
    assert got[0].label == {"steering": 0.5, "throttle": 0.3}
    assert got[4].label["steering"] == -0.5
    assert got[4].session == "21-01-01_1" and got[0].session == "21-01-01_0"
    assert got[2].provenance["stamp"] == pytest.approx(1_600_000_000.1)
    assert ds.image_size == (160, 120)


# ---- the Donkey write-up's pickle -----------------------------------------------------------


def test_donkey_pickle_of_plain_lists_imports(tmp_path: Path) -> None:
    d = tmp_path / "session_a"
    names = [f"{1522480000000000000 + k * 10**8}.png" for k in range(3)]
    d.mkdir()
    for n in names:
        assert cv2.imwrite(str(d / n), np.full((70, 200, 3), 50, np.uint8))
    index = {
        "images": [f"/media/ssd/amr/{n}" for n in names],  # robot-side absolute paths
        "control_commands": [[0.5, -0.1], [0.4, 0.0], [0.3, 0.2]],
    }
    (d / "predictions.pickle").write_bytes(pickle.dumps(index, protocol=2))
    with DatasetWriter(tmp_path / "ds", "drive") as w:
        report = import_pickle_index(d / "predictions.pickle", w)
    assert report.imported == 3 and report.num_skipped == 0
    ds = Dataset.open(tmp_path / "ds")
    assert [s.label for s in ds] == [
        {"steering": -0.1, "throttle": 0.5},
        {"steering": 0.0, "throttle": 0.4},
        {"steering": 0.2, "throttle": 0.3},
    ]
    assert ds[0].session == "session_a"
    assert ds[1].provenance["stamp"] == pytest.approx(1522480000.1)


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204 - the pickle protocol hook
        return (os.system, (f"touch {self.marker}",))


def test_malicious_pickle_is_refused_and_never_runs(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    p = tmp_path / "predictions.pickle"
    p.write_bytes(pickle.dumps({"images": [_Evil(marker)], "control_commands": [[0, 0]]}))
    with pytest.raises(
        UnsafePickleError, match=r"contains Python objects \((posix|os|nt)\.system\)"
    ):
        load_data_pickle(p)
    with DatasetWriter(tmp_path / "ds", "drive") as w, pytest.raises(UnsafePickleError):
        import_pickle_index(p, w)
    assert not marker.exists()


def test_numpy_pickle_is_refused_with_advice(tmp_path: Path) -> None:
    p = tmp_path / "np.pickle"
    p.write_bytes(
        pickle.dumps({"images": np.array(["a.png"]), "control_commands": np.zeros((1, 2))})
    )
    with pytest.raises(UnsafePickleError, match=r"tolist"):
        load_data_pickle(p)


def test_pickle_length_mismatch_is_reported(tmp_path: Path) -> None:
    d = tmp_path / "s"
    d.mkdir()
    assert cv2.imwrite(str(d / "1.png"), np.zeros((10, 10, 3), np.uint8))
    (d / "i.pickle").write_bytes(
        pickle.dumps({"images": ["1.png", "2.png"], "control_commands": [[0.1, 0.1]]})
    )
    with DatasetWriter(tmp_path / "ds", "drive") as w:
        report = import_pickle_index(d / "i.pickle", w)
    assert report.imported == 1
    assert dict(report.skipped) == {"length_mismatch": 1, "missing_label": 1}


def test_import_dataset_merges_several_folders(tmp_path: Path) -> None:
    make_xy_folder(tmp_path / "day1", {"a": [(5, 5)]})
    make_xy_folder(tmp_path / "day2", {"b": [(6, 6)], "c": [(7, 7)]})
    report = import_dataset("xy", [tmp_path / "day1", tmp_path / "day2"], tmp_path / "ds")
    assert report.imported == 3 and set(report.sessions) == {"a", "b", "c"}
    with pytest.raises(ValueError, match="expected one of"):
        import_dataset("coco", [tmp_path], tmp_path / "x")


# ---- the command line -----------------------------------------------------------------------


def test_cli_imports_a_jetbot_folder_with_rescale(tmp_path: Path, capsys) -> None:
    from edgedrive.cli import main

    src = tmp_path / "jetbot"
    for x, y in [(112, 56), (30, 200)]:
        write_jpg(src / f"xy_{x:03d}_{y:03d}_{uuid.uuid1()}.jpg", 224, 224)
    out = tmp_path / "ds"
    # 224x224 without --rescale: nothing usable, so no dataset and a non-zero exit.
    assert main(["dataset", "import", "xy", str(src), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "nothing usable to import" in err and "skipped wrong_size: 2" in err
    assert "--rescale" in err and not out.exists()
    args = ["dataset", "import", "xy", str(src), "--out", str(out), "--rescale"]
    assert main(args) == 0
    ds = Dataset.open(out)
    assert sorted(s.point() for s in ds) == [(480.0 * 30 / 112, 200.0), (480.0, 56.0)]
    assert main(["dataset", "import", "yolo", str(src), "--out", str(tmp_path / "y"), "--rescale"])
    assert "--rescale is for xy folders" in capsys.readouterr().err


def test_cli_imports_a_yolo_folder_with_missing_labels_as_negatives(tmp_path: Path, capsys) -> None:
    from edgedrive.cli import main

    src = tmp_path / "y"
    make_yolo(src, {"a": "1 0.5 0.5 0.1 0.1\n", "b": None})
    (src / "classes.txt").write_text("cone\nduck\n")
    assert main(["dataset", "import", "yolo", str(src), "--out", str(tmp_path / "d1")]) == 0
    assert "skipped missing_label: 1" in capsys.readouterr().out
    args = ["dataset", "import", "yolo", str(src), "--out", str(tmp_path / "d2")]
    assert main([*args, "--missing-label", "empty"]) == 0
    assert len(Dataset.open(tmp_path / "d2")) == 2
