"""Export a sign-detector checkpoint to ONNX, decoding and NMS in the graph.

The graph takes ``input`` float32 (1, 3, 150, 300) RGB in [0, 1] and returns ``boxes``
(N, 4) xyxy in input px, ``scores`` (N,) and ``labels`` (N,) int64 (class_id + 1); resizing,
normalization, box decoding and per-class NMS are in the graph. The metadata (classes, image
size, label offset, arch) is in the model's ``metadata_props``.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Final

import torch
from torch import nn

from edgedrive.learn.signs.classifier import TwoStageSignDetector
from edgedrive.learn.signs.model import (
    CHECKPOINT_FORMAT,
    box_stage,
    load_detector_checkpoint,
)

DEFAULT_OPSET: Final = 17
ONNX_INPUT: Final = "input"
ONNX_OUTPUTS: Final = ("boxes", "scores", "labels")


class _OnnxWrapper(nn.Module):
    """A single NCHW tensor in, flat (boxes, scores, labels) out: what ONNX Runtime sees."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        d = self.model([x[0]])[0]
        return d["boxes"], d["scores"], d["labels"]


def export_detector_onnx(
    checkpoint: str | Path,
    onnx_path: str | Path,
    opset: int = DEFAULT_OPSET,
    score_thresh: float | None = None,
    nms_iou: float | None = None,
    max_detections: int | None = None,
    topk_candidates: int | None = None,
) -> Path:
    """Export a checkpoint to ONNX (TorchScript exporter) with decoding and NMS in the graph.

    ``score_thresh`` (the box stage's in-graph floor; the runtime applies its own, higher,
    confidence), ``nms_iou`` (per-class NMS IoU), ``max_detections`` (for ``fcos_cls`` also the
    number of boxes classified) and ``topk_candidates`` (per FPN level) override the model's
    in-graph limits when given. Metadata (classes, sizes, label offset) is
    stored in the model's ``metadata_props``.
    """
    import onnx

    model, meta = load_detector_checkpoint(checkpoint)
    boxer = box_stage(model)
    if score_thresh is not None:
        boxer.score_thresh = score_thresh
    if nms_iou is not None:
        boxer.nms_thresh = nms_iou
    if max_detections is not None:
        boxer.detections_per_img = max_detections
        if isinstance(model, TwoStageSignDetector):
            model.max_crops = max_detections
    if topk_candidates is not None:
        boxer.topk_candidates = topk_candidates
    w, h = meta["image_size"]
    dummy = torch.rand(1, 3, h, w)
    out = Path(onnx_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    # The tracer warns about every Python int in torchvision's postprocessing; the shapes
    # are fixed by the metadata's image size, so those constants are the intended ones.
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(
            _OnnxWrapper(model).eval(),
            (dummy,),
            str(out),
            input_names=[ONNX_INPUT],
            output_names=list(ONNX_OUTPUTS),
            opset_version=opset,
            dynamo=False,
            dynamic_axes={k: {0: "n"} for k in ONNX_OUTPUTS},
        )
    m = onnx.load(str(out))
    for k, v in {
        "edgedrive_format": CHECKPOINT_FORMAT,
        "classes": json.dumps(meta["classes"]),
        "image_size": json.dumps(meta["image_size"]),
        "label_offset": str(meta["label_offset"]),
        "arch": meta["arch"],
    }.items():
        entry = m.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(m)
    onnx.save(m, str(out))
    return out
