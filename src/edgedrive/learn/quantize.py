"""INT8 (ONNX Runtime static QDQ) quantization with an accuracy gate, latency, vendor files.

* :func:`quantize_int8` calibrates on ~100 preprocessed images, quantizes to QDQ, checks the
  result loads in ONNX Runtime, then gates it: FP32 and INT8 run on held-out (validation) images
  and the drift between their line points, in 960x544 frame px, must have mean <= 2 px and
  P95 <= 5 px. A model that fails is written as ``<name>.rejected.onnx`` (never under the
  deployable name) and :class:`Int8GateError` is raised (or a report with ``passed=False``).
* Per-channel QDQ needs opset >= 13 (``DequantizeLinear`` gained ``axis`` there; an opset-11
  model quantizes, then ONNX Runtime refuses to load it). With ``per_channel=True`` an older
  graph is converted to opset 13 for quantization only; the FP32 opset-11 file for the board
  is left as it is.
* Kernel choice (``gemm_conv=True``, the default): ONNX Runtime's CPU EP runs a quantized
  convolution whose int8 weights have zero point 0 (the quantizer's symmetric weights) through
  its direct symmetric-conv kernels, and any other through im2col and
  its quantized GEMM, which uses AMX on CPUs that have it. The GEMM wins on the deep layers
  (many output channels, long kernels) and loses on the wide early ones, where it also barely
  gains from a second thread. :func:`rebase_conv_weights` moves the int8 weights of the convs
  with >= 128 output channels and >= 512 weights per output channel to zero point -1
  (``w_q - 1``: exactly the same dequantized weights), so those, and only those, take the
  GEMM. docs/performance.md has the per-layer timings behind the thresholds. The fast model
  (<= 64 channels) is left as it is. The gate below measures the file as written.
* Stem (``s2d_stem=True``, the default): the direct kernels are slow on a stride-2 conv with
  3 input channels (ResNet18's 7x7 conv1: about 3x fewer MAC/s than layer1).
  :func:`space_to_depth_stem` rewrites it as a ``SpaceToDepth`` (blocksize 2) of the float
  input, ahead of its QuantizeLinear, and a stride-1 conv on 12 channels with the int8 weights
  rearranged and zero-filled (7x7 -> 4x4). The integer sums are the same products, so the
  output is bit for bit the same; only the kernel's shape changes. docs/performance.md.
* Weights (``weight_bits=7``, the default): ONNX Runtime's x86 kernels without VNNI add
  products in int16 pairs that saturate with 8-bit weights (:data:`WEIGHT_RANGE`), so an
  8-bit model computes other sums there than on VNNI, AMX or ARM, and the two rewrites above,
  which regroup the products, stop being exact. 7-bit weights keep every kernel exact, so
  both rewrites, and the whole file, give the same output on every CPU. docs/models.md has
  what each choice costs.
* :func:`latency_table` measures median FP32 vs INT8 latency at 1 and 2 threads.
* :func:`write_hb_mapper_files` writes the config and calibration folder the X3 board's
  toolchain (hb_mapper, not runnable here) expects.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import yaml

from edgedrive.contract import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    ONNX_INPUT_NAME,
    VENDOR_MEAN_255,
    VENDOR_SCALE_255,
)
from edgedrive.learn.export import onnx_opset, ort_session, store_reference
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
#: Calibration images to use by default (the seed's toolchain asks for 20..100).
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


#: Zero points given to symmetric int8 conv weights by :func:`rebase_conv_weights`: -1 where
#: the weights can move down by one within the range, else +1.
GEMM_WEIGHT_ZERO_POINTS = (-1, 1)

#: The int8 weight values each weight width uses. ONNX Runtime's u8 x s8 kernels for x86 CPUs
#: without VNNI (AVX2, AVX-512 BW) multiply with VPMADDUBSW, which adds each pair of products
#: into an int16 with saturation; VNNI, AMX and ARM accumulate in int32. With 7-bit weights
#: a pair is at most 2 * 255 * 64 = 32640 <= 32767, so every kernel computes the same integer
#: sums; with 8 bits a pair can reach 2 * 255 * 128 and saturate on those CPUs only.
WEIGHT_RANGE: dict[int, tuple[int, int]] = {7: (-64, 64), 8: (-128, 127)}
DEFAULT_WEIGHT_BITS = 7
#: Convs rebased by default: at least this many output channels and weights per output channel.
GEMM_MIN_OUT_CHANNELS = 128
GEMM_MIN_KERNEL_WEIGHTS = 512


#: Stems rewritten by :func:`space_to_depth_stem`: at most this many input channels.
S2D_MAX_IN_CHANNELS = 4


class Int8GateError(RuntimeError):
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


class _Reader:
    """ONNX Runtime CalibrationDataReader over (N, 3, H, W) float32 images, one per call."""

    def __init__(self, images: np.ndarray) -> None:
        self._images = images
        self._it: Iterator[np.ndarray] = iter(images)

    def get_next(self) -> dict[str, np.ndarray] | None:
        x = next(self._it, None)
        return None if x is None else {ONNX_INPUT_NAME: x[None].astype(np.float32)}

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


def _initializers_and_uses(
    graph: onnx.GraphProto,
) -> tuple[dict[str, onnx.TensorProto], dict[str, int]]:
    """The graph's initializers by name, and how many node inputs read each tensor name."""
    inits = {t.name: t for t in graph.initializer}
    uses: dict[str, int] = {}
    for node in graph.node:
        for name in node.input:
            uses[name] = uses.get(name, 0) + 1
    return inits, uses


