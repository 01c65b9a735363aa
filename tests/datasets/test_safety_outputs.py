"""Data safety, part 1: a writer replaces only what an edgedrive command wrote.

Every hostile or careless `--out` is built in tmp_path: a folder with the user's files, the
source dataset or its parent, a folder of photos called images/, the home folder, a repository.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edgedrive.cli import main
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import HEADER_FILE, Dataset, DatasetWriter
from edgedrive.data.exporters import EmptyExportError, export_xy
from edgedrive.outputs import (
    MARKER_FILE,
    OutputDirError,
    OutputSwap,
    check_output_dir,
    record_in_marker,
    replaced_output,
)


def crop(value: int = 120) -> np.ndarray:
    img = np.full((CROP_HEIGHT, CROP_WIDTH, 3), value, np.uint8)
    img[:40, :100] = 255 - value
    return img


def line_ds(root: Path, n: int = 3) -> Path:
    with DatasetWriter(root, "line") as w:
        for i in range(n):
            w.add(crop(40 * i), {"x": 100 + i, "y": 112}, "s")
    return root


def user_folder(root: Path) -> dict[str, str]:
    """A folder the user owns: a file and a sub-folder with a file. Returns its contents."""
    (root / "chapters").mkdir(parents=True)
    (root / "thesis.txt").write_text("three years of work")
    (root / "chapters" / "one.txt").write_text("chapter one")
    return snapshot(root)


def snapshot(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): (p.read_bytes().hex() if p.is_file() else "/")
        for p in sorted(root.rglob("*"))
    }


def no_leftovers(parent: Path) -> None:
    """No hidden temporary folder of a swap remains."""
    assert not [p.name for p in parent.iterdir() if ".partial-" in p.name or ".old-" in p.name]


# ---- the rule, in one helper ------------------------------------------------------------------


def test_a_swap_replaces_its_own_output_and_removes_only_listed_files(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with replaced_output(out, "edgedrive test") as work:
        (work / "a.txt").write_text("1")
        (work / "sub").mkdir()
        (work / "sub" / "b.txt").write_text("2")
    marker = json.loads((out / MARKER_FILE).read_text())
    assert marker["files"] == ["a.txt", "sub/b.txt"] and marker["dirs"] == ["sub"]
    with pytest.raises(OutputDirError, match=r"already holds the output of `edgedrive test`"):
        OutputSwap(out, "edgedrive test")
    with replaced_output(out, "edgedrive test", overwrite=True) as work:
        assert (out / "a.txt").read_text() == "1"  # the old output is intact while writing
        (work / "c.txt").write_text("3")
    assert sorted(snapshot(out)) == [MARKER_FILE, "c.txt"]
    no_leftovers(tmp_path)


def test_a_failed_run_leaves_the_old_output_and_no_temporary_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with replaced_output(out, "edgedrive test") as work:
        (work / "a.txt").write_text("old")
    before = snapshot(out)
    with pytest.raises(RuntimeError), replaced_output(out, "edgedrive test", overwrite=True) as w:
        (w / "a.txt").write_text("half-written")
        raise RuntimeError("crashed")
    assert snapshot(out) == before
    no_leftovers(tmp_path)
    # A new --out whose parents did not exist: they are removed again with the failed run.
    deep = tmp_path / "x" / "y" / "out"
    with pytest.raises(RuntimeError), replaced_output(deep, "edgedrive test"):
        raise RuntimeError("crashed")
    assert not (tmp_path / "x").exists()


def test_foreign_files_are_refused_even_with_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "out"
    before = user_folder(out)
    with pytest.raises(OutputDirError, match=r"--out .*out: holds files that no edgedrive"):
        OutputSwap(out, "edgedrive test", overwrite=True)
    # Also a file added to an edgedrive output afterwards.
    mine = tmp_path / "mine"
    with replaced_output(mine, "edgedrive test") as work:
        (work / "a.txt").write_text("1")
    (mine / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match=r"did not write \(notes.txt\)"):
        OutputSwap(mine, "edgedrive test", overwrite=True)
    assert snapshot(out) == before and (mine / "notes.txt").read_text() == "mine"
    # Unless it is recorded in the marker by the command that wrote it.
    record_in_marker(mine, "notes.txt")
    with replaced_output(mine, "edgedrive test", overwrite=True) as work:
        (work / "b.txt").write_text("2")
    assert sorted(snapshot(mine)) == [MARKER_FILE, "b.txt"]


def test_a_marker_cannot_list_files_outside_its_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER_FILE).write_text(
        json.dumps({"format": "edgedrive-output", "files": ["../victim.txt"], "dirs": []})
    )
    (tmp_path / "victim.txt").write_text("keep")
    with pytest.raises(OutputDirError, match=r"'\.\./victim\.txt' is not a path inside"):
        OutputSwap(out, "edgedrive test", overwrite=True)
    assert (tmp_path / "victim.txt").read_text() == "keep"


def test_root_home_repository_symlink_and_sources_are_refused(tmp_path: Path, monkeypatch) -> None:
    with pytest.raises(OutputDirError, match="file-system root"):
        check_output_dir("/")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    (tmp_path / "home").mkdir()
    with pytest.raises(OutputDirError, match="home folder"):
        check_output_dir(tmp_path / "home")
    (tmp_path / "repo" / ".git").mkdir(parents=True)
    with pytest.raises(OutputDirError, match=r"repository root \(holds .git\)"):
        check_output_dir(tmp_path / "repo")
    (tmp_path / "target").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "target")
    with pytest.raises(OutputDirError, match="symbolic link"):
        check_output_dir(tmp_path / "link")
    src = tmp_path / "data" / "src"
    src.mkdir(parents=True)
    with pytest.raises(OutputDirError, match="is the source"):
        check_output_dir(src, sources=[src])
    with pytest.raises(OutputDirError, match="contains the source"):
        check_output_dir(tmp_path / "data", sources=[src])
    with pytest.raises(OutputDirError, match="lies inside the source"):
        check_output_dir(src / "out", sources=[src])
    assert check_output_dir(tmp_path / "data" / "other", sources=[src]) is None


# ---- demo and demo signs ------------------------------------------------------------------------


def test_demo_refuses_a_folder_of_the_users_files_before_running(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    import edgedrive.pipelines.line_demo as demo
    import edgedrive.pipelines.signs_demo as demo_signs

    def must_not_run(*a, **k):
        raise AssertionError("the demo ran")

    monkeypatch.setattr(demo, "_run_demo", must_not_run)
    monkeypatch.setattr(demo_signs, "_run_signs_demo", must_not_run)
    folder = tmp_path / "that_folder"
    before = user_folder(folder)
    assert main(["demo", "--quick", "--out", str(folder)]) == 1
    err = capsys.readouterr().err
    assert "--out" in err and "thesis.txt" in err and "no edgedrive command wrote" in err
    assert main(["demo", "signs", "--quick", "--out", str(folder)]) == 1
    assert "thesis.txt" in capsys.readouterr().err
    assert snapshot(folder) == before
    no_leftovers(tmp_path)


def test_demo_replaces_its_own_output_and_a_failed_run_keeps_the_old(
    tmp_path: Path, monkeypatch
) -> None:
    import edgedrive.pipelines.line_demo as demo

    def fake(out: Path, final: Path, plan, jobs, seed) -> dict:
        # A run records its own paths (bags, the dataset): they must name --out, not the
        # temporary folder, once it is swapped in.
        (out / "bags").mkdir()
        (out / "results.json").write_text(json.dumps({"bag": str(out / "bags" / "oval")}))
        return {"bag": str(out / "bags" / "oval"), "seed": seed}

    monkeypatch.setattr(demo, "_run_demo", fake)
    out = tmp_path / "demo"
    s = demo.run_demo(out, seed=1)
    assert s == {"bag": str(out / "bags" / "oval"), "seed": 1}
    assert json.loads((out / "results.json").read_text()) == {"bag": str(out / "bags" / "oval")}
    demo.run_demo(out, seed=2)  # its own output: replaced without a flag, as before
    before = snapshot(out)

    def broken(out: Path, *a) -> dict:
        (out / "results.json").write_text("half")
        raise RuntimeError("training crashed")

    monkeypatch.setattr(demo, "_run_demo", broken)
    with pytest.raises(RuntimeError, match="training crashed"):
        demo.run_demo(out)
    assert snapshot(out) == before
    no_leftovers(tmp_path)


def test_demo_signs_refuses_reusing_a_model_inside_its_out(tmp_path: Path) -> None:
    from edgedrive.pipelines.signs_demo import run_signs_demo

    out = tmp_path / "demo_signs"
    with replaced_output(out, "edgedrive demo signs") as work:
        (work / "detector.onnx").write_bytes(b"model")
    with pytest.raises(OutputDirError, match="contains the source"):
        run_signs_demo(out, model=out / "detector.onnx", data=tmp_path / "data")
    assert (out / "detector.onnx").read_bytes() == b"model"


# ---- dataset export -----------------------------------------------------------------------------


def test_export_refuses_the_source_and_its_parent(tmp_path: Path, capsys) -> None:
    ds = line_ds(tmp_path / "runs" / "ds")
    (tmp_path / "runs" / "notes.txt").write_text("mine")
    before = snapshot(tmp_path)
    for out in (ds, tmp_path / "runs"):
        args = ["dataset", "export", "xy", str(ds), "--out", str(out), "--overwrite"]
        assert main(args) == 1
        err = capsys.readouterr().err
        assert f"--out {out}:" in err and "source" in err
    assert snapshot(tmp_path) == before and len(Dataset.open(ds)) == 3


def test_export_overwrite_replaces_an_earlier_export_only(tmp_path: Path, capsys) -> None:
    ds = line_ds(tmp_path / "ds")
    out = tmp_path / "xy"
    assert main(["dataset", "export", "xy", str(ds), "--out", str(out)]) == 0
    assert main(["dataset", "export", "xy", str(ds), "--out", str(out)]) == 1
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["dataset", "export", "xy", str(ds), "--out", str(out), "--overwrite"]) == 0
    assert len(list(out.rglob("xy_*.jpg"))) == 3
    (out / "s" / "holiday.jpg").write_bytes(b"photo")
    assert main(["dataset", "export", "xy", str(ds), "--out", str(out), "--overwrite"]) == 1
    assert "s/holiday.jpg" in capsys.readouterr().err
    assert (out / "s" / "holiday.jpg").read_bytes() == b"photo"
    no_leftovers(tmp_path)


def test_an_export_that_writes_nothing_fails_and_writes_nothing(tmp_path: Path) -> None:
    ds = line_ds(tmp_path / "ds")
    for p in (ds / "images").rglob("*.jpg"):
        p.unlink()
    with pytest.raises(EmptyExportError, match=r"(?s)all 3 samples were skipped.*missing_image"):
        export_xy(ds, tmp_path / "xy")
    assert not (tmp_path / "xy").exists()


# ---- the dataset writer (dataset build, dataset import) -------------------------------------


def test_overwrite_never_deletes_an_images_folder_no_build_wrote(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    (out / "images").mkdir(parents=True)
    (out / "images" / "holiday.jpg").write_bytes(b"photo")
    with pytest.raises(OutputDirError, match=r"no edgedrive command wrote \(images"):
        DatasetWriter(out, "line", overwrite=True)
    src = tmp_path / "src"
    src.mkdir()
    (src / f"xy_100_100_{'a' * 8}.jpg").write_bytes(b"")
    args = ["dataset", "import", "xy", str(src), "--out", str(out), "--overwrite"]
    assert main(args) == 1
    assert "no edgedrive command wrote (images)" in capsys.readouterr().err
    assert (out / "images" / "holiday.jpg").read_bytes() == b"photo"
    no_leftovers(tmp_path)


def test_a_dataset_written_before_markers_is_recognised_by_its_index(tmp_path: Path) -> None:
    root = line_ds(tmp_path / "ds")
    (root / MARKER_FILE).unlink()  # as an older edgedrive wrote it
    with DatasetWriter(root, "line", overwrite=True) as w:
        w.add(crop(), {"x": 5, "y": 5}, "new")
    assert [s.session for s in Dataset.open(root)] == ["new"]
    (root / MARKER_FILE).unlink()
    (root / "images" / "new" / "stray.jpg").write_bytes(b"not indexed")
    with pytest.raises(OutputDirError, match=r"stray\.jpg"):
        DatasetWriter(root, "line", overwrite=True)
    assert (root / HEADER_FILE).is_file() and len(Dataset.open(root)) == 1


def test_import_refuses_an_out_inside_its_source(tmp_path: Path) -> None:
    from edgedrive.data.importers import import_dataset

    src = tmp_path / "jetbot"
    src.mkdir()
    with pytest.raises(OutputDirError, match="lies inside the source"):
        import_dataset("xy", [src], src / "ds")
    assert sorted(p.name for p in src.iterdir()) == []
