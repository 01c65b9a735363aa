"""INT8 (ONNX Runtime static QDQ) of an exported sign detector, through an accuracy gate.

The same rules as the line model's (:mod:`edgedrive.learn.quantize`): calibrate on train
images, gate on the val images, write a model that fails as ``<name>.rejected.onnx`` (never
under the deployable name) with its report beside it, and store the self-check's reference
frames only in a model that passes. Only the backbone's and FPN's convolutions are quantized
(7-bit weights, the same integer sums on every CPU kernel); the heads, box decoding, the crop
classifier and NMS stay float, and the quantizer's shape hints are dropped (they let ONNX
Runtime break the box reshapes of a frame without boxes). A model ONNX Runtime cannot run,
on the gate images or on a blank frame, is rejected.

The gate compares the INT8 model's detections with the FP32 model's on the val images, at the
controller's confidence: a detection of one must be matched by one of the same class with
IoU >= 0.5 in the other, for at least :data:`GATE_MIN_AGREEMENT` of them, and the matched
boxes' corners may move by mean <= 2 px and P95 <= 5 px (model image px).
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.errors import UserError
from edgedrive.learn.int8_rewrites import drop_value_info
from edgedrive.learn.quantize import GATE_MAX_MEAN_PX, GATE_MAX_P95_PX, rejected_path
from edgedrive.signs import CONTROLLER_CONFIDENCE

GATE_MIN_AGREEMENT = 0.95
GATE_CONF = CONTROLLER_CONFIDENCE
GATE_MATCH_IOU = 0.5
DEFAULT_CALIBRATION = 100


class DetectorGateError(UserError, RuntimeError):
    """The INT8 detector disagrees with FP32 too much; ``report`` has the figures and paths."""

    def __init__(self, message: str, report: DetectorInt8Report) -> None:
        super().__init__(message)
        self.report = report


@dataclass
class DetectorInt8Report:
    """Result of a detector quantization; drift in model image px."""

    passed: bool
    agreement: float
    fp32_detections: int
    int8_detections: int
    matched: int
    mean_px: float
    p95_px: float
    n_gate: int
    n_calibration: int
    path: str
    fp32_path: str
    min_agreement: float = GATE_MIN_AGREEMENT
    max_mean_px: float = GATE_MAX_MEAN_PX
    max_p95_px: float = GATE_MAX_P95_PX
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _inputs(det: Any, data_dir: str | Path, split: str, n: int | None) -> np.ndarray:
    """Up to ``n`` images of ``split`` as the runtime feeds them, (N, 1, 3, H, W)."""
    import cv2

    from edgedrive.data.dataset.boxes import read_boxes_dataset

    _, samples = read_boxes_dataset(data_dir)
    chosen = [s for s in samples if s.split == split]
    if not chosen:
        raise UserError(f"{data_dir}: no samples with split {split!r}")
    if n is not None and len(chosen) > n:
        idx = np.linspace(0, len(chosen) - 1, n).round().astype(int)
        chosen = [chosen[i] for i in idx]
    out = []
    for s in chosen:
        bgr = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"{s.image}: image missing or unreadable (sample {s.id})")
        out.append(det.preprocess(bgr)[0])
    return np.stack(out)


def _backbone_convs(onnx_path: Path) -> list[str]:
    """The convolutions of the box stage's backbone and FPN: the bulk of the compute. The
    heads and the crop classifier run on few or no values (an image without boxes gives the
    classifier an empty batch) and stay float."""
    import onnx

    graph = onnx.load(str(onnx_path)).graph
    return [n.name for n in graph.node if n.op_type == "Conv" and "backbone" in n.name]


def _detections(session: Any, x: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per image: (boxes (N, 4), labels (N,)) scoring at least GATE_CONF."""
    name = session.get_inputs()[0].name
    out = []
    for xi in x:
        boxes, scores, labels = session.run(None, {name: xi})
        keep = scores >= GATE_CONF
        out.append((boxes[keep].astype(np.float64), labels[keep]))
    return out


def compare_detections(
    a: list[tuple[np.ndarray, np.ndarray]], b: list[tuple[np.ndarray, np.ndarray]]
) -> tuple[int, int, int, np.ndarray]:
    """Greedy same-class IoU matches between two models' detections on the same images:
    (detections of a, of b, matched, each match's largest corner move in px)."""
    from edgedrive.detection_metrics import box_iou

    n_a = n_b = 0
    moves: list[float] = []
    for (ba, la), (bb, lb) in zip(a, b, strict=True):
        n_a, n_b = n_a + len(ba), n_b + len(bb)
        if not len(ba) or not len(bb):
            continue
        iou = np.where(la[:, None] == lb[None, :], box_iou(ba, bb), -1.0)
        used = np.zeros(len(bb), dtype=bool)
        for i in range(len(ba)):
            cand = np.where(used, -1.0, iou[i])
            j = int(np.argmax(cand))
            if cand[j] >= GATE_MATCH_IOU:
                used[j] = True
                moves.append(float(np.abs(ba[i] - bb[j]).max()))
    return n_a, n_b, len(moves), np.asarray(moves, dtype=np.float64)


