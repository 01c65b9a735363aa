"""Fuzz: each importer's index (issue 13, part 6).

xy_ file names and image bytes, YOLO label lines and data.yaml, Donkey tub manifests and
catalogs, the Donkey pickle index (random bytes and small generated pickles of lists, dicts and
strings); and the quirky folders real robots leave (issue 30): JetRacer names at and past the
frame's border, tub v1 records, tub v2 folders with catalogs the manifest forgot, stray deleted
indexes, images without records and macOS files, where every frame with a consistent label
must be imported. ``import_dataset`` (and ``validate`` where it reads the format) must write a
dataset, raise a project error (EmptyImportError when nothing was importable) or count the
skips; never another exception, never open or copy the sentinel outside the source.

Fixed cases already tested explicitly: tests/datasets/test_safety_inputs.py (ASCII digits only
in xy_ names and YOLO numbers, Donkey fields of the wrong type, deep nesting, pickles declaring
a terabyte), tests/datasets/test_safety_paths.py (links and paths leaving the folder),
tests/datasets/test_importers.py (object pickles refused unrun).
"""

from __future__ import annotations

import json
import pickle
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

import fuzz_strategies as fz
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.importers import import_dataset
from edgedrive.data.inspect import validate
from edgedrive.signs import SIGN_CLASSES
from fuzz_strategies import (
    assert_sentinel_safe,
    bounded,
    fuzz_settings,
    hostile_paths,
    json_values,
    make_sentinel,
    mutated,
    mutated_tree,
    watch_sentinel,
)

UID = "0e6f6c1a-0000-1000-8000-000000000001"
JPG = fz.jpeg_bytes(CROP_WIDTH, CROP_HEIGHT)
SMALL = fz.jpeg_bytes(64, 48)


def sentinel_of(work: Path) -> Path:
    return work / f"{fz.SENTINEL_MARK}_dir" / f"{fz.SENTINEL_MARK}.jpg"


def run_import(fmt: str, src: Path, work: Path, **kw) -> None:
    out = work / "out"
    with watch_sentinel():
        how, rep = bounded(lambda: import_dataset(fmt, [src], out, **kw))
        if how == "ok":
            assert rep.imported > 0
            assert all(isinstance(r, str) and n > 0 for r, n in rep.skipped.items())
        if fmt in ("xy", "yolo") and src.is_dir():
            bounded(lambda: validate(src, fmt))
    assert_sentinel_safe(out, result=rep)


name_part = st.one_of(
    st.integers(-5, 2000).map(str),
    st.text(max_size=6),
    st.sampled_from(["", "٣", "1e3", "0x1", " 1", "+1", "00012"]),
)


