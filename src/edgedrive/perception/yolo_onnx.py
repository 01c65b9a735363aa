"""Sign detection with an ONNX file exported by Ultralytics (YOLOv5, YOLOv8 and later).

A caller passes one BGR uint8 HxWx3 frame to :meth:`UltralyticsSignDetector.detect` and gets
the detections back in that frame's pixels (xyxy, x right, y down), most confident first, with
class ids of the project's ten classes (:data:`edgedrive.signs.SIGN_CLASSES`).

What the file must hold:

* one image input, NCHW float32, RGB in [0, 1]; a fixed H x W, or a dynamic one (then the
  metadata's ``imgsz`` is the size and the padding is cut to a multiple of ``stride``);
* a detection output in one of two layouts: YOLOv5's ``[1, N, 5 + classes]`` (cx, cy, w, h,
  objectness, class scores) or v8's ``[1, 4 + classes, N]`` (cx, cy, w, h, class scores), boxes
  in the network input's pixels;
* metadata ``names``, which Ultralytics writes as a Python dict literal ``{0: 'stop', ...}``
  (read with :func:`ast.literal_eval`, never evaluated as code). Names are matched onto the
  project's classes ignoring case, with ``-`` and spaces read as ``_``; a model class whose
  name matches none is listed in :attr:`UltralyticsSignDetector.unknown_classes` and its
  detections are counted in ``dropped_unknown_class``.

Preprocessing is Ultralytics' letterbox: scale to fit keeping the aspect ratio, pad with gray
114 on both sides, RGB, /255. Postprocessing: confidence >= ``conf``, per-class NMS at ``iou``,
then a class-agnostic NMS at ``agnostic_iou`` as in :mod:`edgedrive.perception.detector` (one
sign must not come out as two classes).

:func:`open_sign_detector` opens either this format or edgedrive's own
(:class:`~edgedrive.perception.detector.OnnxSignDetector`), chosen from the file.

Robot-side: numpy, OpenCV and ONNX Runtime only.
"""

from __future__ import annotations

import ast
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from edgedrive.errors import UserError
from edgedrive.perception.detector import OnnxSignDetector, nms_numpy
from edgedrive.perception.onnx import SIGNS_METADATA_KEYS, open_session
from edgedrive.signs import CONTROLLER_CONFIDENCE, SIGN_CLASSES, match_class_names
from edgedrive.types import Detection

Layout = Literal["v5", "v8"]
PAD_GRAY = 114
DEFAULT_IMGSZ = 640
DEFAULT_STRIDE = 32
#: metadata keys of edgedrive's own detector export (``OnnxSignDetector``).
EDGEDRIVE_KEYS = SIGNS_METADATA_KEYS


class ModelFormatError(UserError):
    """An ONNX file that is not a sign detector this project can run; the message names it."""


def parse_names(text: str, where: str) -> dict[int, str]:
    """Ultralytics' ``names`` metadata (``"{0: 'stop', 1: 'bump'}"``, or a JSON/Python list)
    as {class index: name}; a malformed value raises :class:`ModelFormatError` naming ``where``."""
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        raise ModelFormatError(
            f"{where}: metadata 'names' is not a dict or list literal: {text[:80]!r}"
        ) from None
    if isinstance(value, (list, tuple)):
        value = dict(enumerate(value))
    if not isinstance(value, dict) or not value:
        raise ModelFormatError(
            f"{where}: metadata 'names' is empty or not a mapping: {text[:80]!r}"
        )
    out: dict[int, str] = {}
    for k, v in value.items():
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or not isinstance(v, str):
            raise ModelFormatError(
                f"{where}: metadata 'names' must map class indices to names, got {k!r}: {v!r}"
            )
        out[k] = v
    if sorted(out) != list(range(len(out))):
        raise ModelFormatError(f"{where}: metadata 'names' indices are not 0..{len(out) - 1}")
    return out


def map_class_names(names: Mapping[int, str], where: str) -> tuple[np.ndarray, list[str]]:
    """Project class id per model class (-1: no match) and the names that matched none.

    Raises :class:`ModelFormatError` naming ``where`` when no name matches a project class.
    """
    ordered = [names[i] for i in range(len(names))]
    matched = match_class_names(ordered)
    table = np.array([-1 if j is None else j for j in matched.values()], dtype=np.int64)
    unknown = [ordered[i] for i, j in matched.items() if j is None]
    if not (table >= 0).any():
        raise ModelFormatError(
            f"{where}: none of the model's class names {[names[i] for i in range(len(names))]} "
            f"is one of the project's sign classes {list(SIGN_CLASSES)}"
        )
    return table, unknown


def _int_list(text: str | None, n: int) -> list[int] | None:
    """``imgsz`` / ``stride`` metadata (``"[640, 640]"``, ``"640"``, ``"32"``) as n ints."""
    if text is None:
        return None
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return None
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value] * n
    if (
        isinstance(value, (list, tuple))
        and len(value) == n
        and all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 8192 for v in value)
    ):
        return [int(v) for v in value]
    return None