def quantize_detector(
    onnx_path: str | Path,
    out_path: str | Path,
    data_dir: str | Path,
    n_calibration: int = DEFAULT_CALIBRATION,
    raise_on_fail: bool = True,
) -> DetectorInt8Report:
    """Quantize an exported detector to INT8 QDQ, gate it on ``data_dir``'s val split, and
    store the self-check's references in it when it passes."""
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    from edgedrive.learn.export import embed_detector_selfcheck, ort_session
    from edgedrive.learn.quantize import CalibrationReader
    from edgedrive.perception.detector import OnnxSignDetector

    onnx_path, out_path = Path(onnx_path), Path(out_path)
    det = OnnxSignDetector(onnx_path, selfcheck="off")
    calib = _inputs(det, data_dir, "train", n_calibration)
    gate = _inputs(det, data_dir, "val", None)
    notes: list[str] = []
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="edgedrive-det-int8-") as td:
        tmp_out = Path(td) / "int8.onnx"
        convs = _backbone_convs(onnx_path)
        quantize_static(
            str(onnx_path),
            str(tmp_out),
            CalibrationReader(calib[:, 0]),
            quant_format=QuantFormat.QDQ,
            op_types_to_quantize=["Conv"],
            nodes_to_quantize=convs,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            reduce_range=True,
        )
        # The quantizer's shape hints make ONNX Runtime fold a box Reshape into a shape
        # that fails on a frame without boxes (int8_rewrites.drop_value_info).
        model = onnx.load(str(tmp_out))
        drop_value_info(model)
        onnx.save(model, str(tmp_out))
        fp32_dets = _detections(ort_session(onnx_path), gate)
        try:
            int8_dets = _detections(ort_session(tmp_out), gate)
        except Exception as err:  # ONNX Runtime refuses or fails the graph: a rejection
            notes.append(f"the INT8 model does not run in ONNX Runtime: {str(err)[:300]}")
            int8_dets = [(np.empty((0, 4)), np.empty(0, np.int64)) for _ in gate]
        n_a, n_b, matched, moves = compare_detections(fp32_dets, int8_dets)
        agreement = matched / max(n_a, n_b) if max(n_a, n_b) else 1.0
        if not max(n_a, n_b):
            notes.append(f"no detection at conf {GATE_CONF} on the gate images: nothing compared")
        mean = float(moves.mean()) if len(moves) else 0.0
        p95 = float(np.percentile(moves, 95)) if len(moves) else 0.0
        passed = bool(
            agreement >= GATE_MIN_AGREEMENT and mean <= GATE_MAX_MEAN_PX and p95 <= GATE_MAX_P95_PX
        )
        if passed:
            # The self-check's frames run on the INT8 model itself; a graph that fails on
            # them (or on a frame without boxes) is not deployable either.
            try:
                ort_session(tmp_out).run(None, {"input": np.zeros_like(gate[0])})
                n = embed_detector_selfcheck(tmp_out, data_dir)
                notes.append(f"self-check: {n} reference frames stored")
            except Exception as err:
                passed = False
                notes.append(f"the INT8 model does not run in ONNX Runtime: {str(err)[:300]}")
        final = out_path if passed else rejected_path(out_path)
        if not passed and out_path.exists():
            out_path.unlink()  # a stale accepted model would be deployed by mistake
            notes.append(f"removed the stale {out_path.name}")
        tmp_out.replace(final)
    report = DetectorInt8Report(
        passed=passed, agreement=round(agreement, 4), fp32_detections=n_a, int8_detections=n_b,
        matched=matched, mean_px=mean, p95_px=p95, n_gate=len(gate), n_calibration=len(calib),
        path=str(final), fp32_path=str(onnx_path), notes=notes,
    )  # fmt: skip
    final.with_name(final.name[: -len(".onnx")] + ".report.json").write_text(
        json.dumps(report.to_dict(), indent=2), encoding="utf-8"
    )
    if not passed and raise_on_fail:
        why = next((n for n in notes if "does not run" in n), "")
        raise DetectorGateError(
            (f"INT8 REJECTED: {why}; " if why else "INT8 REJECTED: ")
            + f"{matched} of {max(n_a, n_b)} confident detections agree with FP32 "
            f"(agreement {agreement:.3f}, min {GATE_MIN_AGREEMENT}), matched corners moved mean "
            f"{mean:.2f} px (max {GATE_MAX_MEAN_PX}), P95 {p95:.2f} px (max {GATE_MAX_P95_PX}) "
            f"over {len(gate)} val images; written as {final}, not as {out_path}",
            report,
        )
    return report
