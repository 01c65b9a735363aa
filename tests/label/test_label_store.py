"""The label store: the append-only log, the dataset kept from it, revisions, undo, and a kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edgedrive.data.dataset import Dataset, LabelError
from edgedrive.data.exporters import export_xy, export_yolo
from edgedrive.data.inspect import validate
from edgedrive.errors import UserError
from edgedrive.label.store import LOG_FILE, ConflictError, LabelStore
from edgedrive.outputs import OutputDirError

CROP = np.full((224, 960, 3), 80, np.uint8)


def _line_store(tmp_path: Path, **kw) -> LabelStore:
    return LabelStore(tmp_path / "ds", "line", split_overrides={"a": "train", "b": "val"}, **kw)


def test_saves_make_a_valid_line_dataset_with_provenance(tmp_path):
    st = _line_store(tmp_path)
    st.save("a/1.png", 0, "labelled", {"x": 412.25, "y": 100.0}, image=CROP, session="a")
    st.save("b/1.png", 0, "labelled", {"x": 10.0, "y": 5.5}, image=CROP, session="b")
    st.save("b/2.png", 0, "no_line", None, image=CROP, session="b")
    st.save("b/3.png", 0, "skipped", None, image=CROP, session="b")
    assert validate(st.root).problems == []
    ds = Dataset.open(st.root)
    assert [s.label for s in ds] == [{"x": 412.25, "y": 100.0}, {"x": 10.0, "y": 5.5}]
    assert [s.split for s in ds] == ["train", "val"]
    prov = ds[0].provenance
    assert prov["labelled_by"] == "human" and prov["verified"] is False
    assert prov["labelled_at"].endswith("Z") and prov["revision"] == 1
    header = json.loads((st.root / "dataset.json").read_text())
    assert header["labelling"] == {"labelled": 2, "no_line": 1, "skipped": 1, "unlabelled": 0}
    assert export_xy(ds, tmp_path / "xy").exported == 2


def test_a_stale_revision_is_refused_and_nothing_is_overwritten(tmp_path):
    st = _line_store(tmp_path)
    st.save("k", 0, "labelled", {"x": 1.0, "y": 2.0}, image=CROP, session="a")
    with pytest.raises(ConflictError) as e:
        st.save("k", 0, "labelled", {"x": 3.0, "y": 4.0}, image=CROP, session="a")
    assert e.value.current.rev == 1 and e.value.current.label == {"x": 1.0, "y": 2.0}
    st.save("k", 1, "labelled", {"x": 3.0, "y": 4.0}, image=None, session="a")
    assert Dataset.open(st.root)[0].label == {"x": 3.0, "y": 4.0}


def test_bad_labels_are_refused_naming_the_field(tmp_path):
    st = _line_store(tmp_path)
    with pytest.raises(LabelError, match="outside the 960x224"):
        st.save("k", 0, "labelled", {"x": 961.0, "y": 2.0}, image=CROP, session="a")
    with pytest.raises(LabelError, match="label"):
        st.save("k", 0, "labelled", {"x": "1", "y": 2.0}, image=CROP, session="a")
    with pytest.raises(UserError, match="960x224 crop"):
        st.save("k", 0, "labelled", {"x": 1.0, "y": 2.0}, image=CROP[:100], session="a")
    assert st.counts()["labelled"] == 0


def test_undo_walks_back_and_survives_a_restart(tmp_path):
    st = _line_store(tmp_path)
    st.save("k", 0, "labelled", {"x": 1.0, "y": 2.0}, image=CROP, session="a")
    st.save("k", 1, "labelled", {"x": 5.0, "y": 6.0}, image=None, session="a")
    assert st.undo("k", 2).label == {"x": 1.0, "y": 2.0}
    with pytest.raises(UserError, match="another `edgedrive label` is writing"):
        LabelStore(tmp_path / "ds", "line")  # one server per folder
    st.close()
    again = LabelStore(tmp_path / "ds", "line", split_overrides={"a": "train"})
    assert again.state("k").label == {"x": 1.0, "y": 2.0} and again.state("k").rev == 3
    assert again.undo("k", 3).status == "unlabelled"
    assert len(Dataset.open(again.root)) == 0
    with pytest.raises(UserError, match="nothing to undo"):
        LabelStore(tmp_path / "ds2", "line").undo("k", 0)


def test_reopening_continues_and_drops_a_torn_last_line(tmp_path):
    st = _line_store(tmp_path)
    st.save("k1", 0, "labelled", {"x": 1.0, "y": 2.0}, image=CROP, session="a")
    with (st.root / LOG_FILE).open("ab") as f:
        f.write(b'{"op": "label", "key": "k2", "re')  # a write cut short by a crash
    st.close()
    again = LabelStore(tmp_path / "ds", "line", split_overrides={"a": "train"})
    assert again.torn_tail is not None and again.state("k1").rev == 1
    again.save("k2", 0, "labelled", {"x": 3.0, "y": 4.0}, image=CROP, session="a")
    again.close()
    third = LabelStore(tmp_path / "ds", "line", split_overrides={"a": "train"})
    assert third.torn_tail is None and len(Dataset.open(third.root)) == 2
    third.close()
    with pytest.raises(UserError, match="task 'line'"):
        LabelStore(tmp_path / "ds", "boxes")


def test_a_folder_with_foreign_files_is_refused(tmp_path):
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match="notes.txt"):
        LabelStore(tmp_path / "ds", "line")
    with pytest.raises(OutputDirError, match="source"):
        LabelStore(tmp_path / "src" / "out", "line", sources=[tmp_path / "src"])


def test_boxes_task_with_negatives_exports_to_yolo(tmp_path):
    st = LabelStore(tmp_path / "ds", "boxes", split_overrides={"a": "train"})
    img = np.zeros((150, 300, 3), np.uint8)
    st.save(
        "1",
        0,
        "labelled",
        {"boxes": [{"class_id": 8, "x1": 10, "y1": 20, "x2": 40.5, "y2": 52}]},
        image=img,
        session="a",
        verified=True,
    )
    st.save("2", 0, "labelled", {"boxes": []}, image=img, session="a")
    with pytest.raises(LabelError, match="unknown class"):
        st.save(
            "3",
            0,
            "labelled",
            {"boxes": [{"class_id": 10, "x1": 1, "y1": 1, "x2": 5, "y2": 5}]},
            image=img,
            session="a",
        )
    assert validate(st.root).problems == []
    ds = Dataset.open(st.root)
    assert ds.classes[8] == "stop" and ds[0].boxes() == [(8, 10.0, 20.0, 40.5, 52.0)]
    assert ds[0].provenance["verified"] is True and ds[1].boxes() == []
    assert export_yolo(ds, tmp_path / "yolo").exported == 2


_WRITER = """
import sys, numpy as np
from edgedrive.label.store import LabelStore
st = LabelStore(sys.argv[1], "line", split_overrides={"a": "train"})
img = np.full((224, 960, 3), 80, np.uint8)
for k in range(1000):
    st.save(f"k{k}", 0, "labelled", {"x": float(k % 960), "y": 1.0}, image=img, session="a")
    print(k, flush=True)  # the page is answered only now
