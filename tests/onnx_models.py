"""Small ONNX models built in the tests: quantization, kernel paths, the self-check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from edgedrive.contract import ONNX_INPUT_NAME, ONNX_OUTPUT_NAME


def random_init(rng: np.random.Generator):
    """init(name, shape, scale): a float32 initializer of normal noise times ``scale``."""

    def init(name: str, shape: tuple[int, ...], scale: float) -> onnx.TensorProto:
        return numpy_helper.from_array(
            (rng.standard_normal(shape) * scale).astype(np.float32), name
        )

    return init


def save_pooled_classifier(
    path: Path, name: str, body: list, last: str, inits: list, size: int, opset: int, ir: int
) -> Path:
    """``body`` (input -> ``last``), then global pool, Flatten, Gemm ``wf``/``bf`` -> 2 outputs;
    a (1, 3, size, size) input; saved to ``path``."""
    nodes = [
        *body,
        helper.make_node("GlobalAveragePool", [last], ["p"]),
        helper.make_node("Flatten", ["p"], ["f"]),
        helper.make_node("Gemm", ["f", "wf", "bf"], [ONNX_OUTPUT_NAME], transB=1),
    ]
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info(ONNX_INPUT_NAME, TensorProto.FLOAT, [1, 3, size, size])],
        [helper.make_tensor_value_info(ONNX_OUTPUT_NAME, TensorProto.FLOAT, [1, 2])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
    model.ir_version = ir
    onnx.save(model, str(path))
    return path


def tiny_model(path: Path, seed: int = 0) -> Path:
    """Conv 3->32 (3x3), ReLU, Conv 32->128 (3x3, 288 weights/channel), Conv 128->128 (3x3,
    1152), global pool, Gemm -> 2: one conv under, two over the channel threshold, one of
    those under the kernel-size one."""
    init = random_init(np.random.default_rng(seed))
    inits = [
        init("w1", (32, 3, 3, 3), 0.3),
        init("b1", (32,), 0.1),
        init("w2", (128, 32, 3, 3), 0.1),
        init("b2", (128,), 0.1),
        init("w3", (128, 128, 3, 3), 0.05),
        init("b3", (128,), 0.1),
        init("wf", (2, 128), 0.1),
        init("bf", (2,), 0.0),
    ]
    pads = [1, 1, 1, 1]
    nodes = [
        helper.make_node("Conv", [ONNX_INPUT_NAME, "w1", "b1"], ["c1"], pads=pads),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2", "b2"], ["c2"], pads=pads),
        helper.make_node("Relu", ["c2"], ["r2"]),
        helper.make_node("Conv", ["r2", "w3", "b3"], ["c3"], pads=pads),
        helper.make_node("Relu", ["c3"], ["r3"]),
    ]
    return save_pooled_classifier(path, "tiny", nodes, "r3", inits, 16, opset=13, ir=8)


def stem_model(path: Path, kernel: int, pad: int, opset: int, stride: int = 2) -> Path:
    """Conv 3->16 (kernel x kernel, stride, pad) on a 1x3x32x32 input, ReLU, Conv 16->16,
    global pool, Gemm -> 2: a ResNet-like stem at a small size."""
    init = random_init(np.random.default_rng(3))
    inits = [
        init("w1", (16, 3, kernel, kernel), 0.2),
        init("b1", (16,), 0.1),
        init("w2", (16, 16, 3, 3), 0.1),
        init("b2", (16,), 0.1),
        init("wf", (2, 16), 0.1),
        init("bf", (2,), 0.0),
    ]
    nodes = [
        helper.make_node(
            "Conv",
            [ONNX_INPUT_NAME, "w1", "b1"],
            ["c1"],
            kernel_shape=[kernel, kernel],
            strides=[stride, stride],
            pads=[pad] * 4,
        ),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2", "b2"], ["c2"], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c2"], ["r2"]),
    ]
    return save_pooled_classifier(path, "stem", nodes, "r2", inits, 32, opset=opset, ir=7)


def residual_model(path: Path, seed: int = 6) -> Path:
    """A ResNet-like line model on a 1x3x32x64 input: a 7x7 stride-2 stem, a residual block
    (two 3x3 convs and an Add), a 6x6 16 -> 128 conv (576 weights per filter: rebased onto the
    GEMM kernels), global
    pool and Gemm -> 2 (xn, yn) with small outputs, so that the gate passes."""
    init = random_init(np.random.default_rng(seed))
    inits = [
        init("w1", (16, 3, 7, 7), 0.1),
        init("b1", (16,), 0.1),
        init("w2", (16, 16, 3, 3), 0.1),
        init("b2", (16,), 0.1),
        init("w3", (16, 16, 3, 3), 0.1),
        init("b3", (16,), 0.1),
        init("w4", (128, 16, 6, 6), 0.05),
        init("b4", (128,), 0.1),
        init("wf", (2, 128), 0.01),
        init("bf", (2,), 0.0),
    ]
    nodes = [
        helper.make_node(
            "Conv",
            [ONNX_INPUT_NAME, "w1", "b1"],
            ["c1"],
            kernel_shape=[7, 7],
            strides=[2, 2],
            pads=[3] * 4,
        ),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2", "b2"], ["c2"], pads=[1] * 4),
        helper.make_node("Relu", ["c2"], ["r2"]),
        helper.make_node("Conv", ["r2", "w3", "b3"], ["c3"], pads=[1] * 4),
        helper.make_node("Add", ["c3", "r1"], ["a3"]),
        helper.make_node("Relu", ["a3"], ["r3"]),
        helper.make_node("Conv", ["r3", "w4", "b4"], ["c4"], pads=[2, 2, 3, 3]),
        helper.make_node("Relu", ["c4"], ["r4"]),
    ]
    model_path = save_pooled_classifier(path, "residual", nodes, "r4", inits, 32, opset=13, ir=8)
    # A 32x64 input (the helper makes squares): rewrite the declared input shape.
    model = onnx.load(str(model_path))
    model.graph.input[0].type.tensor_type.shape.dim[3].dim_value = 64
    onnx.save(model, str(model_path))
    return model_path
