"""Line perception: the ONNX detector's contract and confidence rule, the threshold baseline."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive import contract
from edgedrive.perception import preprocess as pp
from edgedrive.perception.line import (
    INPUT_SPEC_METADATA_KEY,
    LineDetector,
    LineEstimate,
    OnnxLineDetector,
    ThresholdLineDetector,
    tune_threshold,
)
from edgedrive.types import Image

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper  # noqa: E402

from line_models import constant_model, line_input, save_line_model  # noqa: E402

FLOOR = 200
LINE = 40


def mean_model(tmp_path: Path) -> Path:
    """Output (mean of input channel 0, mean of channel 2): shows what reached the network."""
    idx = helper.make_tensor("idx", TensorProto.INT64, [2], [0, 2])
    nodes = [
        helper.make_node("Gather", ["input", "idx"], ["rb"], axis=1),
        helper.make_node(
            "ReduceMean", ["rb"], [contract.ONNX_OUTPUT_NAME], axes=[2, 3], keepdims=0
        ),
    ]
    out = helper.make_tensor_value_info(contract.ONNX_OUTPUT_NAME, TensorProto.FLOAT, [1, 2])
    graph = helper.make_graph(nodes, "mean", [line_input()], [out], initializer=[idx])
    return save_line_model(graph, tmp_path / "mean.onnx")


def line_frame(x_mid: float = 600.0, slope: float = 0.0, floor: int = FLOOR, line: int = LINE):
    """960x544 bgr8 frame: light floor, dark line 20 px wide crossing row 272 at x_mid.

    slope: px of x per px of y (the line leans right going up when > 0).
    """
    img = np.full((contract.FRAME_HEIGHT, contract.FRAME_WIDTH, 3), floor, np.uint8)
    mid = contract.CROP_TOP + contract.CROP_MID_ROW
    top = (round(x_mid + slope * mid), 0)
    bottom = (round(x_mid - slope * (contract.FRAME_HEIGHT - 1 - mid)), contract.FRAME_HEIGHT - 1)
    cv2.line(img, top, bottom, (line, line, line), thickness=20)
    return img


# ---------------------------------------------------------------------------- ONNX detector


@pytest.mark.parametrize(
    ("xn", "x_expected"),
    [(0.0, 480.0), (-1.0, 0.0), (1.0, 960.0), (0.5, 720.0)],
)
def test_onnx_maps_output_to_frame_pixels(tmp_path, xn, x_expected):
    det = OnnxLineDetector(constant_model(tmp_path, [xn, 0.0]))
    est = det.detect(line_frame())
    assert not est.lost
    assert est.x_px == pytest.approx(x_expected, abs=1e-3)
    # yn = 0 is the crop's middle row: frame row 160 + 112 = 272.
    assert est.y_px == pytest.approx(contract.CROP_TOP + contract.CROP_MID_ROW, abs=1e-3)
    assert est.confidence == pytest.approx(1.0)
    assert est.latency_s > 0
    assert (est.xn, est.yn) == pytest.approx((xn, 0.0))


def test_onnx_feeds_the_shared_preprocessing(tmp_path):
    det = OnnxLineDetector(mean_model(tmp_path))
    frame = line_frame(300.0, slope=0.3)
    frame[..., 0] = 20  # blue floor level differs from red: a BGR/RGB swap shows
    ref = pp.preprocess(frame, "bgr8", pp.RESNET18_224_SPEC).astype(np.float64)
    expected = (ref[0, 0].mean(), ref[0, 2].mean())  # normalized R and B means
    assert abs(expected[0] - expected[1]) > 1.0
    tol = 1e-3  # float32 accumulation in ONNX Runtime

    def seen(est):
        return (est.xn, est.yn)

    assert seen(det.detect(frame)) == pytest.approx(expected, abs=tol)
    # The same frame as rgb8 must reach the network identically (encoding honoured).
    rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    assert seen(det.detect(rgb, encoding="rgb8")) == pytest.approx(expected, abs=tol)
    # An Image carries its own encoding; a pre-cropped 960x224 frame gives the same input.
    assert seen(det.detect(Image(0.0, rgb, "rgb8"))) == pytest.approx(expected, abs=tol)
    cropped = frame[contract.CROP_TOP : contract.CROP_BOTTOM]
    assert seen(det.detect(cropped)) == pytest.approx(expected, abs=tol)


def test_onnx_accepts_jpeg_bytes_and_nv12(tmp_path):
    det = OnnxLineDetector(constant_model(tmp_path, [0.25, 0.0]))
    frame = line_frame()
    ok, jpg = cv2.imencode(".jpg", frame)
    assert ok
    assert det.detect(jpg.tobytes(), encoding="jpeg").x_px == pytest.approx(600.0, abs=1e-3)
    nv12 = pp.bgr_to_nv12(frame)
    assert not det.detect(nv12, encoding="nv12").lost


@pytest.mark.parametrize(
    "values",
    [[float("nan"), 0.0], [0.0, float("inf")], [1.3, 0.0], [-1.26, 0.0], [0.0, 1.0], [0.2, -1.2]],
)
def test_onnx_garbage_output_is_lost_with_nan_point(tmp_path, values):
    est = OnnxLineDetector(constant_model(tmp_path, values)).detect(line_frame())
    assert est.lost
    assert est.confidence == 0.0
    assert math.isnan(est.x_px) and math.isnan(est.y_px)
    # The raw output is kept for logs.
    assert est.xn == pytest.approx(values[0], nan_ok=True)


def test_onnx_confidence_rule(tmp_path):
    frame = line_frame()
    # 0.1 outside the crop with a 0.25 margin: c_x = 1 - 0.1 / 0.25 = 0.6.
    est = OnnxLineDetector(constant_model(tmp_path, [1.1, 0.0])).detect(frame)
    assert not est.lost and est.confidence == pytest.approx(0.6, abs=1e-5)
    # Half-way to the crop's top edge: c_y = 0.5.
    est = OnnxLineDetector(constant_model(tmp_path, [0.0, 0.5])).detect(frame)
    assert est.confidence == pytest.approx(0.5, abs=1e-5)
    # A visibility logit in a third output multiplies in its sigmoid.
    est = OnnxLineDetector(constant_model(tmp_path, [0.0, 0.0, -2.0])).detect(frame)
    assert est.confidence == pytest.approx(1.0 / (1.0 + math.exp(2.0)), abs=1e-5)
    # ...and the same estimate is lost once the caller demands more confidence.
    det = OnnxLineDetector(constant_model(tmp_path, [0.0, 0.0, -2.0]), min_confidence=0.2)
    assert det.detect(frame).lost


def test_onnx_input_size_from_graph_and_metadata(tmp_path):
    det = OnnxLineDetector(constant_model(tmp_path, [0.0, 0.0], h=64, w=160))
    assert (det.spec.width, det.spec.height) == (160, 64)
    assert det.spec.mean == pytest.approx(contract.IMAGENET_MEAN)
    named = constant_model(
        tmp_path, [0.0, 0.0], h=64, w=160, metadata={INPUT_SPEC_METADATA_KEY: "fast"}
    )
    assert OnnxLineDetector(named).spec == pp.FAST_SPEC
    # A dynamic input size is fine when the metadata names the spec.
    dyn = constant_model(
        tmp_path, [0.0, 0.0], h="H", w="W", metadata={INPUT_SPEC_METADATA_KEY: "seed"}
    )
    assert OnnxLineDetector(dyn).spec == pp.RESNET18_224_SPEC
    # The InputSpec.to_metadata form is understood too.
    spec = pp.InputSpec(96, 48, mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25))
    full = constant_model(tmp_path, [0.0, 0.0], h=48, w=96, metadata=spec.to_metadata())
    assert OnnxLineDetector(full).spec == spec


def test_onnx_rejects_inconsistent_models(tmp_path):
    wrong = constant_model(
        tmp_path, [0.0, 0.0], h=64, w=160, metadata={INPUT_SPEC_METADATA_KEY: "seed"}
    )
    with pytest.raises(ValueError, match="does not match"):
        OnnxLineDetector(wrong)
    unknown = constant_model(tmp_path, [0.0, 0.0], metadata={INPUT_SPEC_METADATA_KEY: "huge"})
    with pytest.raises(ValueError, match="huge"):
        OnnxLineDetector(unknown)
    dyn = constant_model(tmp_path, [0.0, 0.0], h="H", w="W")
    with pytest.raises(ValueError, match="spec="):
        OnnxLineDetector(dyn)
    with pytest.raises(ValueError, match=r"expected \(1, 2\)"):
        OnnxLineDetector(constant_model(tmp_path, [0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(FileNotFoundError):
        OnnxLineDetector(tmp_path / "missing.onnx")
    with pytest.raises(ValueError, match="threads"):
        OnnxLineDetector(constant_model(tmp_path, [0.0, 0.0]), threads=0)


def test_onnx_rejects_wrong_input_name(tmp_path):
    zero = helper.make_tensor("z", TensorProto.FLOAT, [1, 2], [0.0, 0.0])
    node = helper.make_node("Add", ["image", "image"], ["doubled"])
    red = helper.make_node("ReduceSum", ["doubled"], ["s"], keepdims=0)
    out_node = helper.make_node("Add", ["z", "s"], [contract.ONNX_OUTPUT_NAME])
    out = helper.make_tensor_value_info(contract.ONNX_OUTPUT_NAME, TensorProto.FLOAT, [1, 2])
    graph = helper.make_graph(
        [node, red, out_node], "g", [line_input(name="image")], [out], initializer=[zero]
    )
    with pytest.raises(ValueError, match="input 'input' not found"):
        OnnxLineDetector(save_line_model(graph, tmp_path / "bad.onnx"))


# ---------------------------------------------------------------------------- threshold baseline


def test_both_detectors_satisfy_the_protocol(tmp_path):
    assert isinstance(ThresholdLineDetector(), LineDetector)
    assert isinstance(OnnxLineDetector(constant_model(tmp_path, [0.0, 0.0])), LineDetector)


@pytest.mark.parametrize(
    ("x_mid", "slope"), [(600.0, 0.0), (250.0, 0.0), (480.0, 0.4), (700.0, -0.5)]
)
def test_threshold_finds_dark_line_at_middle_row(x_mid, slope):
    est = ThresholdLineDetector(threshold=120).detect(line_frame(x_mid, slope))
    assert not est.lost
    assert est.x_px == pytest.approx(x_mid, abs=2.0)
    assert est.y_px == pytest.approx(contract.CROP_TOP + contract.CROP_MID_ROW)
    assert est.confidence == pytest.approx(1.0)
    # The normalized output follows the OriginBot label convention.
    assert (est.xn, est.yn) == pytest.approx(contract.crop_to_norm(est.x_px, contract.CROP_MID_ROW))


def test_threshold_lost_without_line_or_when_swallowed():
    det = ThresholdLineDetector(threshold=120, min_area_px=300)
    blank = np.full((contract.FRAME_HEIGHT, contract.FRAME_WIDTH, 3), FLOOR, np.uint8)
    est = det.detect(blank)
    assert est.lost and est.confidence == 0.0 and math.isnan(est.x_px)
    speck = blank.copy()
    cv2.circle(speck, (400, 272), 5, (LINE, LINE, LINE), -1)  # ~80 px², under min_area_px
    assert det.detect(speck).lost
    # Dim light: the whole floor falls under the fixed threshold; never report its centroid.
    dim = line_frame(600.0, floor=90, line=15)
    assert det.detect(dim).lost


def test_threshold_light_line_and_competing_blobs():
    frame = line_frame(300.0, floor=50, line=230)
    est = ThresholdLineDetector(threshold=140, dark_line=False).detect(frame)
    assert est.x_px == pytest.approx(300.0, abs=2.0)
    # A dark patch near the crop's top edge, larger than the line: "largest" takes the patch,
    # "nearest_middle" the line; either way confidence drops below 1.
    frame = line_frame(700.0)
    cv2.rectangle(frame, (50, 160), (350, 200), (LINE, LINE, LINE), -1)
    largest = ThresholdLineDetector(threshold=120).detect(frame)
    nearest = ThresholdLineDetector(threshold=120, select="nearest_middle").detect(frame)
    assert largest.x_px < 400
    assert nearest.x_px == pytest.approx(700.0, abs=2.0)
    assert 0.0 < nearest.confidence < 1.0


def test_threshold_accepts_mono8_and_nv12():
    frame = line_frame(520.0)
    det = ThresholdLineDetector(threshold=120)
    mono = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    assert det.detect(mono, encoding="mono8").x_px == pytest.approx(520.0, abs=2.0)
    assert det.detect(pp.bgr_to_nv12(frame), encoding="nv12").x_px == pytest.approx(520.0, abs=2.0)


def test_threshold_rejects_bad_parameters():
    with pytest.raises(ValueError, match="threshold"):
        ThresholdLineDetector(threshold=300)
    with pytest.raises(ValueError, match="blur_ksize"):
        ThresholdLineDetector(blur_ksize=4)
    with pytest.raises(ValueError, match="select"):
        ThresholdLineDetector(select="best")  # type: ignore[arg-type]


def test_tune_threshold_otsu_and_sweep():
    rng = np.random.default_rng(0)
    xs = [200.0, 450.0, 610.0, 800.0]
    frames = []
    for x in xs:
        f = line_frame(x, slope=float(rng.uniform(-0.3, 0.3))).astype(np.int16)
        f += rng.integers(-10, 11, size=f.shape, dtype=np.int16)  # sensor noise
        frames.append(np.clip(f, 0, 255).astype(np.uint8))
    otsu = tune_threshold(frames)
    # Midway between the two classes' means, not at the edge of the histogram gap.
    assert otsu == pytest.approx((LINE + FLOOR) / 2, abs=10)
    swept = tune_threshold(frames, labels=xs)
    # Every threshold between the noisy line and floor levels works; the median of the
    # working range keeps the largest margin to both.
    assert LINE + 30 < swept < FLOOR - 30
    det = ThresholdLineDetector(threshold=swept)
    for f, x in zip(frames, xs, strict=True):
        assert det.detect(f).x_px == pytest.approx(x, abs=3.0)
    # (x, y) labels are accepted; only x is scored.
    assert tune_threshold(frames, labels=[(x, 112.0) for x in xs]) == swept
    # The fixed value does not follow the light: the same line at 40 % light is lost.
    dim = (line_frame(600.0).astype(np.float32) * 0.4).astype(np.uint8)
    assert det.detect(dim).lost


def test_tune_threshold_rejects_bad_input():
    with pytest.raises(ValueError, match="no frames"):
        tune_threshold([])
    with pytest.raises(ValueError, match="labels"):
        tune_threshold([line_frame()], labels=[1.0, 2.0])
    with pytest.raises(ValueError, match="not finite"):
        tune_threshold([line_frame()], labels=[float("nan")])


def test_lost_estimate_helper():
    est = LineEstimate.lost_estimate(0.01, xn=3.0)
    assert est.lost and est.confidence == 0.0 and math.isnan(est.y_px) and est.xn == 3.0


def test_robot_side_modules_do_not_import_torch():
    import subprocess
    import sys

    code = (
        "import sys, edgedrive.perception.line, edgedrive.control.line; "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'torchvision')]; "
        "sys.exit(f'torch imported: {bad[:3]}' if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
