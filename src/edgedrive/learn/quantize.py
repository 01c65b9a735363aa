"""INT8 (ONNX Runtime static QDQ) quantization of a line model with an accuracy gate.

* :func:`quantize_int8` calibrates on ~100 preprocessed images, quantizes to QDQ, checks the
  result loads in ONNX Runtime, then gates it: FP32 and INT8 run on held-out (validation) images
  and the drift between their line points, in 960x544 frame px, must have mean <= 2 px and
  P95 <= 5 px. A model that fails is written as ``<name>.rejected.onnx`` (never under the
  deployable name) and :class:`Int8GateError` is raised (or a report with ``passed=False``).
  A model that passes gets the runtime self-check's reference frames (perception.selfcheck).
* Per-channel QDQ needs opset >= 13 (``DequantizeLinear`` gained ``axis`` there; an opset-11
  model quantizes, then ONNX Runtime refuses to load it). With ``per_channel=True`` an older
  graph is converted to opset 13 for quantization only; the FP32 opset-11 file for the board
  is left as it is.
* The exact graph rewrites (``gemm_conv``, ``s2d_stem``) and the weight width
  (``weight_bits``) are :mod:`edgedrive.learn.int8_rewrites`'s. The gate measures the file as
  written.

Latency: :mod:`edgedrive.learn.latency`; the X3 board's toolchain files:
:mod:`edgedrive.learn.x3_toolchain`.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from edgedrive.contract import ONNX_INPUT_NAME
from edgedrive.errors import UserError
from edgedrive.learn.export import onnx_opset, ort_session, store_reference
from edgedrive.learn.int8_rewrites import (
    DEFAULT_WEIGHT_BITS,
    WEIGHT_RANGE,
    rebase_conv_weights,
    space_to_depth_stem,
)
from edgedrive.perception.preprocess import InputSpec, normalize_batch
from edgedrive.perception.selfcheck import (
    Reference,
    cpu_description,
    line_px_distance,
    run_frames,
)

#: The accuracy gate (960x544 frame px).
GATE_MAX_MEAN_PX = 2.0
GATE_MAX_P95_PX = 5.0
#: Calibration images to use by default (the OriginBot's X3 toolchain asks for 20..100).
DEFAULT_CALIBRATION = 100
#: Reference frames stored for the runtime's self-check (perception.selfcheck): the gate frames
#: that drifted most from FP32 (the most sensitive to other arithmetic) and evenly spread ones.
SELFCHECK_WORST_FRAMES = 2
SELFCHECK_SPREAD_FRAMES = 2
#: The self-check's tolerances, frame px, the gate's own: another CPU may move a reference
#: frame's line point from the exporting machine's by at most the gate's P95, and the frames'
#: mean by at most the gate's mean. (Same integer sums do not mean the same point: ARM's
#: per-tensor requantization can round one step apart, which moved a per-tensor ResNet18's
#: point by up to 4 px on 1 of 40 frames, docs/models.md.)
SELFCHECK_TOLERANCE_PX = GATE_MAX_P95_PX
SELFCHECK_TOLERANCE_MEAN_PX = GATE_MAX_MEAN_PX
PER_CHANNEL_MIN_OPSET = 13


class Int8GateError(UserError, RuntimeError):
    """The INT8 model drifts too far from FP32; ``report`` has the figures and the paths."""

    def __init__(self, message: str, report: Int8Report) -> None:
        super().__init__(message)
        self.report = report


@dataclass
class Int8Report:
    """Result of a quantization: drift in 960x544 frame px and where the file went."""

    passed: bool
    mean_px: float
    p95_px: float
    max_px: float
    n_gate: int
    n_calibration: int
    per_channel: bool
    gemm_conv: bool
    s2d_stem: bool
    weight_bits: int
    source_opset: int
    quantized_opset: int
    path: str  # the deployable INT8 file, or the .rejected.onnx file when not passed
    fp32_path: str
    max_mean_px: float = GATE_MAX_MEAN_PX
    max_p95_px: float = GATE_MAX_P95_PX
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def rejected_path(out_path: str | Path) -> Path:
    """``model.int8.onnx`` -> ``model.int8.rejected.onnx``."""
    p = Path(out_path)
    stem = p.name[: -len(".onnx")] if p.name.endswith(".onnx") else p.name
    return p.with_name(stem + ".rejected.onnx")


class CalibrationReader:
    """ONNX Runtime's CalibrationDataReader over (N, 3, H, W) images: one float32 frame per
    call, fed to the model's input ``input_name``. Every kind's INT8 calibration uses it."""

    def __init__(self, images: np.ndarray, input_name: str = ONNX_INPUT_NAME) -> None:
        self._images = images
        self._input_name = input_name
        self._it: Iterator[np.ndarray] = iter(images)

    def get_next(self) -> dict[str, np.ndarray] | None:
        x = next(self._it, None)
        return None if x is None else {self._input_name: x[None].astype(np.float32)}

    def rewind(self) -> None:
        self._it = iter(self._images)


def _as_nchw(images: np.ndarray | Sequence[np.ndarray], what: str) -> np.ndarray:
    arr = np.asarray(images, dtype=np.float32)
    if arr.ndim == 5 and arr.shape[1] == 1:  # a stack of (1, 3, H, W) preprocess() outputs
        arr = arr[:, 0]
    if arr.ndim != 4 or arr.shape[1] != 3 or len(arr) == 0:
        raise ValueError(f"{what}: expected preprocessed images (N, 3, H, W), got {arr.shape}")
    return arr


def drift_px(fp32_path: str | Path, int8_path: str | Path, images: np.ndarray) -> np.ndarray:
    """Per-image distance between FP32 and INT8 line points, in 960x544 frame px."""
    images = _as_nchw(images, "drift images")
    return line_px_distance(
        run_frames(ort_session(fp32_path), images), run_frames(ort_session(int8_path), images)
    )


def selfcheck_frames(drift: np.ndarray) -> np.ndarray:
    """Indices of the reference frames for the self-check, given each gate frame's drift."""
    worst = np.argsort(-drift, kind="stable")[:SELFCHECK_WORST_FRAMES]
    rest = np.setdiff1d(np.arange(len(drift)), worst)
    spread = rest[
        np.linspace(0, len(rest) - 1, min(SELFCHECK_SPREAD_FRAMES, len(rest))).astype(int)
    ]
    return np.sort(np.concatenate([worst, spread])) if len(rest) else np.sort(worst)


