"""Line-contract ONNX models built in the tests: a graph saved with its metadata, and a model
whose output ignores the image (tests/perception/, tests/label/test_label_prelabels.py)."""

from __future__ import annotations

from pathlib import Path

import onnx
from onnx import TensorProto, helper

from edgedrive import contract


def save_line_model(
    graph: onnx.GraphProto, path: Path, metadata: dict[str, str] | None = None
) -> Path:
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def line_input(h: int | str = 224, w: int | str = 224, name: str = contract.ONNX_INPUT_NAME):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, 3, h, w])


def constant_model(tmp_path: Path, values: list[float], h=224, w=224, **kw) -> Path:
    """A graph whose output ignores the image: (input * 0) summed, plus constant values."""
    n = len(values)
    const = helper.make_tensor("c", TensorProto.FLOAT, [1, n], values)
    zero = helper.make_tensor("z", TensorProto.FLOAT, [], [0.0])
    nodes = [
        helper.make_node("ReduceSum", ["input"], ["s"], keepdims=0),
        helper.make_node("Mul", ["s", "z"], ["s0"]),
        helper.make_node("Add", ["c", "s0"], [contract.ONNX_OUTPUT_NAME]),
    ]
    out = helper.make_tensor_value_info(contract.ONNX_OUTPUT_NAME, TensorProto.FLOAT, [1, n])
    graph = helper.make_graph(nodes, "const", [line_input(h, w)], [out], initializer=[const, zero])
    return save_line_model(graph, tmp_path / f"const_{n}_{h}x{w}.onnx", kw.get("metadata"))