def letterbox(
    bgr: np.ndarray, size_hw: tuple[int, int], stride: int | None = None
) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Resize ``bgr`` to fit ``size_hw`` keeping its aspect ratio, pad with gray 114.

    With ``stride`` the padding is only what makes each side a multiple of it (a dynamic-size
    model); without, the result is exactly ``size_hw``. Returns (image, scale, (pad_x, pad_y)):
    a point (x, y) of ``bgr`` is (x * scale + pad_x, y * scale + pad_y) in the result.
    """
    h0, w0 = bgr.shape[:2]
    th, tw = size_hw
    r = min(th / h0, tw / w0)
    nw, nh = int(round(w0 * r)), int(round(h0 * r))
    if stride:
        tw = int(np.ceil(nw / stride) * stride)
        th = int(np.ceil(nh / stride) * stride)
    dw, dh = (tw - nw) / 2, (th - nh) / 2
    img = bgr
    if (nw, nh) != (w0, h0):
        img = cv2.resize(bgr, (nw, nh), interpolation=cv2.INTER_LINEAR)
    top, left = int(round(dh - 0.1)), int(round(dw - 0.1))
    bottom, right = th - nh - top, tw - nw - left
    img = cv2.copyMakeBorder(
        img, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(PAD_GRAY,) * 3
    )
    return img, r, (float(left), float(top))


def detect_layout(shape: Sequence[Any], n_classes: int) -> Layout | None:
    """ "v5" for [1, N, 5 + n_classes], "v8" for [1, 4 + n_classes, N], None otherwise.

    Dimensions may be strings (dynamic); a v5 file is recognised by its last dimension, a v8
    one by its middle one.
    """
    if len(shape) != 3:
        return None
    mid, last = shape[1], shape[2]
    if last == 5 + n_classes and mid != 4 + n_classes:
        return "v5"
    if mid == 4 + n_classes and last != 5 + n_classes:
        return "v8"
    return None  # neither, or both (N == 5 + classes): refused rather than guessed


def _xywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    half = b[:, 2:4] / 2
    return np.concatenate([b[:, :2] - half, b[:, :2] + half], axis=1)


class UltralyticsSignDetector:
    """Detect road signs in BGR frames with an Ultralytics YOLO ONNX export (see the module).

    ``conf``: the operating confidence (class score, times objectness for v5); ``iou``: the
    per-class NMS IoU; ``agnostic_iou``: the class-agnostic one (None disables it); ``max_det``:
    at most this many detections per frame; ``threads``: ONNX Runtime intra-op threads.
    ``session`` reuses an already opened ``onnxruntime.InferenceSession`` of ``model_path``.
    """

    def __init__(
        self,
        model_path: str | Path,
        threads: int = 1,
        conf: float = CONTROLLER_CONFIDENCE,
        iou: float = 0.45,
        agnostic_iou: float | None = 0.7,
        max_det: int = 300,
        session: Any | None = None,
    ):
        p = Path(model_path)
        self.path = p
        if not 0.0 <= conf <= 1.0:
            raise ValueError(f"conf must be in [0, 1], got {conf}")
        if session is None:
            session = _open_session(p, threads)
        self.session = session
        meta = session.get_modelmeta().custom_metadata_map
        where = str(p)
        if "names" not in meta:
            raise ModelFormatError(f"{where}: no 'names' metadata (not an Ultralytics export?)")
        self.model_names = parse_names(meta["names"], where)
        self.class_map, self.unknown_classes = map_class_names(self.model_names, where)
        self.classes: list[str] = list(SIGN_CLASSES)
        inp = session.get_inputs()[0]
        self.input_name = inp.name
        ishape = list(inp.shape)
        if len(ishape) != 4 or ishape[1] not in (3, "3"):
            raise ModelFormatError(f"{where}: input {inp.name} {ishape} is not an NCHW RGB image")
        stride = _int_list(meta.get("stride"), 1)
        self.stride = stride[0] if stride else DEFAULT_STRIDE
        h, w = ishape[2], ishape[3]
        if isinstance(h, int) and isinstance(w, int) and h > 0 and w > 0:
            self.size_hw = (h, w)
            self.dynamic = False
        else:
            imgsz = _int_list(meta.get("imgsz"), 2) or [DEFAULT_IMGSZ, DEFAULT_IMGSZ]
            self.size_hw = (imgsz[0], imgsz[1])
            self.dynamic = True
        out = session.get_outputs()[0]
        self.output_name = out.name
        n_cls = len(self.model_names)
        layout = detect_layout(list(out.shape), n_cls)
        if layout is None:
            raise ModelFormatError(
                f"{where}: output {out.name} {list(out.shape)} fits neither YOLOv5's "
                f"[1, N, {5 + n_cls}] nor v8's [1, {4 + n_cls}, N] for {n_cls} classes"
            )
        self.layout: Layout = layout
        self.conf = conf
        self.iou = iou
        self.agnostic_iou = agnostic_iou
        self.max_det = max_det
        self.dropped_unknown_class = 0  # confident detections of a class not in the project

    def preprocess(self, bgr: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
        """BGR uint8 HxWx3 -> (1, 3, H, W) RGB float32 in [0, 1], the scale and the padding."""
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ValueError(f"detect: expected HxWx3 uint8 BGR, got {bgr.shape} {bgr.dtype}")
        img, r, pad = letterbox(bgr, self.size_hw, self.stride if self.dynamic else None)
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        x = (rgb.astype(np.float32) * (1.0 / 255.0)).transpose(2, 0, 1)[None]
        return np.ascontiguousarray(x), r, pad

    def _candidates(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(boxes xyxy in input px, scores, model class ids) above ``conf``."""
        a = np.asarray(raw, dtype=np.float32)
        if a.ndim == 3:
            a = a[0]
        if self.layout == "v8":
            a = a.T  # (N, 4 + classes)
            cls_scores = a[:, 4:]
        else:
            cls_scores = a[:, 5:] * a[:, 4:5]
        cid = np.argmax(cls_scores, axis=1)
        score = cls_scores[np.arange(len(a)), cid]
        keep = score >= self.conf
        return _xywh_to_xyxy(a[keep, :4]), score[keep], cid[keep]

    def detect(self, bgr: np.ndarray) -> list[Detection]:
        """Detections in ``bgr``'s pixels, most confident first."""
        x, r, (px, py) = self.preprocess(bgr)
        (raw,) = self.session.run([self.output_name], {self.input_name: x})
        boxes, scores, mids = self._candidates(raw)
        pids = self.class_map[mids]
        unknown = pids < 0
        self.dropped_unknown_class += int(unknown.sum())
        boxes, scores, pids = boxes[~unknown], scores[~unknown], pids[~unknown]
        if len(boxes) > 1:
            # Per-class NMS in one pass: boxes of different classes are moved apart.
            shift = (pids.astype(np.float32) * (4.0 * max(self.size_hw) + 1.0))[:, None]
            k = nms_numpy(boxes + shift, scores, self.iou)
            boxes, scores, pids = boxes[k], scores[k], pids[k]
        if self.agnostic_iou is not None and len(boxes) > 1:
            k = nms_numpy(boxes, scores, self.agnostic_iou)
            boxes, scores, pids = boxes[k], scores[k], pids[k]
        order = np.argsort(-scores, kind="stable")[: self.max_det]
        h0, w0 = bgr.shape[:2]
        out: list[Detection] = []
        for i in order:
            b = boxes[i]
            x1 = float(np.clip((b[0] - px) / r, 0, w0))
            y1 = float(np.clip((b[1] - py) / r, 0, h0))
            x2 = float(np.clip((b[2] - px) / r, 0, w0))
            y2 = float(np.clip((b[3] - py) / r, 0, h0))
            if x2 <= x1 or y2 <= y1:
                continue
            cid = int(pids[i])
            out.append(Detection(cid, float(scores[i]), x1, y1, x2, y2, SIGN_CLASSES[cid]))
        return out


