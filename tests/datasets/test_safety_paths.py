"""Data safety, part 2: no reader follows a path out of its source.

Hostile sources are built in tmp_path: symbolic links in a dataset, an xy_ folder and a YOLO
folder, Donkey records and manifests naming files outside the tub, a Donkey pickle naming an
absolute path elsewhere. The outside file is a "secret" beside the source: it must never be
copied, and each refused file is counted with its reason.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive.cli import main
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import (
    Dataset,
    DatasetError,
    DatasetWriter,
    UnsafePathError,
    safe_path,
)
from edgedrive.data.exporters import export_xy
from edgedrive.data.importers import (
    EmptyImportError,
    import_dataset,
    import_donkey_tub,
    import_pickle_index,
    import_xy_folder,
    import_yolo_folder,
)
from edgedrive.data.inspect import info, preview, validate

UID = "0e6f6c1a-0000-1000-8000-000000000001"


def jpg(path: Path, w: int = CROP_WIDTH, h: int = CROP_HEIGHT, value: int = 90) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.full((h, w, 3), value, np.uint8)
    img[: h // 2, : w // 3] = 255 - value
    assert cv2.imwrite(str(path), img)
    return path


def secret(tmp_path: Path) -> Path:
    """A file outside every source, named like an image so only the path check stops it."""
    p = jpg(tmp_path / "outside" / "secret.jpg", value=7)
    (tmp_path / "outside" / "passwd").write_text("root:x:0:0\n")
    return p


def reasons(problems) -> dict[str, int]:
    out: dict[str, int] = {}
    for p in problems:
        out[p.reason] = out.get(p.reason, 0) + 1
    return out


def copied_anywhere(root: Path, data: bytes) -> bool:
    return any(p.is_file() and p.read_bytes() == data for p in root.rglob("*"))


# ---- the one function ---------------------------------------------------------------------------


def test_safe_path_keeps_paths_inside_their_root(tmp_path: Path, monkeypatch) -> None:
    root = tmp_path / "root"
    jpg(root / "images" / "a.jpg")
    out = secret(tmp_path)
    assert safe_path(root, "images/a.jpg") == root / "images" / "a.jpg"
    assert safe_path(root, "images/missing.jpg") == root / "images" / "missing.jpg"
    assert safe_path(root, root / "images" / "a.jpg") == root / "images" / "a.jpg"
    for bad in ("../outside/secret.jpg", "images/../../outside/secret.jpg", str(out)):
        with pytest.raises(UnsafePathError) as err:
            safe_path(root, bad)
        assert err.value.reason == "outside_root"
    with pytest.raises(UnsafePathError) as err:
        safe_path(root, "images/a\0b.jpg")
    assert err.value.reason == "bad_path"
    (root / "images" / "link.jpg").symlink_to(out)
    (root / "inner.jpg").symlink_to(root / "images" / "a.jpg")
    (root / "dir").symlink_to(tmp_path / "outside")
    for rel in ("images/link.jpg", "inner.jpg", "dir/secret.jpg"):
        with pytest.raises(UnsafePathError, match="symbolic link") as err:
            safe_path(root, rel)
        assert err.value.reason == "symlink"
    # Following links is allowed only while they stay inside the root.
    assert safe_path(root, "inner.jpg", follow_symlinks=True) == root / "inner.jpg"
    with pytest.raises(UnsafePathError, match="links outside"):
        safe_path(root, "images/link.jpg", follow_symlinks=True)
    # A relative root, even '.', is no way out either.
    monkeypatch.chdir(root)
    assert safe_path(".", "images/a.jpg") == Path("images/a.jpg")
    with pytest.raises(UnsafePathError, match="leaves"):
        safe_path(".", "../outside/secret.jpg")
    # The root itself may be a link: it is the folder the user named.
    (tmp_path / "alias").symlink_to(root)
    assert safe_path(tmp_path / "alias", "images/a.jpg").is_file()


# ---- a dataset ----------------------------------------------------------------------------------


@pytest.fixture
def linked_ds(tmp_path: Path) -> Path:
    """A dataset whose second image is a link to /etc/passwd's stand-in, its third a link to a
    real JPEG outside."""
    root = tmp_path / "ds"
    img = np.full((CROP_HEIGHT, CROP_WIDTH, 3), 120, np.uint8)
    with DatasetWriter(root, "line") as w:
        for i in range(3):
            w.add(img, {"x": 100 + i, "y": 112}, "s")
    ds = Dataset.open(root)
    out = secret(tmp_path)
    p1, p2 = root / ds[1].image, root / ds[2].image
    p1.unlink()
    p1.symlink_to(tmp_path / "outside" / "passwd")
    p2.unlink()
    p2.symlink_to(out)
    return root


def test_export_copies_no_linked_file(linked_ds: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "xy"
    rep = export_xy(linked_ds, out)
    assert rep.exported == 1 and reasons(rep.problems) == {"symlink": 2}
    assert not copied_anywhere(out, (tmp_path / "outside" / "passwd").read_bytes())
    assert not copied_anywhere(out, (tmp_path / "outside" / "secret.jpg").read_bytes())
    assert main(["dataset", "export", "xy", str(linked_ds), "--out", str(tmp_path / "y")]) == 0
    assert capsys.readouterr().out.count(": symlink: ") == 2  # each named in the summary


def test_validate_info_preview_and_load_refuse_links(linked_ds: Path, tmp_path: Path) -> None:
    r = validate(linked_ds)
    assert not r.ok and reasons(r.problems) == {"symlink": 2}
    assert all("symbolic link" in p.detail for p in r.problems)
    assert reasons(info(linked_ds).problems) == {"symlink": 2}
    ds = Dataset.open(linked_ds)
    with pytest.raises(UnsafePathError):
        ds.load_image(ds[2])
    preview(linked_ds, tmp_path / "p.png", n=3)  # red tiles, not the outside files


def test_a_linked_index_is_refused(tmp_path: Path) -> None:
    root = tmp_path / "ds"
    with DatasetWriter(root, "line") as w:
        w.add(np.zeros((CROP_HEIGHT, CROP_WIDTH, 3), np.uint8), {"x": 1, "y": 1}, "s")
    elsewhere = tmp_path / "samples.jsonl"
    (root / "samples.jsonl").rename(elsewhere)
    (root / "samples.jsonl").symlink_to(elsewhere)
    with pytest.raises(DatasetError, match=r"samples.jsonl: symlink: .*symbolic link"):
        Dataset.open(root)
    assert reasons(validate(root).problems) == {"symlink": 1}


# ---- xy_ and YOLO folders -----------------------------------------------------------------------


def test_xy_folder_links_are_counted_not_followed(tmp_path: Path) -> None:
    src = tmp_path / "xy"
    jpg(src / f"xy_100_100_{UID}.jpg")
    out = secret(tmp_path)
    (src / f"xy_200_100_{UID[:-1]}2.jpg").symlink_to(out)
    (src / "more").symlink_to(tmp_path / "outside")  # a linked folder: not walked into
    with DatasetWriter(tmp_path / "ds", "line") as w:
        rep = import_xy_folder(src, w)
    assert rep.imported == 1 and rep.skipped == {"symlink": 2}
    assert not copied_anywhere(tmp_path / "ds", out.read_bytes())
    assert reasons(validate(src).problems) == {"symlink": 2}


def test_yolo_links_to_images_and_labels_are_refused(tmp_path: Path) -> None:
    src = tmp_path / "yolo"
    jpg(src / "images" / "a.jpg", 300, 150)
    (src / "labels").mkdir()
    (src / "labels" / "a.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    out = secret(tmp_path)
    (src / "images" / "b.jpg").symlink_to(out)
    jpg(src / "images" / "c.jpg", 300, 150)
    (tmp_path / "outside" / "c.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    (src / "labels" / "c.txt").symlink_to(tmp_path / "outside" / "c.txt")
    (src / "classes.txt").write_text("cone\n")
    with DatasetWriter(tmp_path / "ds", "boxes", classes=["cone"]) as w:
        rep = import_yolo_folder(src, w)
    assert rep.imported == 1 and rep.skipped == {"symlink": 2}
    assert not copied_anywhere(tmp_path / "ds", out.read_bytes())


# ---- Donkey tub v2 ------------------------------------------------------------------------------


def make_tub(root: Path, names: list[str], paths: list[str] | None = None) -> None:
    (root / "images").mkdir(parents=True, exist_ok=True)
    lines = [
        ["cam/image_array", "user/angle", "user/throttle"],
        ["image_array", "float", "float"],
        {},
        {},
        {"paths": paths or ["catalog_0.catalog"], "deleted_indexes": []},
    ]
    (root / "manifest.json").write_text("".join(json.dumps(ln) + "\n" for ln in lines))
    recs = [
        {"_index": i, "cam/image_array": n, "user/angle": 0.1, "user/throttle": 0.2}
        for i, n in enumerate(names)
    ]
    (root / "catalog_0.catalog").write_text("".join(json.dumps(r) + "\n" for r in recs))


def test_donkey_image_names_cannot_leave_the_tub(tmp_path: Path) -> None:
    tub = tmp_path / "a" / "b" / "tub"
    out = secret(tmp_path)
    make_tub(tub, ["0_cam.jpg", str(out), "../../../../outside/secret.jpg"])
    jpg(tub / "images" / "0_cam.jpg", 160, 120)
    with DatasetWriter(tmp_path / "ds", "drive") as w:
        rep = import_donkey_tub(tub, w)
    assert rep.imported == 1 and rep.skipped == {"outside_root": 2}
    assert not copied_anywhere(tmp_path / "ds", out.read_bytes())


def test_donkey_manifest_paths_cannot_leave_the_tub(tmp_path: Path) -> None:
    tub = tmp_path / "tub"
    other = tmp_path / "other"
    make_tub(other, ["x.jpg"])
    jpg(other / "images" / "x.jpg", 160, 120)
    make_tub(tub, ["x.jpg"], paths=["../other/catalog_0.catalog"])
    with pytest.raises(EmptyImportError, match=r"(?s)outside_root.*manifest.json: paths"):
        import_dataset("donkey", [tub], tmp_path / "ds")
    assert not (tmp_path / "ds").exists()


# ---- the Donkey write-up's pickle -------------------------------------------------------------


def test_pickle_paths_outside_the_folder_are_looked_up_inside_it(tmp_path: Path) -> None:
    folder = tmp_path / "run"
    jpg(folder / "1.png", 320, 240)
    out = secret(tmp_path)
    (folder / "2.png").symlink_to(out)
    index = {
        "images": ["/home/seed/run/1.png", str(out), str(folder / "2.png")],
        "control_commands": [[0.2, 0.1]] * 3,
    }
    (folder / "index.pkl").write_bytes(pickle.dumps(index))
    with DatasetWriter(tmp_path / "ds", "drive") as w:
        rep = import_pickle_index(folder / "index.pkl", w)
    # 1.png by name; secret.jpg looked up by name in the folder, not read where it is; 2.png a link.
    assert rep.imported == 1 and rep.skipped == {"missing_image": 1, "symlink": 1}
    assert not copied_anywhere(tmp_path / "ds", out.read_bytes())
