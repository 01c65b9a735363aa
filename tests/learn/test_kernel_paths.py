"""INT8 files compute the same on every CPU kernel path ONNX Runtime has (tests/kernel_paths.py).

The models are quantized here, on this machine's kernels, and run again on emulated AVX2 (no
VNNI) and ARM64 (NEON, dot product, i8mm) kernels. With 7-bit weights every kernel computes the
same integer sums, so the two rewrites stay exact and the outputs match this machine's (up to
the last-place rounding of the float ops around them); 8-bit weights saturate on AVX2, which also shows that the emulated path is really another
kernel. A path that cannot run here is skipped with its reason.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime.quantization")

import kernel_paths  # noqa: E402
from edgedrive.learn import quantize  # noqa: E402
from edgedrive.learn.export import ort_session  # noqa: E402
from edgedrive.perception.selfcheck import line_px_distance, run_frames  # noqa: E402
from onnx_models import residual_model, stem_model, tiny_model  # noqa: E402

# One worker runs them all: the models and each emulated run are built once (make test:
# --dist loadgroup).
#: Line-point difference (frame px) allowed between two kernel paths that compute the same
#: integer sums on these small models: rounding only, 500 times under the self-check's mean.
SAME_SUMS_PX = quantize.SELFCHECK_TOLERANCE_MEAN_PX / 500

#: What the self-check says of each emulated CPU (its /proc/cpuinfo is bound over the host's).
_DESCRIBED = {
    "x86-avx2": "x86_64: avx2",
    "arm64-neon": "aarch64: asimd",
    "arm64-dotprod": "aarch64: asimd asimddp",
    "arm64-i8mm": "aarch64: asimd asimddp i8mm sve",
}

pytestmark = [pytest.mark.kernels, pytest.mark.xdist_group("kernel_paths")]

# (name, builder, input shape, per_channel)
_STEMS = [
    ("stem7_pc", lambda p: stem_model(p, 7, 3, 13), (3, 32, 32), True),
    ("stem7_o11", lambda p: stem_model(p, 7, 3, 11), (3, 32, 32), False),
    ("stem3", lambda p: stem_model(p, 3, 1, 13), (3, 32, 32), False),
    ("stem5_pc", lambda p: stem_model(p, 5, 2, 13), (3, 32, 32), True),
]


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[Path, np.ndarray]:
    """Every test model file with its inputs: pairs without and with the rewrites."""
    d = tmp_path_factory.mktemp("kernel_models")
    rng = np.random.default_rng(11)
    out: dict[Path, np.ndarray] = {}

    def add_pair(fp32: Path, stem: str, shape: tuple, per_channel: bool, bits: int) -> None:
        calib = rng.standard_normal((8, *shape)).astype(np.float32)
        x = rng.standard_normal((4, *shape)).astype(np.float32)
        for rewrite in (False, True):
            rep = quantize.quantize_int8(
                fp32,
                d / f"{stem}_b{bits}_{'rw' if rewrite else 'plain'}.int8.onnx",
                calib,
                per_channel,
                raise_on_fail=False,
                gemm_conv=rewrite,
                s2d_stem=rewrite,
                weight_bits=bits,
            )
            out[Path(rep.path)] = x

    for name, build, shape, pc in _STEMS:
        add_pair(build(d / f"{name}.onnx"), name, shape, pc, 7)
    add_pair(stem_model(d / "sat.onnx", 3, 1, 13), "sat", (3, 32, 32), False, 8)
    add_pair(tiny_model(d / "tiny.onnx"), "tiny", (3, 16, 16), False, 7)
    # A model that passes the gate, so it carries a self-check reference.
    res = residual_model(d / "residual.onnx")
    x = rng.standard_normal((24, 3, 32, 64)).astype(np.float32)
    rep = quantize.quantize_int8(res, d / "residual.int8.onnx", x[:12], gate_images=x[12:])
    out[Path(rep.path)] = x[12:16]
    out[res] = x[12:16]  # FP32: float sums in another order on each path
    return out


@pytest.fixture(scope="module")
def native(models: dict[Path, np.ndarray]) -> dict[str, np.ndarray]:
    return {p.name: run_frames(ort_session(p), x) for p, x in models.items()}


def _pairs(names: list[str], bits: int) -> list[tuple[str, str]]:
    """(rewritten, plain) file names of the pairs quantized with ``bits``-bit weights."""
    return [(n, n.replace("_rw.", "_plain.")) for n in names if f"_b{bits}_rw." in n]


@pytest.fixture(scope="module", params=kernel_paths.PATHS)
def emulated(request: pytest.FixtureRequest, models: dict[Path, np.ndarray]) -> dict:
    reason = kernel_paths.unavailable(request.param)
    if reason is not None:
        pytest.skip(f"kernel path {request.param}: {reason}")
    return {"path": request.param, "out": kernel_paths.run_models(request.param, models)}


def test_rewrites_are_exact_on_every_path(emulated: dict, native: dict) -> None:
    out = emulated["out"]
    pairs = _pairs(sorted(native), 7)
    assert len(pairs) == len(_STEMS) + 1
    for rw, plain in pairs:
        np.testing.assert_array_equal(out[rw], out[plain], err_msg=f"{emulated['path']}: {rw}")
        np.testing.assert_array_equal(native[rw], native[plain], err_msg=f"native: {rw}")


def test_7_bit_models_match_this_machine(emulated: dict, native: dict) -> None:
    # The integer sums are the same on every kernel; the float ops around them (the input's
    # quantization, the final dequantization) may round differently in the last place.
    int8 = [n for n in native if ".int8." in n and "_b8_" not in n]
    assert len(int8) == 2 * len(_STEMS) + 3
    for n in int8:
        d = line_px_distance(emulated["out"][n], native[n])
        assert d.max() <= SAME_SUMS_PX, f"{emulated['path']}: {n}: up to {d.max():.4f} px"
    # FP32 sums run in another order on each path: close, not equal.
    np.testing.assert_allclose(emulated["out"]["residual.onnx"], native["residual.onnx"], atol=1e-5)


def test_selfcheck_passes_on_every_path(emulated: dict) -> None:
    result = json.loads(str(emulated["out"]["residual.int8.onnx.selfcheck"]))
    assert result["passed"] and result["max_px"] <= SAME_SUMS_PX, result
    assert result["frames"] == quantize.SELFCHECK_WORST_FRAMES + quantize.SELFCHECK_SPREAD_FRAMES
    # The emulated CPU is the one described, not this machine's.
    arch = "x86_64" if emulated["path"].startswith("x86") else "aarch64"
    assert result["cpu"].startswith(arch), result["cpu"]
    if os.geteuid() == 0:  # the emulated CPU's /proc/cpuinfo is bound over the host's
        assert result["cpu"] == _DESCRIBED[emulated["path"]]


def test_8_bit_weights_saturate_on_avx2(emulated: dict) -> None:
    """The reason for 7 bits, and the proof that the emulated AVX2 path runs other kernels."""
    if emulated["path"] != "x86-avx2":
        pytest.skip("saturation is an x86-without-VNNI effect")
    out = emulated["out"]
    rw, plain = "sat_b8_rw.int8.onnx", "sat_b8_plain.int8.onnx"
    assert line_px_distance(out[rw], out[plain]).max() > 10 * SAME_SUMS_PX
