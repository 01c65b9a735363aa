"""The formats real robots leave behind (issue 30, section 5): JetRacer folders, DonkeyCar tub
v1, tub v2 as real cars write it, the time split of one session, and the tub v2 export.

Each test builds a small folder with the quirks and checks that every one is counted by kind
and that no frame with a consistent label is lost. The real tub in ../shared/ is read in place
(never copied) when it is there.
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import (
    TAIL_SUFFIX,
    Dataset,
    DatasetWriter,
    Task,
    split_for_session,
    time_cut,
    time_split_parts,
)
from edgedrive.data.exporters import export_donkey
from edgedrive.data.importers import (
    EmptyImportError,
    ImportReport,
    ItemBuffer,
    import_dataset,
    import_jetracer_folder,
    iter_donkey_folder,
    parse_jetracer_name,
    split_import,
)
from edgedrive.data.importers.common import _drain

REAL_TUB = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "donkey-tub-carpet"


def write_jpg(path: Path, w: int, h: int, value: int = 100) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full((h, w, 3), value, np.uint8)
    img[: h // 2, : w // 3] = 255 - value
    assert cv2.imwrite(str(path), img)
    return path


# ---- JetRacer --------------------------------------------------------------------------------


def test_jetracer_names_parse_without_prefix_or_padding() -> None:
    uid = str(uuid.uuid1())
    assert parse_jetracer_name(f"112_56_{uid}.jpg") == (112, 56, uid, None)
    assert parse_jetracer_name(f"-1_7_{uid}.jpg")[:2] == (-1, 7)
    assert parse_jetracer_name(f"10_20_300_412_{uid}.jpg") == (10, 20, uid, (300, 412))
    with pytest.raises(ValueError, match=r"<x>_<y>_<uuid>"):
        parse_jetracer_name(f"xy_112_056_{uid}.jpg")


def test_jetracer_folder_clamps_edge_labels_and_counts_every_quirk(tmp_path: Path) -> None:
    src = tmp_path / "road_following"
    uids = [str(uuid.uuid1()) for _ in range(7)]
    # (category, x, y) in px of the 224x224 frame, as the notebook names the files.
    good = [("apex", 112, 56), ("apex", -1, 100), ("apex", 224, 30), ("apex", 50, 224)]
    for (cat, x, y), uid in zip(good, uids, strict=False):
        write_jpg(src / cat / f"{x}_{y}_{uid}.jpg", 224, 224)
    write_jpg(src / "speed" / f"7_8_100_200_{uids[4]}.jpg", 224, 224)  # the sensor variant
    write_jpg(src / "apex" / f"-5_10_{uids[5]}.jpg", 224, 224)  # 5 px out: not a border click
    write_jpg(src / "apex" / f"xy_100_100_{uids[6]}.jpg", 224, 224)  # a JetBot name
    (src / "apex" / f"._112_56_{uids[0]}.jpg").write_bytes(b"\x00\x05\x16\x07 AppleDouble")
    with DatasetWriter(tmp_path / "ds", "line") as w:
        rep = import_jetracer_folder(src, w)
    assert rep.imported == 5
    assert dict(rep.skipped) == {"label_outside_image": 1, "bad_name": 1}
    assert rep.quirks["label_clamped"] == 3  # x = -1, x = 224 and y = 224
    assert rep.quirks["resized"] == 5 and rep.quirks["macos_metadata"] == 1
    ds = Dataset.open(tmp_path / "ds")
    got = {s.provenance["uuid"]: s for s in ds}
    sx, sy = CROP_WIDTH / 224, CROP_HEIGHT / 224
    assert got[uids[0]].point() == pytest.approx((112 * sx, 56 * sy))
    assert got[uids[1]].point() == pytest.approx((0.0, 100 * sy))  # -1 clamped to 0
    assert got[uids[2]].point() == pytest.approx((223 * sx, 30 * sy))  # 224 clamped to 223
    assert got[uids[3]].point() == pytest.approx((50 * sx, 223 * sy))
    assert got[uids[4]].provenance["tof"] == [100, 200]
    assert got[uids[0]].session == "apex" and got[uids[4]].session == "speed"
    assert ds.image_size == (CROP_WIDTH, CROP_HEIGHT)
    assert "quirk label_clamped: 3" in rep.summary()


def test_jetracer_cli_exits_1_with_the_reason_when_nothing_imports(tmp_path: Path, capsys) -> None:
    from edgedrive.cli import main

    src = tmp_path / "jr"
    write_jpg(src / "apex" / f"xy_100_100_{uuid.uuid1()}.jpg", 224, 224)
    out = tmp_path / "ds"
    assert main(["dataset", "import", "jetracer", str(src), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "skipped bad_name: 1" in err and "dataset import jetracer" in err
    assert not out.exists()


# ---- DonkeyCar tub v1 ------------------------------------------------------------------------


def make_tub_v1(
    root: Path,
    n: int,
    size: tuple[int, int] = (160, 120),
    *,
    int_angle_every: int = 0,
    null_ms: set[int] = frozenset(),
    start: float | None = 1_550_000_000.0,
) -> None:
    """A tub v1 as DonkeyCar 2.x-3.x wrote it; record i at 50 ms, angle i/n - 0.5."""
    root.mkdir(parents=True)
    meta = {
        "inputs": ["cam/image_array", "user/angle", "user/throttle", "user/mode"],
        "types": ["image_array", "float", "float", "str"],
    }
    if start is not None:
        meta["start"] = start
    (root / "meta.json").write_text(json.dumps(meta))
    for i in range(n):
        name = f"{i}_cam-image_array_.jpg"
        write_jpg(root / name, *size, value=40 + i % 150)
        angle: float | int = round(i / n - 0.5, 4)
        if int_angle_every and i % int_angle_every == 0:
            angle = 0  # an integer where meta says float
        rec = {
            "cam/image_array": name,
            "user/angle": angle,
            "user/throttle": 0.3,
            "user/mode": "user",
            "milliseconds": None if i in null_ms else 50 * i,
        }
        (root / f"record_{i}.json").write_text(json.dumps(rec))


def test_tub_v1_int_angles_null_timestamps_and_two_image_sizes(tmp_path: Path) -> None:
    car = tmp_path / "mycar"
    make_tub_v1(car / "data" / "tub_1_19-01-01", 6, int_angle_every=3, null_ms={1, 4})
    make_tub_v1(car / "data" / "tub_2_19-01-02", 4, size=(320, 240), start=None)
    write_jpg(car / "data" / "tub_2_19-01-02" / "99_cam-image_array_.jpg", 320, 240)  # no record
    (car / "data" / "tub_2_19-01-02" / "record_7.json").write_text("{not json")
    (car / "data" / "tub_1_19-01-01" / ".DS_Store").write_bytes(b"\x00\x00\x00\x01Bud1")
    rep = import_dataset("donkey", [car], tmp_path / "ds", val_fraction=0.0)
    assert rep.imported == 10
    assert dict(rep.skipped) == {"image_without_record": 1, "bad_record": 1}
    assert rep.quirks["tub_found"] == 2
    assert rep.quirks["int_for_float"] == 2  # records 0 and 3 of the first tub
    assert rep.quirks["no_timestamp"] == 2 and rep.quirks["macos_metadata"] == 1
    assert dict(rep.sizes) == {(160, 120): 6, (320, 240): 4}
    assert "image sizes: 160x120 6, 320x240 4" in rep.summary()
    ds = Dataset.open(tmp_path / "ds")
    by_id = {s.id: s for s in ds}
    first = by_id["tub_1_19-01-01-0"]
    assert first.label == {"steering": 0.0, "throttle": 0.3}
    assert by_id["tub_1_19-01-01-5"].label["steering"] == pytest.approx(-(5 / 6 - 0.5), abs=1e-4)
    assert by_id["tub_1_19-01-01-2"].provenance["stamp"] == pytest.approx(1_550_000_000.1)
    assert by_id["tub_1_19-01-01-1"].provenance["stamp"] is None
    assert by_id["tub_2_19-01-02-3"].provenance["stamp"] == pytest.approx(0.15)
    assert (by_id["tub_2_19-01-02-3"].width, by_id["tub_2_19-01-02-3"].height) == (320, 240)
    assert ds.image_size is None  # two sizes: each sample has its own


def test_tub_v1_null_timestamps_are_split_by_index_and_say_so(tmp_path: Path) -> None:
    tub = tmp_path / "tub_3"
    make_tub_v1(tub, 300, null_ms={5, 17})
    rep = import_dataset("donkey", [tub], tmp_path / "ds", val_fraction=0.2)
    note = next(n for n in rep.notes if "split by time" in n)
    assert "ordered by index (no time stamps" in note
    ds = Dataset.open(tmp_path / "ds")
    train = sorted(s.provenance["index"] for s in ds.split("train"))
    val = sorted(s.provenance["index"] for s in ds.split("val"))
    # 0..299: val from index 239.2 on, a gap of 40 frames (2 s at 20 Hz) before it.
    assert val == list(range(240, 300)) and train == list(range(0, 200))
    assert rep.excluded["val_gap"] == 40
    assert rep.imported + rep.excluded["val_gap"] == 300


# ---- DonkeyCar tub v2 as real cars write it -------------------------------------------------


def make_real_tub_v2(root: Path) -> dict[str, object]:
    """A tub v2 named like a car's own (not 'data') with every fault real tubs have; returns
    the indexes that have a consistent label and an image (what must be imported)."""
    (root / "images").mkdir(parents=True)
    manifest = [
        ["cam/image_array", "user/angle", "user/throttle", "user/mode"],
        ["image_array", "float", "float", "str"],
        {},
        {"created_at": 1706111013.7},  # no "sessions" key, as in the real tub
        {
            "paths": ["catalog_0.catalog"],  # catalogs 1 and 3 exist too; 2 is gone
            "current_index": 4,
            "max_len": 4,
            "deleted_indexes": [2, 900, 901],  # 900 and 901 match no record
        },
    ]
    (root / "manifest.json").write_text("".join(json.dumps(m) + "\n" for m in manifest))
    recs: dict[int, list[dict]] = {0: [], 1: [], 3: []}
    for i in [*range(0, 8), *range(12, 16)]:
        rec = {
            "_index": i,
            "_session_id": "24-01-25_0",
            "_timestamp_ms": 1706111016000 + 50 * i,
            "cam/image_array": f"{i}_cam_image_array_.jpg",
            "user/angle": 0 if i == 5 else 0.1 * (i % 5),  # 5: an integer
            "user/mode": "user",
            "user/throttle": 0.4,
        }
        if i == 13:
            rec["_timestamp_ms"] = None
        recs[i // 4].append(rec)
    for n, rs in recs.items():
        text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in rs)
        (root / f"catalog_{n}.catalog").write_text(text)
    missing_image = {3, 14}
    for rs in recs.values():
        for r in rs:
            if r["_index"] not in missing_image:
                write_jpg(root / "images" / r["cam/image_array"], 160, 120, 30 + r["_index"])
    for i in (20, 21, 22):  # images with no record
        write_jpg(root / "images" / f"{i}_cam_image_array_.jpg", 160, 120)
    (root / ".DS_Store").write_bytes(b"\x00\x00\x00\x01Bud1")
    (root / "images" / ".DS_Store").write_bytes(b"\x00\x00\x00\x01Bud1")
    (root / "images" / "._0_cam_image_array_.jpg").write_bytes(b"\x00\x05\x16\x07")
    every = {r["_index"] for rs in recs.values() for r in rs}
    return {"imported": every - missing_image - {2}, "missing": missing_image}


def test_tub_v2_as_real_cars_write_it_counts_each_kind(tmp_path: Path) -> None:
    car = tmp_path / "mycar"
    truth = make_real_tub_v2(car / "tub_7_24-01-25")
    rep = import_dataset("donkey", [car], tmp_path / "ds", val_fraction=0.0)
    assert dict(rep.skipped) == {"missing_image": 2, "image_without_record": 3}
    assert dict(rep.excluded) == {"deleted": 1}
    assert rep.quirks == {
        "tub_found": 1,
        "catalog_not_in_manifest": 2,
        "catalog_gap": 1,
        "deleted_index_without_record": 2,
        "macos_metadata": 3,
        "int_for_float": 1,
        "no_timestamp": 1,
    }
    ds = Dataset.open(tmp_path / "ds")
    assert {s.provenance["index"] for s in ds} == truth["imported"]
    summary = rep.summary()
    for line in (
        "skipped image_without_record: 3",
        "skipped missing_image: 2",
        "quirk catalog_not_in_manifest: 2",
        "quirk deleted_index_without_record: 2",
    ):
        assert line in summary
    # Every reason names a file, even when another reason has many more.
    assert "20_cam_image_array_.jpg: image_without_record" in summary
    assert "3_cam_image_array_.jpg: missing_image" in summary


def test_a_folder_without_a_tub_is_one_clear_error(tmp_path: Path) -> None:
    (tmp_path / "empty" / "images").mkdir(parents=True)
    with pytest.raises(ValueError, match=r"no DonkeyCar tub here .*manifest.json.*meta.json"):
        import_dataset("donkey", [tmp_path / "empty"], tmp_path / "ds")


# ---- one session split by time ---------------------------------------------------------------


def test_time_cut_is_the_rule_build_and_benchmarks_share() -> None:
    cut = time_cut(0.0, 100.0, 0.2, gap=5.0)  # 75 % train, 5 % gap, 20 % val
    assert (cut.gap_start, cut.val_start) == (75.0, 80.0)
    assert [cut.part(t) for t in (0, 74.9, 75, 79.9, 80, 100)] == [
        "train", "train", "gap", "gap", "val", "val",
    ]  # fmt: skip
    assert time_cut(0.0, 4.0, 0.5, gap=10.0).gap == 0.5  # at most a quarter of the train part
    parts = time_split_parts([float(t) for t in range(100)], 0.2, 5.0)
    assert parts.count("val") == 20 and parts.count("gap") == 5  # 80 .. 99; 75 .. 79


def one_session_tub(root: Path, n: int, session: str) -> None:
    (root / "images").mkdir(parents=True)
    manifest = [
        ["cam/image_array", "user/angle", "user/throttle"],
        ["image_array", "float", "float"],
        {},
        {},
        {"paths": ["catalog_0.catalog"], "deleted_indexes": []},
    ]
    (root / "manifest.json").write_text("".join(json.dumps(m) + "\n" for m in manifest))
    lines = []
    for i in range(n):
        write_jpg(root / "images" / f"{i}.jpg", 32, 24, i % 200)
        rec = {
            "_index": i,
            "_session_id": session,
            "_timestamp_ms": 1_700_000_000_000 + 50 * i,  # 20 Hz
            "cam/image_array": f"{i}.jpg",
            "user/angle": 0.0,
            "user/throttle": 0.2,
        }
        lines.append(json.dumps(rec) + "\n")
    (root / "catalog_0.catalog").write_text("".join(lines))


@pytest.mark.parametrize("wanted", ["train", "val"])
def test_one_session_tub_is_split_by_time_whichever_split_its_name_hashes_to(
    tmp_path: Path, capsys, wanted: str
) -> None:
    from edgedrive.cli import main

    # A session name that the hash alone puts wholly in train (or wholly in val).
    session = next(
        f"24-01-{d:02d}_0" for d in range(1, 99) if split_for_session(f"24-01-{d:02d}_0", 0.1)
        == wanted
    )  # fmt: skip
    tub = tmp_path / "data"
    one_session_tub(tub, 400, session)  # 19.95 s
    out = tmp_path / "ds"
    assert main(["dataset", "import", "donkey", str(tub), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"{session} is split by time" in printed
    ds = Dataset.open(out)
    train = [s.provenance["stamp"] for s in ds.split("train")]
    val = [s.provenance["stamp"] for s in ds.split("val")]
    assert train and val, printed
    assert {s.session for s in ds.split("val")} == {session + TAIL_SUFFIX}
    # The last 10 % of the 19.95 s (from 17.955 s) in val, a 2 s gap left out before it.
    t0 = 1_700_000_000.0
    assert min(val) - t0 == pytest.approx(18.0) and max(train) - t0 == pytest.approx(15.95)
    assert len(val) == 40 and len(train) == 320
    assert "splits: train 320, val 40" in printed and "excluded val_gap: 40" in printed


def test_two_sessions_with_one_in_val_are_not_cut(tmp_path: Path) -> None:
    names = [f"s{d}" for d in range(200)]
    in_val = next(n for n in names if split_for_session(n, 0.5) == "val")
    in_train = next(n for n in names if split_for_session(n, 0.5) == "train")
    one_session_tub(tmp_path / "a", 30, in_val)
    one_session_tub(tmp_path / "b", 60, in_train)
    rep = import_dataset(
        "donkey", [tmp_path / "a", tmp_path / "b"], tmp_path / "ds", val_fraction=0.5
    )
    assert rep.splits["val"] == 30 and rep.splits["train"] == 60
    assert not any("split by time" in n for n in rep.notes)


def test_yolo_images_without_time_are_not_cut_and_the_note_says_why(tmp_path: Path) -> None:
    buf = ItemBuffer(Task.BOXES, ["cone"])
    from edgedrive.data.importers import iter_yolo_folder

    src = tmp_path / "y"
    for name in ("a", "b"):
        write_jpg(src / "images" / f"{name}.jpg", 64, 48)
        (src / "labels").mkdir(exist_ok=True)
        (src / "labels" / f"{name}.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    rep = ImportReport(str(src), "yolo")
    _drain(iter_yolo_folder(src, ["cone"]), buf, rep, strict=False)
    plan = split_import(
        buf.items, rep, val_fraction=0.1, test_fraction=0.0, salt="edgedrive", overrides={}
    )
    assert len(plan.items) == 2 and plan.overrides == {}
    assert "neither a time stamp nor an index" in rep.notes[-1]


# ---- tub v2 export ---------------------------------------------------------------------------


def test_donkey_export_round_trips_through_the_tub_v2_importer(tmp_path: Path) -> None:
    src = tmp_path / "drive"
    rng = np.random.default_rng(3)
    truth = {}
    with DatasetWriter(src, "drive", val_fraction=0.0) as w:
        for i in range(1205):  # a catalog of 1000 and one of 205
            sess = "lap1" if i < 700 else "lap2"
            label = {"steering": float(rng.uniform(-1, 1)), "throttle": float(rng.uniform(0, 1))}
            img = np.full((24, 32, 3), i % 250, np.uint8)
            sid = w.add(img, label, sess, {"stamp": 1000.0 + 0.05 * i})
            truth[i] = (sid, sess, label)
        w.add(np.zeros((24, 32, 3), np.uint8), {"linear_x": 0.2, "angular_z": 0.1}, "twist")
    rep = export_donkey(src, tmp_path / "tub")
    assert rep.exported == 1205 and rep.catalogs == 2
    assert [p.reason for p in rep.problems] == ["no_steering"]
    tub = tmp_path / "tub"
    lines = (tub / "manifest.json").read_text().splitlines()
    assert json.loads(lines[4])["paths"] == [f"catalog_{n}.catalog" for n in range(2)]
    assert json.loads(lines[4])["current_index"] == 1205
    # DonkeyCar seeks its catalogs by these byte lengths: they must be the lines' own.
    for n in range(2):
        raw = (tub / f"catalog_{n}.catalog").read_bytes().splitlines(keepends=True)
        meta = json.loads((tub / f"catalog_{n}.catalog_manifest").read_text())
        assert meta["line_lengths"] == [len(r) for r in raw]
        assert meta["start_index"] == 1000 * n
    first = json.loads((tub / "catalog_0.catalog").read_text().splitlines()[0])
    assert first["user/angle"] == pytest.approx(-truth[0][2]["steering"])  # +angle is right
    back = import_dataset("donkey", [tub], tmp_path / "back", val_fraction=0.0)
    assert back.imported == 1205 and back.num_skipped == 0 and not back.quirks
    got = {s.provenance["index"]: s for s in Dataset.open(tmp_path / "back")}
    for i, (_, sess, label) in truth.items():
        assert got[i].session == sess
        assert got[i].label["steering"] == pytest.approx(label["steering"], abs=1e-12)
        assert got[i].label["throttle"] == pytest.approx(label["throttle"], abs=1e-12)
        assert got[i].provenance["stamp"] == pytest.approx(1000.0 + 0.05 * i, abs=1e-3)
    orig = Dataset.open(src)
    o, b = orig.samples[0], got[0]
    assert (Dataset.open(tmp_path / "back").image_path(b).read_bytes()) == orig.image_path(
        o
    ).read_bytes()  # copied byte for byte


def test_donkey_export_puts_a_time_split_tail_back_into_its_session(tmp_path: Path) -> None:
    tub = tmp_path / "data"
    one_session_tub(tub, 400, "24-01-25_0")
    import_dataset("donkey", [tub], tmp_path / "ds", val_fraction=0.1)
    assert "24-01-25_0-tail" in {s.session for s in Dataset.open(tmp_path / "ds")}
    rep = export_donkey(tmp_path / "ds", tmp_path / "tub")
    assert dict(rep.per_session) == {"24-01-25_0": 360}
    back = import_dataset("donkey", [tmp_path / "tub"], tmp_path / "back", val_fraction=0.1)
    assert back.splits["train"] == 320 and back.splits["val"] == 40  # the same cut again


def test_cli_exports_a_drive_dataset_as_a_tub(tmp_path: Path, capsys) -> None:
    from edgedrive.cli import main

    with DatasetWriter(tmp_path / "ds", "drive") as w:
        w.add(np.zeros((24, 32, 3), np.uint8), {"steering": 0.5, "throttle": 0.2}, "s")
    args = ["dataset", "export", "donkey", str(tmp_path / "ds"), "--out", str(tmp_path / "t")]
    assert main(args) == 0
    assert "donkey export" in capsys.readouterr().out
    assert (tmp_path / "t" / "images" / "0_cam_image_array_.jpg").is_file()
    with DatasetWriter(tmp_path / "line", "line") as w:
        w.add(np.zeros((CROP_HEIGHT, CROP_WIDTH, 3), np.uint8), {"x": 1, "y": 1}, "s")
    args = ["dataset", "export", "donkey", str(tmp_path / "line"), "--out", str(tmp_path / "t2")]
    assert main(args) == 1
    assert "needs a drive dataset" in capsys.readouterr().err


# ---- the real tub in ../shared ---------------------------------------------------------------


@pytest.mark.skipif(not REAL_TUB.is_dir(), reason="the real DonkeyCar tub is in ../shared/ only")
def test_the_real_tub_counts_every_fault_its_readme_lists() -> None:
    """Read in place (nothing copied): the counts its README gives, and a time split."""
    buf = ItemBuffer(Task.DRIVE)
    rep = ImportReport(str(REAL_TUB), "donkey")
    _drain(iter_donkey_folder(REAL_TUB), buf, rep, strict=False)
    assert rep.skipped["image_without_record"] == 2724
    assert rep.skipped["missing_image"] == 1260
    assert rep.quirks["catalog_not_in_manifest"] == 13  # 19 on disk, 6 listed
    assert rep.quirks["catalog_gap"] == 7  # 6-8, 12-14, 24
    assert len(buf.items) == 18116 - 1260  # every record whose image is there
    plan = split_import(
        buf.items, rep, val_fraction=0.2, test_fraction=0.0, salt="edgedrive", overrides={}
    )
    sessions = {it.session for it in plan.items}
    assert sessions == {"24-01-25_0", "24-01-25_0" + TAIL_SUFFIX}
    assert len(plan.items) + rep.excluded["val_gap"] == 18116 - 1260


def test_an_import_of_nothing_but_quirks_is_still_an_empty_import(tmp_path: Path) -> None:
    tub = tmp_path / "data"
    (tub / "images").mkdir(parents=True)
    one_session_tub(tmp_path / "x", 1, "s")
    (tub / "manifest.json").write_text((tmp_path / "x" / "manifest.json").read_text())
    (tub / ".DS_Store").write_bytes(b"x")
    write_jpg(tub / "images" / "5.jpg", 32, 24)  # no record
    with pytest.raises(EmptyImportError, match=r"images had no record"):
        import_dataset("donkey", [tub], tmp_path / "ds")
    assert not (tmp_path / "ds").exists()


def test_dataset_build_cuts_one_bag_by_time_whichever_split_its_name_hashes_to() -> None:
    """The build's one-bag case follows the same rule: a bag whose name hashes to val had
    train empty before."""
    from edgedrive.data.build import BagPlan, _time_split

    for wanted in ("train", "val"):
        name = next(f"run{d}" for d in range(200) if split_for_session(f"run{d}", 0.2) == wanted)
        plan = BagPlan(Path(name), name, "/image_raw", "/cmd_vel", 300, 10.0, 30.0)
        cut = _time_split([plan], 0.2, {}, 2.0)
        assert cut is not None, wanted
        assert (cut[1], cut[2]) == pytest.approx((32.0, 34.0))  # 10 + 0.8 * 30, 2 s before