@fuzz_settings(40)
@given(data=st.data())
def test_xy_names_and_images(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        src = work / "xy"
        src.mkdir()
        make_sentinel(work)
        for i in range(data.draw(st.integers(1, 4))):
            x, y = data.draw(name_part), data.draw(name_part)
            uid = data.draw(st.sampled_from([UID, UID[:-1] + str(i), "zz", ""]))
            ext = data.draw(st.sampled_from([".jpg", ".png", ".JPG", ""]))
            name = f"xy_{x}_{y}_{uid}{ext}".replace("/", "_").replace("\x00", "_")
            body = data.draw(st.one_of(st.just(JPG), mutated(JPG), st.binary(max_size=200)))
            try:
                (src / name).write_bytes(body)
            except OSError:
                continue  # a name the file system refuses
        (src / f"xy_10_10_{UID[:-1]}9.jpg").symlink_to(sentinel_of(work))
        run_import("xy", src, work)


yolo_line = st.one_of(
    st.lists(
        st.one_of(
            st.integers(-2, 12).map(str),
            st.floats(-2, 2, allow_nan=False).map(lambda v: f"{v:.4f}"),
            st.sampled_from(["nan", "inf", "-0", "1e999", "٣", "", "x"]),
        ),
        max_size=7,
    ).map(" ".join),
    st.text(max_size=30),
    st.just("0 0.5 0.5 0.2 0.2"),
)


@fuzz_settings(40)
@given(data=st.data())
def test_yolo_label_lines_and_data_yaml(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        src = work / "yolo"
        (src / "images").mkdir(parents=True)
        (src / "labels").mkdir()
        make_sentinel(work)
        for i in range(2):
            (src / "images" / f"a{i}.jpg").write_bytes(
                data.draw(st.one_of(st.just(SMALL), mutated(SMALL)))
            )
            lines = data.draw(st.lists(yolo_line, max_size=4))
            raw = "\n".join(lines).encode("utf-8", "surrogatepass")
            (src / "labels" / f"a{i}.txt").write_bytes(raw)
        (src / "images" / "link.jpg").symlink_to(sentinel_of(work))
        (src / "labels" / "link.txt").write_text("0 0.5 0.5 0.2 0.2\n")
        kind = data.draw(st.integers(0, 3))
        if kind == 0:
            names = data.draw(mutated_tree({"names": list(SIGN_CLASSES), "nc": 10}))
            (src / "data.yaml").write_text(yaml.safe_dump(names))
        elif kind == 1:
            text = data.draw(fz.yaml_texts())
            (src / "data.yaml").write_text(text, "utf-8", "surrogatepass")
        elif kind == 2:
            (src / "classes.txt").write_text("\n".join(data.draw(st.lists(st.text(max_size=8)))))
        run_import("yolo", src, work, missing_label=data.draw(st.sampled_from(["skip", "empty"])))


MANIFEST = [
    ["cam/image_array", "user/angle", "user/throttle"],
    ["image_array", "float", "float"],
    {},
    {},
    {"paths": ["catalog_0.catalog"], "deleted_indexes": []},
]


@fuzz_settings(50)
@given(data=st.data())
def test_donkey_manifests_and_catalogs(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        tub = work / "tub"
        (tub / "images").mkdir(parents=True)
        make_sentinel(work)
        (tub / "images" / "0_cam.jpg").write_bytes(SMALL)
        (tub / "images" / "1_cam.jpg").symlink_to(sentinel_of(work))
        man = MANIFEST
        if data.draw(st.booleans()):
            man = data.draw(mutated_tree(MANIFEST))
        text = "".join(json.dumps(ln) + "\n" for ln in man)
        if data.draw(st.integers(0, 4)) == 0:
            text = data.draw(mutated(text.encode())).decode("utf-8", "replace")
        (tub / "manifest.json").write_text(text)
        recs = []
        for i in range(3):
            rec = {
                "_index": i,
                "cam/image_array": f"{i}_cam.jpg",
                "user/angle": 0.1,
                "user/throttle": 0.2,
                "_timestamp_ms": 1000 + i,
                "_session_id": "s",
            }
            act = data.draw(st.integers(0, 3))
            if act == 0:
                rec["cam/image_array"] = data.draw(hostile_paths)
            elif act == 1:
                rec = data.draw(mutated_tree(rec))
            elif act == 2:
                rec = data.draw(json_values)
            recs.append(json.dumps(rec))
        (tub / "catalog_0.catalog").write_text("\n".join(recs) + "\n")
        run_import("donkey", tub, work)


pickle_index = st.fixed_dictionaries(
    {
        "images": st.lists(st.one_of(hostile_paths, st.just("0.png"), json_values), max_size=3),
        "control_commands": st.lists(
            st.one_of(st.lists(st.floats(-2, 2) | st.integers(-2, 2), max_size=3), json_values),
            max_size=3,
        ),
    }
)


@fuzz_settings(60)
@given(
    payload=st.one_of(
        st.binary(max_size=200),
        st.tuples(json_values, st.integers(0, 5)).map(lambda t: pickle.dumps(t[0], t[1])),
        st.tuples(pickle_index, st.integers(0, 5)).map(lambda t: pickle.dumps(t[0], t[1])),
    )
)
def test_pickle_index(payload: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        src = work / "donkey_pickle"
        src.mkdir()
        make_sentinel(work)
        (src / "0.png").write_bytes(fz.png_bytes(32, 16))
        (src / "link.jpg").symlink_to(sentinel_of(work))
        (src / "index.pickle").write_bytes(payload)
        run_import("pickle", src / "index.pickle", work)


JR = fz.jpeg_bytes(224, 224)


@fuzz_settings(40)
@given(data=st.data())
def test_jetracer_names_at_the_border_and_images(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        src = work / "road_following"
        make_sentinel(work)
        good = 0
        for i in range(data.draw(st.integers(1, 5))):
            cat = data.draw(st.sampled_from(["apex", "speed", "."]))
            x, y = data.draw(st.integers(-3, 227)), data.draw(st.integers(-3, 227))
            name_x = data.draw(st.one_of(st.just(str(x)), name_part))
            uid = UID[:-2] + f"{i:02d}"
            prefix = data.draw(st.sampled_from(["", "", "._", "xy_"]))
            name = f"{prefix}{name_x}_{y}_{uid}.jpg".replace("/", "_").replace("\x00", "_")
            body = data.draw(st.one_of(st.just(JR), mutated(JR), st.binary(max_size=100)))
            (src / cat).mkdir(parents=True, exist_ok=True)
            try:
                (src / cat / name).write_bytes(body)
            except OSError:
                continue
            if prefix == "" and name_x == str(x) and body is JR and -1 <= x <= 224 >= y >= -1:
                good += 1  # a consistent label: it must come in
        (src / f"5_5_{UID}.jpg").symlink_to(sentinel_of(work))
        out = work / "out"
        with watch_sentinel():
            how, rep = bounded(lambda: import_dataset("jetracer", [src], out))
        assert_sentinel_safe(out, result=rep)
        if good:
            assert how == "ok" and rep.imported >= good, rep


V1_META = {"inputs": ["cam/image_array", "user/angle", "user/throttle"],
           "types": ["image_array", "float", "float"], "start": 1.5e9}  # fmt: skip


@fuzz_settings(40)
@given(data=st.data())
def test_donkey_v1_meta_and_records(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        tub = work / "car" / data.draw(st.sampled_from(["data", "tub_1_19-01-01", "x y"]))
        tub.mkdir(parents=True)
        make_sentinel(work)
        meta = data.draw(st.one_of(st.just(V1_META), mutated_tree(V1_META)))
        (tub / "meta.json").write_text(json.dumps(meta))
        good = 0
        for i in range(3):
            img = f"{i}_cam-image_array_.jpg"
            (tub / img).write_bytes(SMALL)
            rec = {"cam/image_array": img, "user/angle": 0.1, "user/throttle": 0.2,
                   "milliseconds": data.draw(st.sampled_from([50 * i, None, "x"]))}  # fmt: skip
            act = data.draw(st.integers(0, 4))
            if act == 0:
                rec["cam/image_array"] = data.draw(hostile_paths)
            elif act == 1:
                rec = data.draw(mutated_tree(rec))
            elif act == 2:
                rec["user/angle"] = data.draw(st.sampled_from([0, 1, -1, 0.5]))  # ints too
            (tub / f"record_{i}.json").write_text(json.dumps(rec))
            good += act in (2, 3, 4) and meta == V1_META
        (tub / "link.jpg").symlink_to(sentinel_of(work))
        (tub / ".DS_Store").write_bytes(b"\x00\x00\x00\x01Bud1")
        out = work / "out"
        with watch_sentinel():
            how, rep = bounded(lambda: import_dataset("donkey", [work / "car"], out))
        assert_sentinel_safe(out, result=rep)
        if good:
            assert how == "ok" and rep.imported >= good, rep  # a mutated record may be good too


@fuzz_settings(40)
@given(data=st.data())
def test_donkey_v2_folders_as_real_cars_leave_them(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        tub = work / "mycar" / data.draw(st.sampled_from(["data", "tub_3", "data 2"]))
        (tub / "images").mkdir(parents=True)
        make_sentinel(work)
        n_cat = data.draw(st.integers(1, 3))
        listed = data.draw(st.lists(st.integers(0, 3), max_size=3, unique=True))
        deleted = data.draw(st.lists(st.integers(-2, 12), max_size=4))
        man = [*MANIFEST[:4], {"paths": [f"catalog_{c}.catalog" for c in listed],
                               "deleted_indexes": deleted}]  # fmt: skip
        (tub / "manifest.json").write_text("".join(json.dumps(ln) + "\n" for ln in man))
        good = 0
        for c in range(n_cat):
            recs = []
            for k in range(2):
                i = 2 * c + k
                rec = {"_index": i, "cam/image_array": f"{i}_cam.jpg", "user/angle": 0.1,
                       "user/throttle": 0.2, "_session_id": "s",
                       "_timestamp_ms": data.draw(st.sampled_from([1000 + i, None]))}  # fmt: skip
                if data.draw(st.booleans()):
                    (tub / "images" / f"{i}_cam.jpg").write_bytes(SMALL)
                    good += i not in deleted
                recs.append(json.dumps(rec))
            (tub / f"catalog_{c}.catalog").write_text("\n".join(recs) + "\n")
        for extra in data.draw(st.lists(st.integers(20, 25), max_size=2, unique=True)):
            (tub / "images" / f"{extra}_cam.jpg").write_bytes(SMALL)  # no record
        (tub / ".DS_Store").write_bytes(b"\x00\x00\x00\x01Bud1")
        (tub / "images" / "._0_cam.jpg").write_bytes(b"\x00\x05\x16\x07")
        (tub / "images" / "30_cam.jpg").symlink_to(sentinel_of(work))
        out = work / "out"
        with watch_sentinel():
            how, rep = bounded(lambda: import_dataset("donkey", [work / "mycar"], out))
        assert_sentinel_safe(out, result=rep)
        # Every record whose image is there and that is not deleted comes in, listed or not.
        if good:
            assert how == "ok" and rep.imported + rep.excluded.get("val_gap", 0) == good, rep
        else:
            assert how == "error"


def test_regression_a_first_donkey_record_leaving_the_tub(tmp_path: Path) -> None:
    tub = tmp_path / "tub"
    (tub / "images").mkdir(parents=True)
    (tub / "images" / "1_cam.jpg").write_bytes(SMALL)
    (tub / "manifest.json").write_text("".join(json.dumps(ln) + "\n" for ln in MANIFEST))
    recs = [
        {"_index": i, "cam/image_array": n, "user/angle": 0.1, "user/throttle": 0.2}
        for i, n in enumerate(["../x.jpg", "1_cam.jpg"])
    ]
    (tub / "catalog_0.catalog").write_text("".join(json.dumps(r) + "\n" for r in recs))
    how, rep = bounded(lambda: import_dataset("donkey", [tub], tmp_path / "out"))
    assert how == "ok" and rep.skipped["outside_root"] == 1


@fuzz_settings(30)
@given(data=st.data())
def test_lerobot_info_and_tables(data: st.DataObject) -> None:
    """A LeRobot v3 export with its info.json's tree, a table's bytes or a data column
    mutated: a dataset or a project error, never another exception or a read outside."""
    pytest.importorskip("pyarrow", reason="pyarrow is not installed (LeRobot's Parquet tables)")
    import pyarrow as pa
    import pyarrow.parquet as pq

    from edgedrive.data.dataset import DatasetWriter
    from edgedrive.data.exporters import export_lerobot

    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        make_sentinel(work)
        with DatasetWriter(work / "ds", "drive") as w:
            for i in range(3):
                w.add(np.full((24, 32, 3), 50 * i, np.uint8), {"steering": 0.1, "throttle": 0.2},
                      "s", {"stamp": 0.05 * i})  # fmt: skip
        src = work / "lr"
        export_lerobot(work / "ds", src)
        what = data.draw(st.integers(0, 3))
        info_path = src / "meta/info.json"
        if what == 0:
            info = data.draw(mutated_tree(json.loads(info_path.read_text())))
            info_path.write_text(json.dumps(info))
        elif what == 1:
            table = data.draw(st.sampled_from(["data", "meta/episodes"]))
            p = src / table / "chunk-000/file-000.parquet"
            p.write_bytes(data.draw(mutated(p.read_bytes())))
        elif what == 2:
            p = src / "data/chunk-000/file-000.parquet"
            t = pq.read_table(p).to_pydict()
            col = data.draw(st.sampled_from(sorted(t)))
            t[col] = [data.draw(st.sampled_from([None, -1, 10**6, 0.5])) for _ in t[col]]
            try:
                pq.write_table(pa.table(t), p)
            except (pa.ArrowException, TypeError, ValueError):
                return  # a column pyarrow itself will not write
        else:
            link = src / "videos/observation.images.front/chunk-000/file-000.mp4"
            link.unlink()
            link.symlink_to(sentinel_of(work))
        run_import("lerobot", src, work)