def _open_session(p: Path, threads: int) -> Any:
    try:
        return open_session(p, threads=threads, expect="signs")
    except UserError as err:  # unloadable, or another kind of model: not a sign detector
        raise ModelFormatError(str(err)) from None


def model_format(session: Any) -> Literal["edgedrive", "ultralytics"] | None:
    """Which detector format an opened session holds, from its metadata (None: neither)."""
    meta = session.get_modelmeta().custom_metadata_map
    if all(k in meta for k in EDGEDRIVE_KEYS):
        return "edgedrive"
    if "names" in meta:
        return "ultralytics"
    return None


def _describe(session: Any) -> str:
    meta = session.get_modelmeta().custom_metadata_map
    ins = ", ".join(f"{i.name} {list(i.shape)}" for i in session.get_inputs())
    outs = ", ".join(f"{o.name} {list(o.shape)}" for o in session.get_outputs())
    keys = json.dumps(sorted(meta)) if meta else "none"
    return f"metadata keys {keys}; inputs {ins}; outputs {outs}"


def open_sign_detector(
    path: str | Path, conf: float = CONTROLLER_CONFIDENCE, threads: int = 1, **kw: Any
) -> OnnxSignDetector | UltralyticsSignDetector:
    """The sign detector of an ONNX file: edgedrive's own export (metadata ``classes``,
    ``image_size``, ``label_offset``) or an Ultralytics one (``names`` and a YOLO output).

    ``kw`` goes to the detector's constructor. A file that is neither raises
    :class:`ModelFormatError` naming it and what it holds.
    """
    p = Path(path)
    session = _open_session(p, threads)
    kind = model_format(session)
    if kind == "edgedrive":
        return OnnxSignDetector(p, threads=threads, conf=conf, **kw)
    if kind == "ultralytics":
        try:
            return UltralyticsSignDetector(p, threads=threads, conf=conf, session=session, **kw)
        except ModelFormatError as err:
            raise ModelFormatError(f"{err} ({_describe(session)})") from None
    raise ModelFormatError(
        f"{p}: not a sign detector: {_describe(session)}. Expected edgedrive's export "
        f"(`edgedrive export signs`: metadata {', '.join(EDGEDRIVE_KEYS)}) or an Ultralytics "
        "YOLO export (metadata names, an output [1, N, 5 + classes] or [1, 4 + classes, N])"
    )