def rebase_conv_weights(
    model: onnx.ModelProto,
    min_out_channels: int = GEMM_MIN_OUT_CHANNELS,
    min_kernel_weights: int = GEMM_MIN_KERNEL_WEIGHTS,
    weight_range: tuple[int, int] = WEIGHT_RANGE[DEFAULT_WEIGHT_BITS],
) -> int:
    """Move symmetric int8 conv weights to zero point -1 or +1, in place; returns how many moved.

    A weight qualifies when it is a 4-D (O, I, kh, kw) int8 initializer with
    ``O >= min_out_channels`` and ``I * kh * kw >= min_kernel_weights``, read only by one
    DequantizeLinear whose zero point (per tensor or per channel) is an all-zero int8
    initializer read only there (0 and 0 rebase every such conv). Its values become
    ``w_q - 1`` with zero point -1 when that stays within ``weight_range``, else ``w_q + 1``
    with zero point +1; a weight that fits neither is left alone. ``(w_q - zp) * scale`` is
    unchanged bit for bit, and the values stay within the range the quantizer used, so the
    integer sums are the same on every kernel (see :data:`WEIGHT_RANGE`); the only effect is
    the kernel ONNX Runtime picks (module docstring). ONNX Runtime requires one zero point
    across a per-channel filter, hence one value for all channels.
    """
    from onnx import numpy_helper

    lo, hi = weight_range
    graph = model.graph
    inits, uses = _initializers_and_uses(graph)
    moved = 0
    for node in graph.node:
        if node.op_type != "DequantizeLinear" or len(node.input) < 3:
            continue
        w, zp = inits.get(node.input[0]), inits.get(node.input[2])
        if w is None or zp is None or w.data_type != onnx.TensorProto.INT8 or len(w.dims) != 4:
            continue
        out_ch, in_ch, kh, kw = w.dims
        if out_ch < min_out_channels or in_ch * kh * kw < min_kernel_weights:
            continue
        if uses[node.input[0]] != 1 or uses[node.input[2]] != 1:
            continue  # shared tensors: changing one would change another reader
        wa, za = numpy_helper.to_array(w), numpy_helper.to_array(zp)
        if za.dtype != np.int8 or np.any(za != 0):
            continue
        down, up = GEMM_WEIGHT_ZERO_POINTS
        if int(wa.min()) + down >= lo:
            shift = down
        elif int(wa.max()) + up <= hi:
            shift = up
        else:
            continue
        w.CopyFrom(numpy_helper.from_array((wa.astype(np.int16) + shift).astype(np.int8), w.name))
        zp.CopyFrom(numpy_helper.from_array(np.full(za.shape, shift, np.int8), zp.name))
        moved += 1
    return moved


