"""INT8 quantization: the conv weight rebasing that picks ONNX Runtime's GEMM kernels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime.quantization")

from onnx import numpy_helper  # noqa: E402

from edgedrive.contract import ONNX_INPUT_NAME, ONNX_OUTPUT_NAME  # noqa: E402
from edgedrive.learn import int8_rewrites, quantize  # noqa: E402
from edgedrive.learn.export import ort_session, run_onnx  # noqa: E402
from onnx_models import stem_model, tiny_model  # noqa: E402


def _dequantized_weights(path: Path) -> dict[str, np.ndarray]:
    """Every DequantizeLinear of a 4-D initializer, evaluated in numpy: name -> float weights."""
    model = onnx.load(str(path))
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    out = {}
    for node in model.graph.node:
        if node.op_type == "DequantizeLinear" and node.input[0] in inits:
            w = inits[node.input[0]]
            if w.ndim != 4:
                continue
            scale, zp = inits[node.input[1]], inits[node.input[2]]
            shape = (-1, 1, 1, 1) if scale.ndim == 1 else ()
            deq = (w.astype(np.int32) - zp.astype(np.int32).reshape(shape)) * scale.reshape(shape)
            out[node.input[0]] = deq.astype(np.float32)
    return out


def _raw_weights_of(model: onnx.ModelProto) -> dict[str, np.ndarray]:
    """The int8 4-D initializers read by a DequantizeLinear: name -> values."""
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    return {
        n.input[0]: inits[n.input[0]]
        for n in model.graph.node
        if n.op_type == "DequantizeLinear" and n.input[0] in inits and inits[n.input[0]].ndim == 4
    }


def _raw_weights(path: Path) -> dict[str, np.ndarray]:
    return _raw_weights_of(onnx.load(str(path)))


def _zero_points(path: Path) -> dict[str, np.ndarray]:
    model = onnx.load(str(path))
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    return {
        n.input[0]: inits[n.input[2]]
        for n in model.graph.node
        if n.op_type == "DequantizeLinear" and n.input[0] in inits and inits[n.input[0]].ndim == 4
    }


@pytest.mark.parametrize(
    ("per_channel", "bits"),
    [(False, 7), (False, 8), (True, 8)],
    ids=["tensor-7", "tensor-8", "channel-8"],
)
def test_rebase_keeps_weights_and_outputs(tmp_path: Path, per_channel: bool, bits: int) -> None:
    fp32 = tiny_model(tmp_path / "tiny.onnx")
    rng = np.random.default_rng(1)
    calib = rng.standard_normal((8, 3, 16, 16)).astype(np.float32)
    kw = {"per_channel": per_channel, "raise_on_fail": False, "weight_bits": bits}
    plain = quantize.quantize_int8(fp32, tmp_path / "plain.int8.onnx", calib, gemm_conv=False, **kw)
    gemm = quantize.quantize_int8(fp32, tmp_path / "gemm.int8.onnx", calib, **kw)
    assert gemm.gemm_conv and not plain.gemm_conv
    assert any("1 int8 conv weights moved" in n for n in gemm.notes), gemm.notes
    # Only the 128 -> 128 conv (1152 weights per channel) is rebased.
    zps = _zero_points(Path(gemm.path))
    assert set(zps) == set(_zero_points(Path(plain.path)))
    moved = {k for k, z in zps.items() if np.any(z != 0)}
    assert len(moved) == 1 and all(np.all(z == 0) for k, z in zps.items() if k not in moved)
    (zp,) = {int(v) for v in np.unique(zps[next(iter(moved))])}
    assert zp in int8_rewrites.GEMM_WEIGHT_ZERO_POINTS
    # The moved weights stay within the 7-bit range, where no kernel saturates.
    lo, hi = int8_rewrites.WEIGHT_RANGE[bits]
    w = _raw_weights(Path(gemm.path))[next(iter(moved))]
    assert lo <= w.min() and w.max() <= hi
    # The dequantized weights are the same bit for bit, so the outputs agree (the kernels may
    # round the requantized activations differently; allow one activation step's worth).
    a, b = _dequantized_weights(Path(plain.path)), _dequantized_weights(Path(gemm.path))
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    x = rng.standard_normal((4, 3, 16, 16)).astype(np.float32)
    ya = run_onnx(ort_session(plain.path), x)
    yb = run_onnx(ort_session(gemm.path), x)
    np.testing.assert_allclose(ya, yb, atol=2e-2)


def test_rebase_leaves_per_channel_7_bit_weights(tmp_path: Path) -> None:
    # Each 7-bit filter reaches -64 or +64, so no single zero point of -1 or +1 fits them all.
    fp32 = tiny_model(tmp_path / "tiny.onnx")
    calib = np.random.default_rng(1).standard_normal((8, 3, 16, 16)).astype(np.float32)
    rep = quantize.quantize_int8(fp32, tmp_path / "t.int8.onnx", calib, True, raise_on_fail=False)
    assert rep.weight_bits == 7
    assert any("0 int8 conv weights moved" in n for n in rep.notes), rep.notes
    assert all(np.all(z == 0) for z in _zero_points(Path(rep.path)).values())


def test_rebase_thresholds_and_skips(tmp_path: Path) -> None:
    fp32 = tiny_model(tmp_path / "tiny.onnx")
    calib = np.random.default_rng(2).standard_normal((4, 3, 16, 16)).astype(np.float32)
    rep = quantize.quantize_int8(
        fp32, tmp_path / "t.int8.onnx", calib, gemm_conv=False, raise_on_fail=False
    )
    model = onnx.load(rep.path)
    # 0 and 0: every symmetric int8 conv weight; a second pass finds nothing left to move.
    assert int8_rewrites.rebase_conv_weights(model, 0, 0) == 3
    assert int8_rewrites.rebase_conv_weights(model, 0, 0) == 0
    model = onnx.load(rep.path)
    assert int8_rewrites.rebase_conv_weights(model, min_out_channels=129) == 0
    lo, hi = int8_rewrites.WEIGHT_RANGE[rep.weight_bits]

    def w3_with(values: dict[int, int]) -> tuple[onnx.ModelProto, str]:
        model = onnx.load(rep.path)
        w3 = next(
            t for t in model.graph.initializer if numpy_helper.to_array(t).shape == (128, 128, 3, 3)
        )
        arr = numpy_helper.to_array(w3).copy()
        arr.flat[0], arr.flat[1] = 0, 0
        for i, v in values.items():
            arr.flat[i] = v
        w3.CopyFrom(numpy_helper.from_array(arr, w3.name))
        return model, w3.name

    # At the bottom of the range, the weight moves up by one instead of down.
    model, name = w3_with({0: lo, 1: hi - 1})
    assert int8_rewrites.rebase_conv_weights(model) == 1
    moved = _raw_weights_of(model)[name]
    assert moved.min() == lo + 1 and moved.max() == hi
    # Holding both ends of the range, it can move neither way: it is left alone.
    model, _ = w3_with({0: lo, 1: hi})
    assert int8_rewrites.rebase_conv_weights(model) == 0


@pytest.mark.parametrize(
    ("kernel", "pad", "opset", "per_channel"),
    [(7, 3, 13, True), (7, 3, 11, False), (3, 1, 13, False), (5, 2, 13, True), (4, 0, 11, False)],
)
def test_space_to_depth_stem_is_exact(
    tmp_path: Path, kernel: int, pad: int, opset: int, per_channel: bool
) -> None:
    fp32 = stem_model(tmp_path / "stem.onnx", kernel, pad, opset)
    rng = np.random.default_rng(4)
    calib = rng.standard_normal((8, 3, 32, 32)).astype(np.float32)
    kw = {"per_channel": per_channel, "raise_on_fail": False}
    plain = quantize.quantize_int8(fp32, tmp_path / "p.int8.onnx", calib, s2d_stem=False, **kw)
    s2d = quantize.quantize_int8(fp32, tmp_path / "s.int8.onnx", calib, **kw)
    assert s2d.s2d_stem and not plain.s2d_stem
    assert any("1 stem conv rewritten" in n for n in s2d.notes), s2d.notes
    model = onnx.load(s2d.path)
    ops = [n.op_type for n in model.graph.node]
    assert ops.count("SpaceToDepth") == 1
    stem = next(t for t in model.graph.initializer if t.name.startswith("w1") and len(t.dims) == 4)
    taps = (kernel + pad % 2 + 1) // 2  # ceil((k + pad_begin % 2) / 2)
    assert list(stem.dims) == [16, 12, taps, taps]
    # The same integer sums: the outputs agree bit for bit, and so does the contract.
    x = rng.standard_normal((5, 3, 32, 32)).astype(np.float32)
    np.testing.assert_array_equal(
        run_onnx(ort_session(plain.path), x), run_onnx(ort_session(s2d.path), x)
    )
    sess = ort_session(s2d.path)
    assert [i.name for i in sess.get_inputs()] == [ONNX_INPUT_NAME]
    assert [o.name for o in sess.get_outputs()] == [ONNX_OUTPUT_NAME]


def test_space_to_depth_stem_skips(tmp_path: Path) -> None:
    calib = np.random.default_rng(5).standard_normal((4, 3, 32, 32)).astype(np.float32)
    # Stride 1: nothing to gain, left alone.
    fp32 = stem_model(tmp_path / "s1.onnx", 3, 1, 13, stride=1)
    rep = quantize.quantize_int8(fp32, tmp_path / "s1.int8.onnx", calib, raise_on_fail=False)
    assert any("0 stem conv rewritten" in n for n in rep.notes), rep.notes
    # Too many input channels for the limit; and a second pass finds nothing left.
    fp32 = stem_model(tmp_path / "s2.onnx", 7, 3, 13)
    rep = quantize.quantize_int8(
        fp32, tmp_path / "s2.int8.onnx", calib, s2d_stem=False, raise_on_fail=False
    )
    model = onnx.load(rep.path)
    assert int8_rewrites.space_to_depth_stem(model, max_in_channels=2) == 0
    assert int8_rewrites.space_to_depth_stem(model) == 1
    assert int8_rewrites.space_to_depth_stem(model) == 0