def embed_selfcheck(
    path: str | Path,
    images: np.ndarray,
    fp32_path: str | Path | None = None,
    tolerance_px: float = SELFCHECK_TOLERANCE_PX,
    tolerance_mean_px: float = SELFCHECK_TOLERANCE_MEAN_PX,
) -> None:
    """Store ``images`` and this machine's outputs for them in the model's metadata, in place.

    The runtime (:func:`edgedrive.perception.selfcheck.check_session`) reruns them when it
    loads the model. With ``fp32_path``, the FP32 model's outputs are stored too.
    """
    images = _as_nchw(images, "self-check images")
    ref = Reference(
        inputs=images,
        outputs=run_frames(ort_session(path), images),
        fp32_outputs=None if fp32_path is None else run_frames(ort_session(fp32_path), images),
        tolerance_px=tolerance_px,
        exported_cpu=cpu_description(),
        tolerance_mean_px=tolerance_mean_px,
    )
    store_reference(path, ref)


def quantize_int8(
    onnx_path: str | Path,
    out_path: str | Path,
    calibration_images: np.ndarray | Sequence[np.ndarray],
    per_channel: bool = False,
    gate_images: np.ndarray | Sequence[np.ndarray] | None = None,
    method: str = "minmax",
    max_mean_px: float = GATE_MAX_MEAN_PX,
    max_p95_px: float = GATE_MAX_P95_PX,
    raise_on_fail: bool = True,
    gemm_conv: bool = True,
    s2d_stem: bool = True,
    weight_bits: int = DEFAULT_WEIGHT_BITS,
) -> Int8Report:
    """Quantize an FP32 line model to INT8 QDQ, verify it loads, and gate its drift.

    ``calibration_images`` and ``gate_images``: preprocessed float32 (N, 3, H, W) (or a stack of
    ``preprocess`` outputs). Gate on validation images; without ``gate_images`` the calibration
    images are used and the report says so. ``method``: "minmax", "entropy" or "percentile".
    Activations are uint8 and weights int8 (U8S8): ONNX Runtime's x86 CPU EP fuses U8S8 QDQ
    into QLinearConv, but leaves S8S8 convs as float Conv between DQ and Q (slower;
    docs/models.md).
    ``gemm_conv``: apply :func:`rebase_conv_weights`; ``s2d_stem``: apply
    :func:`space_to_depth_stem` (:mod:`edgedrive.learn.int8_rewrites`). ``weight_bits``: 7 (the default: the same
    integer sums on every CPU kernel, :data:`WEIGHT_RANGE`) or 8 (saturates on x86 CPUs
    without VNNI).
    """
    from onnxruntime.quantization import (
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    methods = {
        "minmax": CalibrationMethod.MinMax,
        "entropy": CalibrationMethod.Entropy,
        "percentile": CalibrationMethod.Percentile,
    }
    if method not in methods:
        raise ValueError(f"method: expected one of {', '.join(methods)}, got {method!r}")
    if weight_bits not in WEIGHT_RANGE:
        raise ValueError(
            f"weight_bits: expected one of {sorted(WEIGHT_RANGE)}, got {weight_bits!r}"
        )
    onnx_path, out_path = Path(onnx_path), Path(out_path)
    calib = _as_nchw(calibration_images, "calibration_images")
    notes: list[str] = []
    if gate_images is None:
        gate = calib
        notes.append("gated on the calibration images (no gate_images given)")
    else:
        gate = _as_nchw(gate_images, "gate_images")
    src_opset = onnx_opset(onnx_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="edgedrive-int8-") as td:
        src = onnx_path
        if per_channel and src_opset < PER_CHANNEL_MIN_OPSET:
            from onnx import version_converter

            src = Path(td) / "fp32_opset13.onnx"
            converted = version_converter.convert_version(
                onnx.load(str(onnx_path)), PER_CHANNEL_MIN_OPSET
            )
            onnx.save(converted, str(src))
            notes.append(
                f"per-channel needs opset >= {PER_CHANNEL_MIN_OPSET}: quantized an opset-"
                f"{PER_CHANNEL_MIN_OPSET} conversion of the opset-{src_opset} graph"
            )
        prepped = Path(td) / "prepped.onnx"
        quant_pre_process(str(src), str(prepped), skip_symbolic_shape=True)
        tmp_out = Path(td) / "int8.onnx"
        quantize_static(
            str(prepped),
            str(tmp_out),
            CalibrationReader(calib),
            quant_format=QuantFormat.QDQ,
            per_channel=per_channel,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=methods[method],
            reduce_range=weight_bits == 7,
        )
        if gemm_conv or s2d_stem:
            proto = onnx.load(str(tmp_out))
            if s2d_stem:
                rewritten = space_to_depth_stem(proto)
                notes.append(
                    f"{rewritten} stem conv rewritten as SpaceToDepth + stride-1 conv "
                    "(same integer sums; faster ONNX Runtime kernel)"
                )
            if gemm_conv:
                moved = rebase_conv_weights(proto, weight_range=WEIGHT_RANGE[weight_bits])
                notes.append(
                    f"{moved} int8 conv weights moved to zero point -1 or +1 "
                    "(same dequantized values; ONNX Runtime's GEMM kernels)"
                )
            onnx.save(proto, str(tmp_out))
        # Verify it loads: ORT refuses some QDQ graphs (per-channel below opset 13) only here.
        try:
            ort_session(tmp_out)
        except Exception as err:
            raise RuntimeError(
                f"{onnx_path}: the INT8 model does not load in ONNX Runtime: {err}"
            ) from err
        q_opset = onnx_opset(tmp_out)
        d = drift_px(onnx_path, tmp_out, gate)
        mean, p95 = float(d.mean()), float(np.percentile(d, 95))
        passed = bool(mean <= max_mean_px and p95 <= max_p95_px)
        if passed:
            embed_selfcheck(tmp_out, gate[selfcheck_frames(d)], onnx_path)
            notes.append(
                f"self-check: {SELFCHECK_WORST_FRAMES + SELFCHECK_SPREAD_FRAMES} reference "
                f"frames stored (tolerance {SELFCHECK_TOLERANCE_PX} px on a frame, "
                f"{SELFCHECK_TOLERANCE_MEAN_PX} px mean)"
            )
        final = out_path if passed else rejected_path(out_path)
        if not passed and out_path.exists():
            # A stale accepted model beside a new FP32 one would be deployed by mistake.
            out_path.unlink()
            notes.append(f"removed the stale {out_path.name}")
        tmp_out.replace(final)
    report = Int8Report(
        passed=passed,
        mean_px=mean,
        p95_px=p95,
        max_px=float(d.max()),
        n_gate=len(gate),
        n_calibration=len(calib),
        per_channel=per_channel,
        gemm_conv=gemm_conv,
        s2d_stem=s2d_stem,
        weight_bits=weight_bits,
        source_opset=src_opset,
        quantized_opset=q_opset,
        path=str(final),
        fp32_path=str(onnx_path),
        max_mean_px=max_mean_px,
        max_p95_px=max_p95_px,
        notes=notes,
    )
    final.with_name(final.name[: -len(".onnx")] + ".report.json").write_text(
        json.dumps(report.to_dict(), indent=2), encoding="utf-8"
    )
    if not passed and raise_on_fail:
        raise Int8GateError(
            f"INT8 REJECTED: FP32-to-INT8 drift mean {mean:.2f} px (max {max_mean_px}), "
            f"P95 {p95:.2f} px (max {max_p95_px}) in 960-px frame pixels over {len(gate)} "
            f"images; written as {final}, not as {out_path}",
            report,
        )
    return report


def dataset_images(
    data_dir: str | Path,
    spec: InputSpec,
    split: str = "train",
    n: int | None = DEFAULT_CALIBRATION,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` images of one split, preprocessed as at runtime.

    Returns (uint8 RGB (N, H, W, 3), float32 (N, 3, H, W)); an evenly spread, seeded pick.
    """
    from edgedrive.learn.line.train import load_rgb, read_line_samples

    samples = [s for s in read_line_samples(data_dir) if s.split == split]
    if not samples:
        raise UserError(f"{data_dir}: no samples with split {split!r}")
    if n is not None and len(samples) > n:
        rng = np.random.default_rng(seed)
        samples = [samples[i] for i in sorted(rng.choice(len(samples), n, replace=False))]
    rgbs = []
    for s in samples:
        rgb = load_rgb(s.image, spec)
        if rgb is None:
            raise UserError(f"{s.image}: cannot be read (sample {s.id})")
        rgbs.append(rgb)
    rgb_u8 = np.stack(rgbs)
    return rgb_u8, normalize_batch(rgb_u8, spec)


def quantize_from_dataset(
    onnx_path: str | Path,
    out_path: str | Path,
    data_dir: str | Path,
    spec: InputSpec,
    n_calibration: int = DEFAULT_CALIBRATION,
    per_channel: bool = False,
    raise_on_fail: bool = True,
    gemm_conv: bool = True,
    s2d_stem: bool = True,
    weight_bits: int = DEFAULT_WEIGHT_BITS,
) -> Int8Report:
    """Calibrate on ``n_calibration`` train images and gate on the whole val split."""
    _, calib = dataset_images(data_dir, spec, "train", n_calibration)
    _, gate = dataset_images(data_dir, spec, "val", None)
    return quantize_int8(
        onnx_path,
        out_path,
        calib,
        per_channel,
        gate,
        raise_on_fail=raise_on_fail,
        gemm_conv=gemm_conv,
        s2d_stem=s2d_stem,
        weight_bits=weight_bits,
    )
