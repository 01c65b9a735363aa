"""Guide-line perception: where the line crosses the crop's middle row, in frame pixels.

Per frame the caller passes ``detect(bgr)``: one camera frame, HxWx3 BGR uint8 (960x544, or the
960x224 crop) and gets a :class:`LineEstimate` (the line point in frame px, its confidence, a lost
flag). Two detectors share this :class:`LineDetector` protocol, so the simulator loop and the ROS
nodes can use either:

* :class:`OnnxLineDetector` runs a network exported from ``edgedrive.learn`` (the
  original line follower's ResNet18 with ``fc -> 2``, or a faster model) with ONNX Runtime.
* :class:`ThresholdLineDetector` is the classical baseline a user writes without a CNN: a fixed
  grey-level threshold, the chosen contour's position on the middle row. :func:`tune_threshold`
  picks its threshold once, on nominal frames, the way a user would.

Image coordinates: x is the column (right), y the row (down), in pixels of the 960x544 camera
frame (``contract.FRAME_WIDTH`` x ``contract.FRAME_HEIGHT``). A lost estimate carries NaN
coordinates so that code ignoring ``lost`` still cannot steer on a garbage point.

This module is robot-side: it must not import torch.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import cv2
import numpy as np

from edgedrive import contract
from edgedrive.errors import UserError
from edgedrive.perception import preprocess as pp
from edgedrive.perception.onnx import LINE_METADATA_KEY, open_session
from edgedrive.perception.selfcheck import OnFail, check_session
from edgedrive.types import Image

#: ONNX metadata_props key under which the exporter stores the InputSpec name.
INPUT_SPEC_METADATA_KEY = LINE_METADATA_KEY

FrameData = np.ndarray | bytes | bytearray | memoryview | Image

_NAN = float("nan")


@dataclass(frozen=True, slots=True)
class LineEstimate:
    """One line observation.

    x_px, y_px: the line point in full-frame pixels (960x544 frame; x right, y down); NaN when
    ``lost``. confidence in [0, 1] (0 when lost). latency_s: wall time of ``detect`` in s
    (decode, preprocessing, inference, post-processing). xn, yn: the detector's raw normalized
    output (the contract's label convention, ``contract.crop_to_norm``), kept even when lost so a
    log shows what the network said; NaN where there was none.
    """

    x_px: float
    y_px: float
    confidence: float
    lost: bool
    latency_s: float = 0.0
    xn: float = _NAN
    yn: float = _NAN

    @classmethod
    def lost_estimate(
        cls, latency_s: float = 0.0, xn: float = _NAN, yn: float = _NAN
    ) -> LineEstimate:
        """A lost estimate: NaN point, confidence 0."""
        return cls(_NAN, _NAN, 0.0, True, latency_s, float(xn), float(yn))


@runtime_checkable
class LineDetector(Protocol):
    """Anything that turns a camera frame into a :class:`LineEstimate`."""

    def detect(self, data: FrameData, encoding: str = "bgr8") -> LineEstimate:
        """data: a 960x544 (or already cropped 960x224) frame in ``encoding``, or an Image."""
        ...


def _unwrap(data: FrameData, encoding: str) -> tuple[np.ndarray, str]:
    # An Image carries its own encoding; it wins over the default argument.
    if isinstance(data, Image):
        return data.data, data.encoding
    if isinstance(data, bytes | bytearray | memoryview):
        # Encoded bytes (jpeg) as they come from a CompressedImage message.
        return np.frombuffer(data, dtype=np.uint8), encoding
    return data, encoding


def _sigmoid(z: float) -> float:
    if z >= 0:
        return 1.0 / (1.0 + math.exp(-z))
    ez = math.exp(z)
    return ez / (1.0 + ez)


# --------------------------------------------------------------------------------------------
# ONNX Runtime detector
# --------------------------------------------------------------------------------------------


class OnnxLineDetector:
    """Line point from an ONNX model with the contract's interface (input ``input``, output
    ``output``).

    The model takes a (1, 3, H, W) float32 NCHW tensor (RGB, normalized by the InputSpec) and
    outputs (1, 2) normalized (xn, yn), or (1, 3) where the third value is a visibility logit.

    Confidence rule. The ResNet18 line model outputs only (x, y), so confidence is derived from how far
    the output sits from where labels can lie. Labels are inside the crop, so |xn| <= 1, and on
    its middle row, so yn ~ 0:

    * ``c_x = clip(1 - max(0, |xn| - 1) / x_margin, 0, 1)``: 1 inside the crop, falling to 0 at
      ``x_margin`` (normalized units; 0.25 = 120 px) outside it;
    * ``c_y = clip(1 - |yn| / y_tolerance, 0, 1)``: 1 on the middle row, 0 at ``y_tolerance``
      (1.0 = the crop's top/bottom edge, 112 crop rows away);
    * with a third output, ``c_v = sigmoid(logit)``; otherwise 1;
    * ``confidence = c_x * c_y * c_v``.

    The estimate is lost (NaN point, confidence 0) when any output is NaN/inf, when the point
    lies more than ``x_margin`` outside the crop horizontally or beyond ``y_tolerance``
    vertically, or when the confidence is at or below ``min_confidence``.
    """

    def __init__(
        self,
        model_path: str | Path,
        threads: int = 1,
        providers: Sequence[str] | None = None,
        *,
        spec: pp.InputSpec | None = None,
        x_margin: float = 0.25,
        y_tolerance: float = 1.0,
        min_confidence: float = 0.0,
        selfcheck: OnFail = "raise",
    ) -> None:
        """threads: ONNX Runtime intra-op threads. spec: an InputSpec overriding the model's.

        selfcheck: what to do when the model's stored reference frames (``perception.selfcheck``)
        come out differently on this CPU: "raise" (:class:`SelfCheckError`), "warn" or "off".
        ``self.selfcheck`` holds the result (None for a model without references).
        """
        if threads < 1:
            raise UserError(f"threads: expected >= 1, got {threads}")
        if x_margin <= 0 or y_tolerance <= 0:
            raise ValueError("x_margin and y_tolerance must be > 0 (normalized units)")
        if not 0.0 <= min_confidence < 1.0:
            raise ValueError(f"min_confidence: expected in [0, 1), got {min_confidence}")
        path = Path(model_path)
        self.model_path = path
        self.x_margin = float(x_margin)
        self.y_tolerance = float(y_tolerance)
        self.min_confidence = float(min_confidence)

        self.session = open_session(path, threads=threads, providers=providers, expect="line")

        inputs = {i.name: i for i in self.session.get_inputs()}
        outputs = {o.name: o for o in self.session.get_outputs()}
        if contract.ONNX_INPUT_NAME not in inputs:
            raise UserError(
                f"{path}: input {contract.ONNX_INPUT_NAME!r} not found (model inputs: "
                f"{sorted(inputs)})"
            )
        if contract.ONNX_OUTPUT_NAME not in outputs:
            raise UserError(
                f"{path}: output {contract.ONNX_OUTPUT_NAME!r} not found (model outputs: "
                f"{sorted(outputs)})"
            )
        inp = inputs[contract.ONNX_INPUT_NAME]
        if inp.type != "tensor(float)":
            raise UserError(f"{path}: input {inp.name!r} has type {inp.type}, expected float32")
        shape = list(inp.shape)
        if len(shape) != 4 or shape[1] not in (3, "3"):
            raise UserError(f"{path}: input shape {shape}, expected (1, 3, H, W)")
        out_shape = list(outputs[contract.ONNX_OUTPUT_NAME].shape)
        if out_shape and isinstance(out_shape[-1], int) and out_shape[-1] not in (2, 3):
            raise UserError(
                f"{path}: output shape {out_shape}, expected (1, 2) (xn, yn) or (1, 3) with a "
                "visibility logit"
            )
        self.spec = spec if spec is not None else self._resolve_spec(shape)
        graph_hw = tuple(shape[2:])
        if all(isinstance(d, int) for d in graph_hw) and graph_hw != (
            self.spec.height,
            self.spec.width,
        ):
            raise UserError(
                f"{path}: input spec {self.spec.width}x{self.spec.height} does not match the "
                f"graph's input {graph_hw[1]}x{graph_hw[0]} (W x H)"
            )
        self.metadata_spec_name = self._metadata_spec_name()
        self.selfcheck = check_session(self.session, str(path), selfcheck)
        self._input_name = contract.ONNX_INPUT_NAME
        self._output_names = [contract.ONNX_OUTPUT_NAME]

    def _metadata_spec_name(self) -> str | None:
        meta = self.session.get_modelmeta().custom_metadata_map
        return meta.get(INPUT_SPEC_METADATA_KEY)

    def _resolve_spec(self, shape: list[Any]) -> pp.InputSpec:
        # Order: a named spec (edgedrive.input_spec), then the full spec written by
        # InputSpec.to_metadata, then the graph's static input size with ImageNet mean/std.
        meta = self.session.get_modelmeta().custom_metadata_map
        name = meta.get(INPUT_SPEC_METADATA_KEY)
        if name is not None:
            try:
                return pp.get_spec(name)
            except ValueError as err:
                raise UserError(
                    f"{self.model_path}: metadata {INPUT_SPEC_METADATA_KEY}={name!r}: {err}"
                ) from None
        if any(k.startswith("edgedrive.input_") for k in meta):
            try:
                return pp.InputSpec.from_metadata(meta)
            except ValueError as err:
                raise UserError(f"{self.model_path}: {err}") from None
        h, w = shape[2], shape[3]
        if not (isinstance(h, int) and isinstance(w, int)):
            raise UserError(
                f"{self.model_path}: the input size is dynamic ({shape}) and the model has no "
                f"{INPUT_SPEC_METADATA_KEY!r} metadata; pass spec= explicitly"
            )
        # The contract's normalization: ImageNet mean/std; only the size comes from the graph.
        return pp.InputSpec(
            width=w, height=h, mean=contract.IMAGENET_MEAN, std=contract.IMAGENET_STD
        )

    def infer(self, tensor: np.ndarray) -> np.ndarray:
        """Run the network on a preprocessed (1, 3, H, W) float32 tensor; flat float64 output."""
        out = self.session.run(self._output_names, {self._input_name: tensor})[0]
        return np.asarray(out, dtype=np.float64).reshape(-1)

    def estimate_from_output(self, out: np.ndarray, latency_s: float = 0.0) -> LineEstimate:
        """Apply the confidence rule (class docstring) to a raw network output."""
        if out.size not in (2, 3):
            raise UserError(
                f"{self.model_path}: output has {out.size} values, expected 2 (xn, yn) or 3"
            )
        xn, yn = float(out[0]), float(out[1])
        if not np.all(np.isfinite(out)):
            return LineEstimate.lost_estimate(latency_s, xn, yn)
        c_x = 1.0 - max(0.0, abs(xn) - 1.0) / self.x_margin
        c_y = 1.0 - abs(yn) / self.y_tolerance
        c_v = _sigmoid(float(out[2])) if out.size == 3 else 1.0
        if c_x <= 0.0 or c_y <= 0.0:
            return LineEstimate.lost_estimate(latency_s, xn, yn)
        conf = min(1.0, c_x) * min(1.0, c_y) * c_v
        if conf <= self.min_confidence:
            return LineEstimate.lost_estimate(latency_s, xn, yn)
        x_px, y_px = contract.norm_to_frame(xn, yn)
        return LineEstimate(x_px, y_px, conf, False, latency_s, xn, yn)

    def detect(self, data: FrameData, encoding: str = "bgr8") -> LineEstimate:
        """Estimate the line point in one 960x544 (or 960x224 cropped) frame."""
        t0 = time.perf_counter()
        raw, enc = _unwrap(data, encoding)
        tensor = pp.preprocess(raw, enc, self.spec)
        out = self.infer(tensor)
        est = self.estimate_from_output(out)
        # Latency covers the whole detect call, so the estimate is rebuilt with it.
        latency = time.perf_counter() - t0
        return LineEstimate(est.x_px, est.y_px, est.confidence, est.lost, latency, est.xn, est.yn)


# --------------------------------------------------------------------------------------------
# Classical baseline
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Blob:
    area: float
    cx: float
    cy: float
    contour: np.ndarray


class ThresholdLineDetector:
    """The classical baseline: grey-level threshold, one contour, its point on the middle row.

    Steps, in the 960x224 crop: grayscale; optional Gaussian blur (``blur_ksize`` px, odd, 0 =
    off); fixed binary threshold (pixels ``<= threshold`` are line for a dark line on a light
    floor, ``> threshold`` for a light line); external contours; contours smaller than
    ``min_area_px`` (crop px²) are ignored; of the rest, the largest (``select="largest"``) or
    the one whose centroid row is nearest the middle row (``select="nearest_middle"``) is the
    line. The reported x is the mean column of that contour's pixels within ``band_px`` rows of
    the middle row (where labels lie); the centroid when the contour does not reach the band.

    Lost when no contour reaches ``min_area_px``, or when the chosen one covers more than
    ``max_area_frac`` of the crop (the threshold has swallowed the floor, e.g. in dim light).
    Confidence: the chosen contour's share of the total foreground area, so competing blobs
    (shadows, glare, clutter) lower it.
    """

    def __init__(
        self,
        threshold: float = 100,
        min_area_px: float = 300,
        *,
        dark_line: bool = True,
        select: Literal["largest", "nearest_middle"] = "largest",
        blur_ksize: int = 5,
        band_px: int = 8,
        max_area_frac: float = 0.5,
    ) -> None:
        if not 0 <= threshold <= 255:
            raise UserError(f"threshold: expected a grey level in [0, 255], got {threshold}")
        if min_area_px < 1:
            raise ValueError(f"min_area_px: expected >= 1 px², got {min_area_px}")
        if select not in ("largest", "nearest_middle"):
            raise ValueError(f"select: expected 'largest' or 'nearest_middle', got {select!r}")
        if blur_ksize < 0 or (blur_ksize > 0 and blur_ksize % 2 == 0):
            raise ValueError(f"blur_ksize: expected 0 or an odd size in px, got {blur_ksize}")
        if band_px < 0:
            raise ValueError(f"band_px: expected >= 0, got {band_px}")
        if not 0 < max_area_frac <= 1:
            raise ValueError(f"max_area_frac: expected in (0, 1], got {max_area_frac}")
        self.threshold = float(threshold)
        self.min_area_px = float(min_area_px)
        self.dark_line = dark_line
        self.select = select
        self.blur_ksize = int(blur_ksize)
        self.band_px = int(band_px)
        self.max_area_frac = float(max_area_frac)

    # The grey crop is split out so tune_threshold converts each frame once and sweeps cheaply.
    @staticmethod
    def gray_crop(data: FrameData, encoding: str = "bgr8") -> np.ndarray:
        """A frame to its 960x224 grayscale crop (uint8)."""
        raw, enc = _unwrap(data, encoding)
        bgr = pp.crop(pp.to_bgr(raw, enc))
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)

    def _mask(self, gray: np.ndarray) -> np.ndarray:
        if self.blur_ksize > 0:
            gray = cv2.GaussianBlur(gray, (self.blur_ksize, self.blur_ksize), 0)
        mode = cv2.THRESH_BINARY_INV if self.dark_line else cv2.THRESH_BINARY
        # THRESH_BINARY keeps src > thresh, so the inverse keeps src <= thresh.
        _, mask = cv2.threshold(gray, self.threshold, 255, mode)
        return mask

    def detect_gray(self, gray: np.ndarray, latency_start: float | None = None) -> LineEstimate:
        """Detect in a 960x224 grayscale crop (uint8)."""
        t0 = time.perf_counter() if latency_start is None else latency_start
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ValueError(f"gray crop: expected HxW uint8, got {gray.shape} {gray.dtype}")
        mask = self._mask(gray)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        blobs: list[_Blob] = []
        total = 0.0
        for c in contours:
            m = cv2.moments(c)
            area = float(m["m00"])
            total += area
            if area >= self.min_area_px:
                blobs.append(_Blob(area, m["m10"] / area, m["m01"] / area, c))
        if not blobs:
            return LineEstimate.lost_estimate(time.perf_counter() - t0)
        mid = contract.CROP_MID_ROW
        if self.select == "largest":
            best = max(blobs, key=lambda b: b.area)
        else:
            best = min(blobs, key=lambda b: (abs(b.cy - mid), -b.area))
        if best.area > self.max_area_frac * gray.shape[0] * gray.shape[1]:
            return LineEstimate.lost_estimate(time.perf_counter() - t0)
        x_crop, y_crop = self._middle_row_point(mask, best, mid)
        x_px, y_px = contract.crop_to_frame(x_crop, y_crop)
        xn, yn = contract.crop_to_norm(x_crop, y_crop)
        conf = float(min(1.0, best.area / total)) if total > 0 else 0.0
        return LineEstimate(x_px, y_px, conf, False, time.perf_counter() - t0, xn, yn)

    def _middle_row_point(self, mask: np.ndarray, blob: _Blob, mid: int) -> tuple[float, float]:
        if self.band_px == 0:
            return blob.cx, blob.cy
        lo, hi = max(0, mid - self.band_px), min(mask.shape[0], mid + self.band_px + 1)
        x, y, w, h = cv2.boundingRect(blob.contour)
        lo, hi = max(lo, y), min(hi, y + h)
        if lo >= hi:
            return blob.cx, blob.cy
        # Only this contour's pixels: fill it into a local mask, then AND with the threshold.
        local = np.zeros((h, w), np.uint8)
        cv2.drawContours(local, [blob.contour], -1, 255, thickness=cv2.FILLED, offset=(-x, -y))
        band = local[lo - y : hi - y] & mask[lo:hi, x : x + w]
        cols = np.nonzero(band)[1]
        if cols.size == 0:
            return blob.cx, blob.cy
        return float(cols.mean()) + x, float(mid)

    def detect(self, data: FrameData, encoding: str = "bgr8") -> LineEstimate:
        """Estimate the line point in one 960x544 (or 960x224 cropped) frame."""
        t0 = time.perf_counter()
        return self.detect_gray(self.gray_crop(data, encoding), latency_start=t0)


def tune_threshold(
    frames: Sequence[FrameData],
    labels: Sequence[float | Sequence[float]] | None = None,
    *,
    encoding: str = "bgr8",
    candidates: Sequence[float] | None = None,
    tie_tolerance_px: float = 1.0,
    **detector_kwargs: Any,
) -> float:
    """Pick the baseline's threshold once, on nominal-light frames, as a user would.

    Without labels: Otsu's split of each frame's grayscale crop, moved to the midpoint of the
    two classes' mean grey levels, then the median over frames (one fixed value, robust to an
    odd frame). With labels (the line's x in frame or
    crop pixels per frame — the two coincide — or (x, y) pairs, only x is used): a sweep over
    ``candidates`` (default 5..250 step 5) scoring each threshold by the mean |x error| in px,
    where a lost frame scores half the frame width (a miss is as bad as a guess at random);
    the result is the median of all candidates within ``tie_tolerance_px`` of the best score,
    which keeps the widest margin from both failure edges. ``detector_kwargs`` go to
    :class:`ThresholdLineDetector` (e.g. ``dark_line=False``).
    """
    if len(frames) == 0:
        raise ValueError("tune_threshold: no frames given")
    grays = [ThresholdLineDetector.gray_crop(f, encoding) for f in frames]
    if labels is None:
        dark = detector_kwargs.get("dark_line", True)
        mode = (cv2.THRESH_BINARY_INV if dark else cv2.THRESH_BINARY) | cv2.THRESH_OTSU
        values = []
        for g in grays:
            t, _ = cv2.threshold(g, 0, 255, mode)
            # Otsu's criterion is flat across an empty histogram gap and OpenCV returns the
            # gap's lower edge, leaving no margin; the midpoint of the two class means (one
            # Ridler-Calvard step) sits in the middle of the gap.
            lo, hi = g[g <= t], g[g > t]
            values.append((float(lo.mean()) + float(hi.mean())) / 2 if lo.size and hi.size else t)
        return float(np.median(values))
    if len(labels) != len(frames):
        raise ValueError(f"tune_threshold: {len(frames)} frames but {len(labels)} labels")
    xs = []
    for i, lab in enumerate(labels):
        x = float(lab if isinstance(lab, int | float) else lab[0])
        if not math.isfinite(x):
            raise ValueError(f"tune_threshold: label [{i}] is not finite: {lab!r}")
        xs.append(x)
    cands = list(candidates) if candidates is not None else list(range(5, 255, 5))
    if not cands:
        raise ValueError("tune_threshold: no candidate thresholds")
    miss_px = contract.FRAME_WIDTH / 2.0
    scores = []
    for thr in cands:
        det = ThresholdLineDetector(threshold=thr, **detector_kwargs)
        errs = []
        for g, x in zip(grays, xs, strict=True):
            est = det.detect_gray(g)
            errs.append(miss_px if est.lost else abs(est.x_px - x))
        scores.append(float(np.mean(errs)))
    best = min(scores)
    good = [c for c, s in zip(cands, scores, strict=True) if s <= best + tie_tolerance_px]
    # median_low keeps the result one of the candidates actually evaluated.
    good.sort()
    return float(good[(len(good) - 1) // 2])
