"""Data safety, part 3: hostile file contents are counted problems or clear errors.

A lying index, a decompression bomb, a pickle declaring a terabyte, a Donkey ``_index`` that is
a list, JSON nested 100,000 deep, digits of other scripts, and imports that yield nothing: each
built in tmp_path, each answered with the file, the field (or line) and what was expected.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

import edgedrive.data.importers.pickle_index as importers
from edgedrive.cli import main
from edgedrive.cli import main as cli
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import (
    HEADER_FILE,
    SAMPLES_FILE,
    Dataset,
    DatasetError,
    DatasetWriter,
    ImageFileError,
    probe_image,
    read_image_bgr,
)
from edgedrive.data.exporters import export_xy, export_yolo
from edgedrive.data.importers import (
    EmptyImportError,
    import_dataset,
    import_donkey_tub,
    import_xy_folder,
    load_data_pickle,
    parse_xy_name,
)
from edgedrive.data.inspect import info, validate

UID = "0e6f6c1a-0000-1000-8000-000000000001"
DEEP = "[" * 100_000


def jpg(path: Path, w: int = CROP_WIDTH, h: int = CROP_HEIGHT) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full((h, w, 3), 90, np.uint8)
    img[: h // 2, : w // 3] = 200
    assert cv2.imwrite(str(path), img)
    return path


def bomb_png(path: Path, w: int = 30000, h: int = 30000) -> Path:
    """A valid PNG header declaring w x h px, with almost no data: under 200 bytes."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data + chunk(b"IEND", b""))
    assert path.stat().st_size < 200
    return path


def reasons(problems) -> dict[str, int]:
    out: dict[str, int] = {}
    for p in problems:
        out[p.reason] = out.get(p.reason, 0) + 1
    return out


# ---- a lying index ----------------------------------------------------------------------------


def lying_ds(root: Path) -> Path:
    """A boxes dataset whose index says 300x150 but whose images are 600x300."""
    img = np.full((300, 600, 3), 80, np.uint8)
    box = {"boxes": [{"class_id": 1, "x1": 10, "y1": 10, "x2": 50, "y2": 60}]}
    with DatasetWriter(root, "boxes") as w:
        w.add(img, box, "s")
        w.add(img, box, "s")
    header = json.loads((root / HEADER_FILE).read_text())
    header["image_size"] = [300, 150]
    (root / HEADER_FILE).write_text(json.dumps(header))
    recs = [json.loads(t) for t in (root / SAMPLES_FILE).read_text().splitlines()]
    for r in recs:
        del r["width"], r["height"]  # the header's size applies
    (root / SAMPLES_FILE).write_text("".join(json.dumps(r) + "\n" for r in recs))
    return root


def test_a_lying_header_is_caught_by_export_info_and_load(tmp_path: Path, capsys) -> None:
    root = lying_ds(tmp_path / "ds")
    with pytest.raises(ValueError, match=r"(?s)nothing exported.*wrong_size: image is 600x300"):
        export_yolo(root, tmp_path / "yolo")
    assert not (tmp_path / "yolo").exists()
    assert reasons(info(root).problems) == {"wrong_size": 2}
    assert cli(["dataset", "info", str(root)]) == 1
    assert "PROBLEMS: 2 images (wrong_size 2)" in capsys.readouterr().out
    ds = Dataset.open(root)
    with pytest.raises(ImageFileError, match=r"600x300 px but samples.jsonl line 1 .* 300x150"):
        ds.load_image(ds[0])
    assert reasons(validate(root).problems) == {"wrong_size": 2}