def _attr(node: onnx.NodeProto, name: str, default: Any) -> Any:
    for a in node.attribute:
        if a.name == name:
            return onnx.helper.get_attribute_value(a)
    return default


def space_to_depth_stem(model: onnx.ModelProto, max_in_channels: int = S2D_MAX_IN_CHANNELS) -> int:
    """Rewrite the QDQ stem conv as SpaceToDepth + stride-1 conv, in place; returns 0 or 1.

    The stem qualifies when the graph input (static even H, W; read only by its
    QuantizeLinear) goes Q -> DQ -> Conv, each read only by the next, and the conv has
    stride 2, no dilation, one group, explicit pads, <= ``max_in_channels`` input channels
    and a 4-D int8 weight initializer read only by its DequantizeLinear.

    Why it is exact: with ``s = pad_begin % 2`` zero taps put in front, the conv reads
    ``x[2 (y - P) + m]`` at tap ``m = 2 i + b``, ``P = (pad_begin + s) / 2``, which is
    element ``(y - P + i, b)`` of the blocksize-2 SpaceToDepth. So the new conv has
    ``4 C`` channels, ``ceil((k + s) / 2)`` taps, pads ``P`` before and what keeps the output
    size after, and weights ``W'[o, (bh 2 + bw) C + c, i, j] = W[o, c, 2 i + bh - s,
    2 j + bw - s]`` (0 outside ``W``). Padding reads the input zero point, as QuantizeLinear
    turns 0.0 into, and zero weights add nothing, so every integer sum is unchanged.
    QuantizeLinear is elementwise with one scale, so quantizing after the rearrangement gives
    the same uint8 values. The float SpaceToDepth runs on every opset ONNX Runtime loads.
    """
    from onnx import helper, numpy_helper

    graph = model.graph
    inits, uses = _initializers_and_uses(graph)
    by_input: dict[str, list[onnx.NodeProto]] = {}
    for node in graph.node:
        if node.input:
            by_input.setdefault(node.input[0], []).append(node)
    for gin in graph.input:
        if gin.name in inits or uses.get(gin.name) != 1 or len(by_input.get(gin.name, [])) != 1:
            continue
        dims = gin.type.tensor_type.shape.dim
        if len(dims) != 4 or not all(d.HasField("dim_value") for d in dims[1:]):
            continue
        c_in, h, w = (d.dim_value for d in dims[1:])
        q = by_input[gin.name][0]
        if q.op_type != "QuantizeLinear" or uses.get(q.output[0]) != 1:
            continue
        dq = by_input.get(q.output[0], [None])[0]
        if dq is None or dq.op_type != "DequantizeLinear" or uses.get(dq.output[0]) != 1:
            continue
        conv = by_input.get(dq.output[0], [None])[0]
        if conv is None or conv.op_type != "Conv" or len(conv.input) < 2:
            continue
        wdq = next((n for n in graph.node if n.output and n.output[0] == conv.input[1]), None)
        if wdq is None or wdq.op_type != "DequantizeLinear" or uses.get(wdq.input[0]) != 1:
            continue
        w_init = inits.get(wdq.input[0])
        if w_init is None or w_init.data_type != onnx.TensorProto.INT8 or len(w_init.dims) != 4:
            continue
        out_ch, w_in, kh, kw = w_init.dims
        pads = list(_attr(conv, "pads", [0, 0, 0, 0]))
        if (
            c_in > max_in_channels
            or w_in != c_in
            or h % 2
            or w % 2
            or list(_attr(conv, "strides", [1, 1])) != [2, 2]
            or list(_attr(conv, "dilations", [1, 1])) != [1, 1]
            or _attr(conv, "group", 1) != 1
            or _attr(conv, "auto_pad", b"NOTSET") not in (b"NOTSET", "NOTSET")
            or len(pads) != 4
        ):
            continue
        new_k, new_pads, shift = [], [0, 0, 0, 0], []
        for axis, (size, k) in enumerate(((h, kh), (w, kw))):
            pb, pe = pads[axis], pads[axis + 2]
            s = pb % 2
            p_new = (pb + s) // 2
            k_new = -(-(k + s) // 2)
            out = (size + pb + pe - k) // 2 + 1
            pe_new = out - 1 - size // 2 - p_new + k_new  # keeps the output size
            if pe_new < 0:
                break
            new_k.append(k_new)
            shift.append(s)
            new_pads[axis], new_pads[axis + 2] = p_new, pe_new
        if len(new_k) != 2:
            continue
        wa = numpy_helper.to_array(w_init)
        # Zero-filled weights must dequantize to 0: one zero point per filter (all ORT takes).
        zp = numpy_helper.to_array(inits[wdq.input[2]]) if len(wdq.input) > 2 else np.zeros(1)
        zp_o = np.broadcast_to(np.asarray(zp, np.int8).reshape(-1, 1, 1, 1), (out_ch, 1, 1, 1))
        big = np.empty((out_ch, c_in, 2 * new_k[0], 2 * new_k[1]), np.int8)
        big[:] = zp_o
        big[:, :, shift[0] : shift[0] + kh, shift[1] : shift[1] + kw] = wa
        w_new = big.reshape(out_ch, c_in, new_k[0], 2, new_k[1], 2).transpose(0, 3, 5, 1, 2, 4)
        w_new = np.ascontiguousarray(w_new.reshape(out_ch, 4 * c_in, new_k[0], new_k[1]))
        w_init.CopyFrom(numpy_helper.from_array(w_new, w_init.name))
        s2d_out = gin.name + "_space_to_depth"
        graph.node.insert(
            list(graph.node).index(q),
            helper.make_node("SpaceToDepth", [gin.name], [s2d_out], blocksize=2, name=s2d_out),
        )
        q.input[0] = s2d_out
        # Shapes recorded for the stem's input tensors are now 12-channel: drop them.
        stale = {q.output[0], dq.output[0]}
        kept_info = [v for v in graph.value_info if v.name not in stale]
        del graph.value_info[:]
        graph.value_info.extend(kept_info)
        kept = [a for a in conv.attribute if a.name not in ("kernel_shape", "strides", "pads")]
        del conv.attribute[:]
        conv.attribute.extend(kept)
        conv.attribute.extend(
            [
                helper.make_attribute("kernel_shape", new_k),
                helper.make_attribute("strides", [1, 1]),
                helper.make_attribute("pads", new_pads),
            ]
        )
        return 1
    return 0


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
    into QLinearConv, but left 11 of ResNet18's 20 convs in S8S8 as float Conv between DQ
    and Q (about 3x slower here).
    ``gemm_conv``: apply :func:`rebase_conv_weights`; ``s2d_stem``: apply
    :func:`space_to_depth_stem` (module docstring). ``weight_bits``: 7 (the default: the same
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
            _Reader(calib),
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
    from edgedrive.learn.train_line import load_rgb, read_line_samples

    samples = [s for s in read_line_samples(data_dir) if s.split == split]
    if not samples:
        raise ValueError(f"{data_dir}: no samples with split {split!r}")
    if n is not None and len(samples) > n:
        rng = np.random.default_rng(seed)
        samples = [samples[i] for i in sorted(rng.choice(len(samples), n, replace=False))]
    rgbs = []
    for s in samples:
        rgb = load_rgb(s.image, spec)
        if rgb is None:
            raise ValueError(f"{s.image}: cannot be read (sample {s.id})")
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


def latency_ms(path: str | Path, threads: int, runs: int = 100, warmup: int = 10) -> float:
    """Median wall time in ms of one batch-1 ONNX Runtime inference at ``threads`` threads."""
    sess = ort_session(path, threads)
    inp = sess.get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    x = np.random.default_rng(0).standard_normal(shape).astype(np.float32)
    for _ in range(warmup):
        sess.run(None, {inp.name: x})
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {inp.name: x})
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def latency_table(
    models: dict[str, str | Path], threads: Sequence[int] = (1, 2), runs: int = 100
) -> list[dict[str, Any]]:
    """Rows ``{"model", "threads", "median_ms"}`` for each named model file and thread count."""
    return [
        {"model": name, "threads": t, "median_ms": latency_ms(path, t, runs)}
        for name, path in models.items()
        for t in threads
    ]


def format_latency_table(rows: list[dict[str, Any]]) -> str:
    """A Markdown table: one row per model, one column per thread count (median ms)."""
    threads = sorted({r["threads"] for r in rows})
    names = list(dict.fromkeys(r["model"] for r in rows))
    cell = {(r["model"], r["threads"]): r["median_ms"] for r in rows}
    head = "| model | " + " | ".join(f"{t} thread{'s' if t > 1 else ''} (ms)" for t in threads)
    lines = [head + " |", "|---" * (len(threads) + 1) + "|"]
    for n in names:
        vals = " | ".join(f"{cell[(n, t)]:.2f}" if (n, t) in cell else "-" for t in threads)
        lines.append(f"| {n} | {vals} |")
    return "\n".join(lines)


def _vendor_norm(spec: InputSpec) -> tuple[str, str]:
    """mean and scale strings on 0..255 values, as hb_mapper's data_mean_and_scale wants."""
    if tuple(spec.mean) == IMAGENET_MEAN and tuple(spec.std) == IMAGENET_STD:
        mean, scale = VENDOR_MEAN_255, VENDOR_SCALE_255
    else:
        mean = tuple(round(255.0 * m, 4) for m in spec.mean)
        scale = tuple(round(1.0 / (255.0 * s), 7) for s in spec.std)
    return " ".join(str(v) for v in mean), " ".join(str(v) for v in scale)


def write_hb_mapper_files(
    onnx_path: str | Path,
    out_dir: str | Path,
    calibration_rgb: np.ndarray,
    spec: InputSpec,
    model_name: str = "line_follower",
) -> Path:
    """Write ``hb_mapper_config.yaml`` and ``calibration_data_rgb/*.rgb`` for the X3 toolchain.

    ``calibration_rgb``: uint8 RGB (N, H, W, 3) at the model input size, *before*
    normalization (the toolchain inserts mean/scale itself, from the config). Each file is
    one image as raw uint8 NCHW bytes (1x3xHxW). Returns the config path. The board feeds
    NV12 at runtime (``input_type_rt: nv12``); its width and height must be even.
    """
    out_dir = Path(out_dir)
    rgb = np.asarray(calibration_rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or rgb.shape[1:] != (spec.height, spec.width, 3):
        raise ValueError(
            f"calibration_rgb: expected uint8 (N, {spec.height}, {spec.width}, 3), "
            f"got {rgb.dtype} {rgb.shape}"
        )
    if spec.width % 2 or spec.height % 2:
        raise ValueError(
            f"nv12 input needs an even width and height, got {spec.width}x{spec.height}"
        )
    cal_dir = out_dir / "calibration_data_rgb"
    cal_dir.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(rgb):
        np.ascontiguousarray(img.transpose(2, 0, 1)).tofile(cal_dir / f"{i:04d}.rgb")
    mean, scale = _vendor_norm(spec)
    config = {
        "model_parameters": {
            "onnx_model": Path(onnx_path).name,
            "march": "bernoulli2",  # the X3's BPU
            "layer_out_dump": False,
            "working_dir": "model_output",
            "output_model_file_prefix": f"{model_name}_{spec.width}x{spec.height}_nv12",
        },
        "input_parameters": {
            "input_name": ONNX_INPUT_NAME,
            "input_type_rt": "nv12",
            "input_type_train": "rgb",
            "input_layout_train": "NCHW",
            "input_shape": f"1x3x{spec.height}x{spec.width}",
            "norm_type": "data_mean_and_scale",
            "mean_value": mean,
            "scale_value": scale,
        },
        "calibration_parameters": {
            "cal_data_dir": f"./{cal_dir.name}",
            "cal_data_type": "uint8",
            "preprocess_on": False,
            "calibration_type": "kl",
        },
        "compiler_parameters": {
            "compile_mode": "latency",
            "debug": False,
            "optimize_level": "O3",
        },
    }
    path = out_dir / "hb_mapper_config.yaml"
    header = (
        "# hb_mapper makertbin --config hb_mapper_config.yaml --model-type onnx\n"
        f"# Written by edgedrive for {Path(onnx_path).name}; {len(rgb)} calibration images.\n"
        "# Not validated here: the vendor toolchain does not run on this machine.\n"
    )
    path.write_text(header + yaml.safe_dump(config, sort_keys=False), encoding="utf-8")
    return path
