"""Review mode's pre-labels (dataset labels, xy_ names, a line ONNX model, a sign detector),
their order, and the bag source with the simulator's ground truth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive.data.dataset import DatasetWriter
from edgedrive.label import prelabels as pl
from edgedrive.label.sources import Item, open_source
from edgedrive.types import Detection


def _dataset(tmp_path: Path) -> Path:
    out = tmp_path / "sim_ds"
    with DatasetWriter(out, "line", split_overrides={"oval1": "train"}) as w:
        for k in range(3):
            crop = np.full((224, 960, 3), 60 + k, np.uint8)
            w.add(
                crop,
                {"x": 100.0 + k, "y": 112.0},
                "oval1",
                {"bag": "runs/oval1", "stamp": float(k), "world": "oval"},
            )
    return out


def test_a_datasets_labels_are_truth_prelabels(tmp_path):
    src = open_source(_dataset(tmp_path))
    assert pl.truth_prelabels(src, "line") == 3
    pre = src.items[1].prelabel
    assert pre["label"] == {"x": 101.0, "y": 112.0} and pre["by"] == "auto"
    assert pre["model"] == "simulator ground truth" and pre["confidence"] == 1.0
    assert pl.truth_prelabels(src, "boxes") == 0  # another task's labels are no pre-labels


def test_xy_names_are_prelabels(tmp_path):
    (tmp_path / "xy").mkdir()
    crop = np.zeros((224, 960, 3), np.uint8)
    cv2.imwrite(str(tmp_path / "xy" / "xy_412_100_0f0e.jpg"), crop)
    cv2.imwrite(str(tmp_path / "xy" / "plain.jpg"), crop)
    src = open_source(tmp_path / "xy")
    assert pl.truth_prelabels(src, "line") == 1
    assert src.items[1].prelabel["label"] == {"x": 412.0, "y": 100.0}
    assert src.items[0].prelabel is None


def test_review_order_is_lowest_confidence_first():
    items = [Item(key=str(k), name=str(k), session="s") for k in range(4)]
    for it, c in zip(items[:3], (0.9, 0.2, 0.5), strict=True):
        it.prelabel = {"kind": "point", "label": {"x": 1.0, "y": 1.0}, "confidence": c}
    assert pl.review_order(items) == [1, 2, 0, 3]


def test_line_model_prelabels_in_crop_px(tmp_path):
    pytest.importorskip("onnx")
    from line_models import constant_model

    model = constant_model(tmp_path, [0.5, 0.0])  # xn 0.5 -> x 720 px; yn 0 -> crop row 112
    fn = pl.line_model_prelabeler(model)
    item = Item(key="k", name="k", session="s")
    for frame in (np.full((544, 960, 3), 90, np.uint8), np.full((224, 960, 3), 90, np.uint8)):
        pre = fn(item, frame)
        assert pre["kind"] == "point" and pre["by"] == "model"
        assert pre["label"] == pytest.approx({"x": 720.0, "y": 112.0}, abs=1e-3)
        assert 0.0 <= pre["confidence"] <= 1.0 and "sha256:" in pre["model"]
    assert fn(item, np.zeros((150, 300, 3), np.uint8)) is None  # not a line frame


def test_sign_prelabels_keep_confident_boxes_and_rank_by_the_least_certain(monkeypatch, tmp_path):
    from edgedrive.perception import yolo_onnx

    dets = [
        Detection(8, 0.95, 10, 10, 40, 50),
        Detection(0, 0.55, 100, 20, 130, 60),
        Detection(3, 0.2, 200, 20, 330, 60),  # below keep; its x2 also leaves the image
    ]

    class Fake:
        def detect(self, bgr):
            return dets

    monkeypatch.setattr(yolo_onnx, "open_sign_detector", lambda *a, **k: Fake())
    model = tmp_path / "signs.onnx"
    model.write_bytes(b"weights")
    fn = pl.sign_model_prelabeler(model, keep=0.5)
    pre = fn(Item(key="k", name="k", session="s"), np.zeros((150, 300, 3), np.uint8))
    assert [b["class_id"] for b in pre["label"]["boxes"]] == [8, 0]
    assert pre["confidence"] == pytest.approx(0.55)


def test_a_simulator_bag_gives_frames_with_ground_truth_prelabels(tmp_path):
    from edgedrive.data.record_config import RecordConfig
    from edgedrive.sim.record import record_sim

    bag = tmp_path / "oval1"
    record_sim(bag, RecordConfig(world="oval", driver="expert", duration_s=1.0), progress=False)
    src = open_source(bag)
    assert src.kind == "bag" and len(src.items) >= 25 and not src.problems
    assert pl.truth_prelabels(src, "line") == len(src.items)
    item = src.items[5]
    frame = src.load(item)
    assert frame.shape == (544, 960, 3)
    pre = item.prelabel
    assert pre["model"] == "simulator ground truth"
    if pre["kind"] == "point":
        x, y = pre["label"]["x"], pre["label"]["y"]
        assert 0 <= x <= 960 and 0 <= y <= 224
        # The line is dark on a light floor in `oval`: the crop pixel under the truth is darker
        # than the crop's median.
        crop = cv2.cvtColor(frame[160:384], cv2.COLOR_BGR2GRAY)
        assert crop[int(y), int(x)] < np.median(crop)
    assert item.provenance["world"] == "oval" and item.provenance["stamp"] is not None