def test_a_sample_whose_own_size_lies_is_skipped_by_export(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with DatasetWriter(root, "line") as w:
        for _ in range(2):
            w.add(np.full((CROP_HEIGHT, CROP_WIDTH, 3), 60, np.uint8), {"x": 5, "y": 5}, "s")
    jpg(root / Dataset.open(root)[1].image, 480, 112)  # the file no longer matches its line
    rep = export_xy(root, tmp_path / "xy")
    assert rep.exported == 1 and reasons(rep.problems) == {"wrong_size": 1}


# ---- a decompression bomb ---------------------------------------------------------------------


def test_a_png_declaring_900_megapixels_is_a_counted_problem(tmp_path: Path, capsys) -> None:
    src = tmp_path / "xy"
    jpg(src / f"xy_100_100_{UID}.jpg")
    bomb_png(src / f"xy_100_100_{UID[:-1]}2.png")
    with DatasetWriter(tmp_path / "ds", "line") as w:
        rep = import_xy_folder(src, w)
    assert rep.imported == 1 and rep.skipped == {"image_too_large": 1}
    assert reasons(validate(src).problems) == {"image_too_large": 1}
    # Just over edgedrive's own limit and under PIL's: refused from the header too.
    mid = bomb_png(tmp_path / "mid.png", 8000, 8000)
    for read in (probe_image, read_image_bgr):
        with pytest.raises(ImageFileError, match="8000x8000") as err:
            read(mid)
        assert err.value.reason == "image_too_large"


# ---- the Donkey write-up's pickle ------------------------------------------------------------


@pytest.mark.parametrize("opcode", [b"\x8d", b"\x8e"])  # BINUNICODE8, BINBYTES8
def test_a_tiny_pickle_declaring_a_terabyte_is_refused(tmp_path: Path, opcode: bytes) -> None:
    p = tmp_path / "index.pkl"
    p.write_bytes(b"\x80\x04" + opcode + struct.pack("<Q", 2**40) + b"ab.")
    assert p.stat().st_size <= 15
    with pytest.raises(ValueError, match=r"index.pkl: not a readable pickle"):
        load_data_pickle(p)
    assert main(["dataset", "import", "pickle", str(p), "--out", str(tmp_path / "ds")]) == 1


def test_an_oversized_pickle_is_refused_unread(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(importers, "MAX_PICKLE_BYTES", 100)
    p = tmp_path / "index.pkl"
    p.write_bytes(b"\x80\x04" + b"N" * 200 + b".")
    with pytest.raises(ValueError, match=r"index.pkl: 203 bytes, more than the 100"):
        load_data_pickle(p)


# ---- Donkey ----------------------------------------------------------------------------------


def write_tub(root: Path, records: list, manifest_extra: str = "") -> None:
    (root / "images").mkdir(parents=True, exist_ok=True)
    lines = [
        ["cam/image_array", "user/angle", "user/throttle"],
        ["image_array", "float", "float"],
        {},
        {},
        {"paths": ["catalog_0.catalog"], "deleted_indexes": []},
    ]
    text = "".join(json.dumps(ln) + "\n" for ln in lines) + manifest_extra
    (root / "manifest.json").write_text(text)
    cat = "".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in records)
    (root / "catalog_0.catalog").write_text(cat)


def test_a_donkey_index_that_is_a_list_names_the_file_and_field(tmp_path: Path) -> None:
    tub = tmp_path / "tub"
    jpg(tub / "images" / "0.jpg", 160, 120)
    rec = {"cam/image_array": "0.jpg", "user/angle": 0.1, "user/throttle": 0.2}
    write_tub(tub, [{**rec, "_index": [1]}, {**rec, "_index": 1}])
    with DatasetWriter(tmp_path / "ds", "drive") as w:
        rep = import_donkey_tub(tub, w)
    assert rep.imported == 1 and rep.skipped == {"bad_record": 1}
    (p,) = rep.problems
    assert p.file.endswith("catalog_0.catalog") and p.line == 1
    assert "_index: expected an integer, got [1]" in p.detail


def test_donkey_manifest_fields_of_the_wrong_type_are_clear_errors(tmp_path: Path) -> None:
    tub = tmp_path / "tub"
    write_tub(tub, [])
    text = (tub / "manifest.json").read_text().splitlines()
    text[4] = json.dumps({"paths": 5, "deleted_indexes": []})
    (tub / "manifest.json").write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match=r"manifest.json:5: paths: expected a list"):
        import_dataset("donkey", [tub], tmp_path / "ds")
    text[4] = json.dumps({"paths": [], "deleted_indexes": [[1]]})
    (tub / "manifest.json").write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match=r"manifest.json:5: deleted_indexes: expected a list"):
        import_dataset("donkey", [tub], tmp_path / "ds")


# ---- JSON nested 100,000 deep -------------------------------------------------------------------


