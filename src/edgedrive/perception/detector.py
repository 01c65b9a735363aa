"""Robot-side road-sign detector: ONNX Runtime, numpy and OpenCV only (no torch).

The model (``edgedrive.learn.signs.onnx_export``) takes one RGB float32 image in
[0, 1], NCHW, at the size stored in its metadata (300x150 px for the turtlebot4_yolo camera), and does resizing,
normalization, box decoding and per-class NMS in the graph.

Per frame the caller passes ``detect(bgr)``: one camera frame, HxWx3 BGR uint8, any size; it
gets a list of :class:`~edgedrive.types.Detection` (xyxy boxes in that frame's px, x right,
y down; class index into :data:`~edgedrive.signs.SIGN_CLASSES`; confidence in [0, 1]), most
confident first. Here we:

1. convert BGR to RGB and resize to the model's size when the frame differs (boxes are scaled
   back, so they are always in the caller's image pixels, x right, y down);
2. keep detections with confidence >= ``conf`` (default
   :data:`~edgedrive.signs.CONTROLLER_CONFIDENCE`) and, if asked, at least ``min_height_px``
   tall in the model's image (e.g. :data:`~edgedrive.signs.MIN_SIGN_HEIGHT_PX`, the datasets'
   label rule); the rest is counted in ``dropped_small``. Off by default: at 16 px it also
   drops boxes drawn a little short around 16-17 px signs (docs/detector.md);
3. run a class-agnostic NMS in numpy (IoU >= ``agnostic_iou``): the graph's NMS is per class,
   and one sign must not come out as both ``left_Uturn`` and ``right_Uturn``; the most
   confident class wins.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from edgedrive.errors import UserError
from edgedrive.perception.onnx import open_session
from edgedrive.perception.selfcheck import OnFail, check_session
from edgedrive.signs import CONTROLLER_CONFIDENCE
from edgedrive.types import Detection


def nms_numpy(boxes: np.ndarray, scores: np.ndarray, iou_thr: float) -> np.ndarray:
    """Indices of the boxes kept by greedy NMS, highest score first. Boxes xyxy (N, 4)."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    areas = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(
        boxes[:, 3] - boxes[:, 1], 0, None
    )
    while order.size:
        i = int(order[0])
        keep.append(i)
        rest = order[1:]
        xx1 = np.maximum(boxes[i, 0], boxes[rest, 0])
        yy1 = np.maximum(boxes[i, 1], boxes[rest, 1])
        xx2 = np.minimum(boxes[i, 2], boxes[rest, 2])
        yy2 = np.minimum(boxes[i, 3], boxes[rest, 3])
        inter = np.clip(xx2 - xx1, 0, None) * np.clip(yy2 - yy1, 0, None)
        union = areas[i] + areas[rest] - inter
        iou = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
        order = rest[iou < iou_thr]
    return np.array(keep, dtype=np.int64)


class OnnxSignDetector:
    """Detect road signs in BGR frames with an exported ONNX model.

    ``threads`` sets ONNX Runtime's intra-op threads (1 = one core); ``conf`` is the operating
    confidence; ``agnostic_iou`` the class-agnostic NMS IoU (None disables it);
    ``min_height_px`` the smallest box reported, in the model's image px (0 reports all).
    ``selfcheck``: what to do when the model's stored reference frames
    (``perception.selfcheck``) come out differently on this CPU: "raise", "warn" or "off";
    ``self.selfcheck`` holds the result (None for a model without references).
    """

    def __init__(
        self,
        model_path: str | Path,
        threads: int = 1,
        conf: float = CONTROLLER_CONFIDENCE,
        agnostic_iou: float | None = 0.7,
        min_height_px: float = 0.0,
        selfcheck: OnFail = "raise",
    ):
        p = Path(model_path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: ONNX model not found")
        if not 0.0 <= conf <= 1.0:
            raise ValueError(f"conf must be in [0, 1], got {conf}")
        if not min_height_px >= 0.0:
            raise ValueError(f"min_height_px must be >= 0, got {min_height_px}")
        self.session = open_session(p, threads=threads, expect="signs")
        meta = self.session.get_modelmeta().custom_metadata_map
        try:
            self.classes: list[str] = json.loads(meta["classes"])
            w, h = json.loads(meta["image_size"])
            self.label_offset = int(meta["label_offset"])
        except KeyError as e:
            raise UserError(
                f"{p}: metadata {e} missing (not an edgedrive sign detector?)"
            ) from None
        self.width, self.height = int(w), int(h)
        self.input_name = self.session.get_inputs()[0].name
        self.conf = conf
        self.agnostic_iou = agnostic_iou
        # Detections with a label outside the class list, counted, not silently lost: FCOS keeps
        # a logit for network label 0 (background), which an undertrained model can emit.
        self.dropped_bad_label = 0
        self.min_height_px = float(min_height_px)
        self.dropped_small = 0  # confident detections under min_height_px
        self.selfcheck = check_session(self.session, str(p), selfcheck)

    def preprocess(self, bgr: np.ndarray) -> tuple[np.ndarray, float, float]:
        """BGR uint8 HxWx3 -> (1, 3, h, w) RGB float32 in [0, 1], and the x, y scale back."""
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ValueError(f"detect: expected HxWx3 uint8 BGR, got {bgr.shape} {bgr.dtype}")
        h0, w0 = bgr.shape[:2]
        if (w0, h0) != (self.width, self.height):
            bgr = cv2.resize(bgr, (self.width, self.height), interpolation=cv2.INTER_AREA)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        x = (rgb.astype(np.float32) * (1.0 / 255.0)).transpose(2, 0, 1)[None]
        return np.ascontiguousarray(x), w0 / self.width, h0 / self.height

    def detect(self, bgr: np.ndarray) -> list[Detection]:
        """Detections in ``bgr``'s pixels, most confident first."""
        x, sx, sy = self.preprocess(bgr)
        boxes, scores, labels = self.session.run(None, {self.input_name: x})
        keep = scores >= self.conf
        small = keep & (boxes[:, 3] - boxes[:, 1] < self.min_height_px)
        self.dropped_small += int(small.sum())
        keep &= ~small
        boxes, scores, labels = boxes[keep], scores[keep], labels[keep].astype(np.int64)
        if self.agnostic_iou is not None and len(boxes) > 1:
            k = nms_numpy(boxes, scores, self.agnostic_iou)
            boxes, scores, labels = boxes[k], scores[k], labels[k]
        order = np.argsort(-scores, kind="stable")
        out: list[Detection] = []
        for i in order:
            cid = int(labels[i]) - self.label_offset
            if not 0 <= cid < len(self.classes):
                self.dropped_bad_label += 1
                continue
            b = boxes[i]
            out.append(
                Detection(
                    class_id=cid,
                    confidence=float(scores[i]),
                    x1=float(b[0] * sx),
                    y1=float(b[1] * sy),
                    x2=float(b[2] * sx),
                    y2=float(b[3] * sy),
                    label=self.classes[cid],
                )
            )
        return out
