"""Ultralytics YOLO ONNX files (v5 and v8 layouts) through UltralyticsSignDetector, and the
factory that tells them from edgedrive's own sign detector."""

from __future__ import annotations

import numpy as np
import pytest

from edgedrive.perception.detector import OnnxSignDetector
from edgedrive.perception.yolo_onnx import (
    ModelFormatError,
    UltralyticsSignDetector,
    letterbox,
    open_sign_detector,
    parse_names,
)
from edgedrive.signs import sign_index
from ultralytics_models import edgedrive_model, yolo_model, yolo_rows

NAMES = {0: "Stop", 1: "person", 2: "speed-10", 3: "left_Uturn"}


def _frame(h: int, w: int) -> np.ndarray:
    return np.full((h, w, 3), 90, np.uint8)


@pytest.mark.parametrize("layout", ["v5", "v8"])
def test_boxes_come_back_in_the_photo_pixels_with_project_classes(tmp_path, layout):
    # A 640x320 photo letterboxed into 320x320: scale 0.5, 80 px of gray above and below.
    raw = yolo_rows(
        [[50, 100, 90, 140], [200, 120, 260, 200], [10, 10, 20, 20]],
        [0, 2, 1],
        [0.9, 0.7, 0.95],
        len(NAMES),
        layout,
        objectness=[0.95, 0.8, 1.0],
    )
    model = yolo_model(tmp_path / f"{layout}.onnx", raw, NAMES)
    det = UltralyticsSignDetector(model, conf=0.6)
    assert det.layout == layout and det.size_hw == (320, 320)
    assert det.unknown_classes == ["person"]
    out = det.detect(_frame(320, 640))
    assert [d.label for d in out] == ["stop", "speed_10"]
    assert [d.class_id for d in out] == [sign_index("stop"), sign_index("speed_10")]
    assert out[0].confidence == pytest.approx(0.9, abs=1e-6)
    assert (out[0].x1, out[0].y1, out[0].x2, out[0].y2) == pytest.approx((100, 40, 180, 120))
    assert (out[1].x1, out[1].y1, out[1].x2, out[1].y2) == pytest.approx((400, 80, 520, 240))
    assert det.dropped_unknown_class == 1  # the confident "person"


def test_v5_score_is_objectness_times_class_score(tmp_path):
    raw = yolo_rows([[0, 0, 40, 40]], [0], [0.5], len(NAMES), "v5", objectness=[0.5])
    model = yolo_model(tmp_path / "m.onnx", raw, NAMES)
    assert UltralyticsSignDetector(model, conf=0.6).detect(_frame(320, 320)) == []
    (d,) = UltralyticsSignDetector(model, conf=0.4).detect(_frame(320, 320))
    assert d.confidence == pytest.approx(0.5)


def test_nms_per_class_then_across_classes(tmp_path):
    raw = yolo_rows(
        [[10, 10, 50, 50], [12, 10, 52, 50], [11, 10, 51, 50], [200, 200, 240, 240]],
        [0, 0, 3, 3],
        [0.9, 0.8, 0.85, 0.7],
        len(NAMES),
        "v8",
    )
    model = yolo_model(tmp_path / "m.onnx", raw, NAMES)
    out = UltralyticsSignDetector(model, conf=0.5).detect(_frame(320, 320))
    assert [(d.label, round(d.confidence, 2)) for d in out] == [("stop", 0.9), ("left_Uturn", 0.7)]
    both = UltralyticsSignDetector(model, conf=0.5, agnostic_iou=None).detect(_frame(320, 320))
    assert [d.label for d in both] == ["stop", "left_Uturn", "left_Uturn"]


def test_dynamic_input_uses_imgsz_and_stride_padding(tmp_path):
    # 640x480 photo, imgsz 320: scale 0.5 -> 320x240, padded to 256 (a multiple of 32).
    raw = yolo_rows([[32, 24, 64, 72]], [0], [0.9], len(NAMES), "v8")
    model = yolo_model(
        tmp_path / "m.onnx",
        raw,
        NAMES,
        input_hw=("height", "width"),
        extra_meta={"imgsz": "[320, 320]"},
    )
    det = UltralyticsSignDetector(model)
    assert det.dynamic and det.size_hw == (320, 320)
    x, r, pad = det.preprocess(_frame(480, 640))
    assert x.shape == (1, 3, 256, 320) and r == 0.5 and pad == (0.0, 8.0)
    (d,) = det.detect(_frame(480, 640))
    assert (d.x1, d.y1, d.x2, d.y2) == pytest.approx((64, 32, 128, 128))


def test_letterbox_pads_with_gray_and_keeps_the_aspect_ratio():
    img = np.zeros((100, 200, 3), np.uint8)
    out, r, (px, py) = letterbox(img, (64, 64))
    assert out.shape == (64, 64, 3) and r == pytest.approx(0.32) and px == 0 and py == 16
    assert (out[0] == 114).all() and (out[-1] == 114).all() and (out[32] == 0).all()
    out, _, (px, py) = letterbox(img, (64, 64), stride=32)
    assert out.shape == (32, 64, 3) and py == 0


def test_names_are_parsed_as_literals_never_run():
    assert parse_names("{0: 'stop', 1: 'bump'}", "m") == {0: "stop", 1: "bump"}
    assert parse_names("['stop', 'bump']", "m") == {0: "stop", 1: "bump"}
    for bad in ("__import__('os').system('true')", "{'a': 'stop'}", "{0: 1}", "{}", "{1: 'x'}"):
        with pytest.raises(ModelFormatError, match="m: metadata 'names'"):
            parse_names(bad, "m")


def test_errors_name_the_file(tmp_path):
    raw = yolo_rows([[0, 0, 4, 4]], [0], [0.9], 2, "v8")
    none = yolo_model(tmp_path / "coco.onnx", raw, {0: "person", 1: "car"})
    with pytest.raises(ModelFormatError, match=r"coco\.onnx: none of the model's class names"):
        UltralyticsSignDetector(none)
    wrong = yolo_model(tmp_path / "wrong.onnx", raw, {0: "stop", 1: "bump", 2: "straight"})
    with pytest.raises(ModelFormatError, match=r"wrong\.onnx: output output0 \[1, 6, 16\]"):
        UltralyticsSignDetector(wrong)
    nameless = yolo_model(tmp_path / "nameless.onnx", raw, None)
    with pytest.raises(ModelFormatError, match=r"nameless\.onnx: not a sign detector.*stride"):
        open_sign_detector(nameless)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(ModelFormatError, match=r"junk\.onnx: not an ONNX model"):
        open_sign_detector(junk)
    with pytest.raises(FileNotFoundError, match="missing.onnx"):
        open_sign_detector(tmp_path / "missing.onnx")


def test_the_factory_picks_the_format_from_the_file(tmp_path):
    raw = yolo_rows([[0, 0, 40, 40]], [0], [0.9], len(NAMES), "v5")
    yolo = open_sign_detector(yolo_model(tmp_path / "y.onnx", raw, NAMES), conf=0.3)
    assert isinstance(yolo, UltralyticsSignDetector) and yolo.conf == 0.3
    own = open_sign_detector(edgedrive_model(tmp_path / "e.onnx"), conf=0.3)
    assert isinstance(own, OnnxSignDetector) and own.conf == 0.3
    assert own.detect(_frame(150, 300)) == []