@pytest.fixture
def small_ds(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    with DatasetWriter(root, "line") as w:
        w.add(np.zeros((CROP_HEIGHT, CROP_WIDTH, 3), np.uint8), {"x": 1, "y": 1}, "s")
    return root


def test_deep_nesting_in_the_header_names_the_file(small_ds: Path) -> None:
    (small_ds / HEADER_FILE).write_text(DEEP)
    with pytest.raises(DatasetError, match=r"dataset.json: not valid JSON: .*nested too deeply"):
        Dataset.open(small_ds)
    assert reasons(validate(small_ds).problems) == {"bad_header": 1}


def test_deep_nesting_in_the_index_names_the_file_and_line(small_ds: Path) -> None:
    with (small_ds / SAMPLES_FILE).open("a") as f:
        f.write(DEEP + "\n")
    with pytest.raises(DatasetError, match=r"samples.jsonl:2: bad_line: .*nested too deeply"):
        Dataset.open(small_ds)
    r = validate(small_ds)
    assert [(p.reason, p.line) for p in r.problems] == [("bad_line", 2)]


def test_deep_nesting_in_donkey_files(tmp_path: Path) -> None:
    tub = tmp_path / "tub"
    jpg(tub / "images" / "0.jpg", 160, 120)
    rec = {"_index": 0, "cam/image_array": "0.jpg", "user/angle": 0.1, "user/throttle": 0.2}
    write_tub(tub, [DEEP, rec])
    with DatasetWriter(tmp_path / "ds", "drive") as w:
        rep = import_donkey_tub(tub, w)
    assert rep.imported == 1 and [(p.reason, p.line) for p in rep.problems] == [("bad_record", 1)]
    write_tub(tub, [rec], manifest_extra=DEEP + "\n")
    with pytest.raises(ValueError, match=r"manifest.json:6: .*nested too deeply"):
        import_dataset("donkey", [tub], tmp_path / "ds2")


# ---- digits of other scripts ------------------------------------------------------------------


def test_xy_names_take_ascii_digits_only(tmp_path: Path) -> None:
    arabic = "\u0661\u0662\u0663"  # Arabic-Indic 123, which int() reads as 123
    with pytest.raises(ValueError, match="does not match"):
        parse_xy_name(f"xy_{arabic}_100_{UID}.jpg")
    src = tmp_path / "xy"
    jpg(src / f"xy_{arabic}_100_{UID}.jpg")
    jpg(src / f"xy_123_100_{UID[:-1]}2.jpg")
    with DatasetWriter(tmp_path / "ds", "line") as w:
        rep = import_xy_folder(src, w)
    assert rep.imported == 1 and rep.skipped == {"bad_name": 1}


def test_yolo_numbers_take_ascii_digits_only(tmp_path: Path) -> None:
    from edgedrive.data.importers import import_yolo_folder

    src = tmp_path / "yolo"
    for name, line in [
        ("a", "0 0.5 0.5 0.1 0.1"),
        ("b", "\u0660 0.5 0.5 0.1 0.1"),  # Arabic-Indic zero as the class
        ("c", "0 0.5 0.5 0.1 0.1_0"),  # float() reads '0.1_0' as 0.1
    ]:
        jpg(src / "images" / f"{name}.jpg", 300, 150)
        (src / "labels").mkdir(exist_ok=True)
        (src / "labels" / f"{name}.txt").write_text(line + "\n")
    (src / "classes.txt").write_text("cone\n")
    with DatasetWriter(tmp_path / "ds", "boxes", classes=["cone"]) as w:
        rep = import_yolo_folder(src, w)
    assert rep.imported == 1 and rep.skipped == {"bad_label_line": 2}
    assert all("ASCII digits" in p.detail for p in rep.problems)


# ---- an import that yields nothing ----------------------------------------------------------


def _empty_source(fmt: str, root: Path) -> Path:
    """A source of ``fmt`` that holds only unusable samples."""
    if fmt == "xy":
        jpg(root / f"xy_100_100_{UID}.jpg", 224, 224)  # wrong size without --rescale
        return root
    if fmt == "yolo":
        jpg(root / "images" / "a.jpg", 300, 150)  # no label file
        return root
    if fmt == "donkey":
        write_tub(root, [{"_index": 0, "cam/image_array": "missing.jpg"}])
        return root
    root.mkdir(parents=True)
    p = root / "index.pkl"
    import pickle

    p.write_bytes(pickle.dumps({"images": ["gone.png"], "control_commands": [[0.1, 0.1]]}))
    return p


@pytest.mark.parametrize("fmt", ["xy", "yolo", "donkey", "pickle"])
def test_an_import_that_yields_nothing_exits_non_zero(tmp_path: Path, capsys, fmt: str) -> None:
    src = _empty_source(fmt, tmp_path / "src")
    out = tmp_path / "ds"
    assert main(["dataset", "import", fmt, str(src), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "nothing usable to import" in err and "0 samples" in err and "skipped" in err
    assert not out.exists()
    with pytest.raises(EmptyImportError):
        import_dataset(fmt, [src], out)
