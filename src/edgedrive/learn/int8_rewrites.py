"""Exact rewrites of a quantized (QDQ) graph that change only which ONNX Runtime kernel runs.

* **Kernel choice** (:func:`rebase_conv_weights`): ONNX Runtime's CPU EP runs a quantized
  convolution whose int8 weights have zero point 0 (the quantizer's symmetric weights) through
  its direct symmetric-conv kernels, and any other through im2col and its quantized GEMM,
  which uses AMX on CPUs that have it. The GEMM wins on the deep layers (many output channels,
  long kernels) and loses on the wide early ones, where it also barely gains from a second
  thread. Moving the int8 weights of the convs with >= 128 output channels and >= 512 weights
  per output channel to zero point -1 (``w_q - 1``: exactly the same dequantized weights)
  sends those, and only those, to the GEMM. docs/performance.md has the per-layer timings
  behind the thresholds. A model of <= 64 channels (the fast line model) is left as it is.
* **Stem** (:func:`space_to_depth_stem`): the direct kernels are slow on a stride-2 conv with
  3 input channels (ResNet18's 7x7 conv1; docs/performance.md). It is rewritten as a
  ``SpaceToDepth`` (blocksize 2) of the float input, ahead of its QuantizeLinear, and a
  stride-1 conv on 12 channels with the int8 weights rearranged and zero-filled (7x7 -> 4x4).
  The integer sums are the same products, so the output is bit for bit the same.
* **Weights** (:data:`WEIGHT_RANGE`): ONNX Runtime's x86 kernels without VNNI add products in
  int16 pairs that saturate with 8-bit weights, so an 8-bit model computes other sums there
  than on VNNI, AMX or ARM, and the two rewrites above, which regroup the products, stop
  being exact. 7-bit weights keep every kernel exact (docs/models.md has what each costs).
* **Shape hints** (:func:`drop_value_info`): the quantizer's recorded intermediate shapes let
  ONNX Runtime fold a computed Reshape shape into one that fails on 0 rows; dropping them
  changes no node.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import onnx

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


def drop_value_info(model: onnx.ModelProto) -> int:
    """Remove the graph's recorded intermediate shapes, in place; returns how many went.

    The quantizer saves its shape inference as ``value_info``, with one symbolic batch dim
    (``unk__N``) shared by every tensor that has the same rows. With those hints ONNX
    Runtime's basic optimizations fold a computed Reshape shape such as torchvision's
    ``boxes.reshape(boxes.shape)`` (Concat of Gather(Shape(x), i)) into the constant
    ``[0, -1]``, which cannot be resolved for a tensor of 0 rows: the model then fails on
    every frame whose box stage keeps no box. Without the hints the shape stays computed,
    as in the FP32 export (which records none). Only shape annotations go: the nodes,
    weights and results are unchanged, and ONNX Runtime infers the shapes itself.
    """
    n = len(model.graph.value_info)
    del model.graph.value_info[:]
    return n