"""


def test_every_confirmed_label_survives_a_kill(tmp_path):
    out = tmp_path / "ds"
    p = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(out)], stdout=subprocess.PIPE, text=True
    )
    confirmed = -1
    t0 = time.monotonic()
    while confirmed < 20 and time.monotonic() - t0 < 60:
        confirmed = int(p.stdout.readline())
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    st = LabelStore(out, "line", split_overrides={"a": "train"})
    saved = {int(k[1:]) for k, s in st.states.items() if s.status == "labelled"}
    assert set(range(confirmed + 1)) <= saved
    assert validate(out).problems == []
    assert len(Dataset.open(out)) == len(saved)


@pytest.mark.slow
@pytest.mark.train
def test_train_line_and_train_signs_read_a_labelled_folder_as_it_is(tmp_path):
    """The datasets the app writes train with nothing converted (one short epoch each: 12 s on 2 cores)."""
    pytest.importorskip("torch")
    from edgedrive.cli import main

    rng = np.random.default_rng(0)
    line = LabelStore(tmp_path / "line", "line", split_overrides={"a": "train", "b": "val"})
    signs = LabelStore(tmp_path / "signs", "boxes", split_overrides={"a": "train", "b": "val"})
    for k in range(12):
        session = "a" if k < 9 else "b"
        crop = np.full((224, 960, 3), 200, np.uint8)
        x = int(rng.integers(100, 860))
        crop[:, x - 10 : x + 10] = 30
        line.save(f"k{k}", 0, "labelled", {"x": float(x), "y": 112.0}, image=crop, session=session)
        img = np.full((150, 300, 3), 90, np.uint8)
        img[40:80, x // 4 : x // 4 + 40] = (0, 0, 200)
        box = {"class_id": 8, "x1": x // 4, "y1": 40, "x2": x // 4 + 40, "y2": 80}
        signs.save(f"k{k}", 0, "labelled", {"boxes": [box]}, image=img, session=session)
    line.close()
    signs.close()
    out = tmp_path / "runs"
    assert (
        main(
            [
                "train",
                "line",
                "--data",
                str(tmp_path / "line"),
                "--epochs",
                "1",
                "--out",
                str(out / "line"),
            ]
        )
        == 0
    )
    assert (out / "line" / "model.pt").is_file()
    assert (
        main(
            [
                "train",
                "signs",
                "--data",
                str(tmp_path / "signs"),
                "--epochs",
                "1",
                "--time-budget",
                "5",
                "--out",
                str(out / "signs"),
            ]
        )
        == 0
    )
    assert (out / "signs" / "detector.pt").is_file()


def test_a_session_pinned_to_val_puts_the_unpinned_ones_in_train(tmp_path) -> None:
    # As `dataset build --val-session`: left to its name's hash, the only other session could
    # land in val too, and train would be empty.
    from edgedrive.data.dataset.splits import split_for_session

    hashed_val = next(f"s{i}" for i in range(1000) if split_for_session(f"s{i}", 0.1) == "val")
    assert LabelStore(tmp_path / "a", "line").split_of(hashed_val) == "val"
    st = LabelStore(tmp_path / "b", "line", split_overrides={"pinned": "val"})
    assert st.split_of("pinned") == "val"
    assert st.split_of(hashed_val) == "train"
