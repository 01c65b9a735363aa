"""Tiny ONNX files shaped like Ultralytics YOLO exports (v5 and v8 output layouts, metadata).

The graph returns fixed rows (boxes in network-input px) plus 0 x the input's mean, so it
reads its input like a real model and the tests know exactly what comes out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper


def yolo_rows(
    boxes_xyxy: Sequence[Sequence[float]],
    class_ids: Sequence[int],
    scores: Sequence[float],
    n_classes: int,
    layout: str,
    n: int = 16,
    objectness: Sequence[float] | None = None,
) -> np.ndarray:
    """The raw output of a YOLO export holding these detections (the rest of N rows empty).

    v5: [1, n, 5 + classes] with the score split into objectness x class score; v8:
    [1, 4 + classes, n]. Boxes are xyxy in network-input px, written as cx, cy, w, h.
    """
    width = (5 if layout == "v5" else 4) + n_classes
    rows = np.zeros((n, width), np.float32)
    for k, (b, c, s) in enumerate(zip(boxes_xyxy, class_ids, scores, strict=True)):
        x1, y1, x2, y2 = b
        rows[k, :4] = [(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1]
        if layout == "v5":
            obj = 1.0 if objectness is None else objectness[k]
            rows[k, 4] = obj
            rows[k, 5 + c] = s / obj
        else:
            rows[k, 4 + c] = s
    return rows[None] if layout == "v5" else rows.T[None].copy()


def yolo_model(
    path: Path,
    raw: np.ndarray,
    names: Mapping[int, str] | str | None,
    input_hw: tuple[int | str, int | str] = (320, 320),
    extra_meta: Mapping[str, str] | None = None,
    output_shape: Sequence[int | str] | None = None,
) -> Path:
    """Save a model returning ``raw`` (a (1, a, b) array); ``names`` as Ultralytics writes it
    (a dict is written as its Python repr; None leaves it out). A str in ``input_hw`` makes
    that dimension dynamic."""
    h, w = input_hw
    nodes = [
        helper.make_node(
            "Constant",
            [],
            ["rows"],
            value=helper.make_tensor("r", TensorProto.FLOAT, raw.shape, raw.ravel()),
        ),
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node(
            "Constant", [], ["zero"], value=helper.make_tensor("z", TensorProto.FLOAT, [], [0.0])
        ),
        helper.make_node("Mul", ["m", "zero"], ["m0"]),
        helper.make_node("Add", ["rows", "m0"], ["output0"]),
    ]
    graph = helper.make_graph(
        nodes,
        "yolo",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])],
        [
            helper.make_tensor_value_info(
                "output0", TensorProto.FLOAT, list(output_shape or raw.shape)
            )
        ],
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    meta = {"stride": "32", "task": "detect", "author": "Ultralytics"}
    if names is not None:
        meta["names"] = names if isinstance(names, str) else repr(dict(names))
    meta.update(extra_meta or {})
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(path))
    return path


def edgedrive_model(path: Path, size: tuple[int, int] = (300, 150)) -> Path:
    """An edgedrive-format sign detector (its metadata and three outputs) that finds nothing."""
    import json

    from edgedrive.signs import SIGN_CLASSES

    w, h = size
    nodes = [
        helper.make_node("Constant", [], [name], value=helper.make_tensor(name[0], kind, shape, []))
        for name, kind, shape in (
            ("boxes", TensorProto.FLOAT, [0, 4]),
            ("scores", TensorProto.FLOAT, [0]),
            ("labels", TensorProto.INT64, [0]),
        )
    ]
    graph = helper.make_graph(
        nodes,
        "edgedrive",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 3, h, w])],
        [
            helper.make_tensor_value_info("boxes", TensorProto.FLOAT, [None, 4]),
            helper.make_tensor_value_info("scores", TensorProto.FLOAT, [None]),
            helper.make_tensor_value_info("labels", TensorProto.INT64, [None]),
        ],
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    meta = {
        "classes": json.dumps(list(SIGN_CLASSES)),
        "image_size": json.dumps([w, h]),
        "label_offset": "1",
    }
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(path))
    return path
