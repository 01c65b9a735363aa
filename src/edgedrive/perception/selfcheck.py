"""Deployment self-check: a model file carries a few reference inputs and the outputs the
exporting machine computed for them, and the runtime reruns them when it loads the model.

An INT8 model can compute differently on another CPU (ONNX Runtime picks its integer kernels by
CPU features), and then the robot's predictions look plausible while it drives wrong. The
exporter stores a :class:`Reference` under the ONNX metadata key :data:`METADATA_KEY`;
:func:`check_session` reruns it on this CPU and compares, with the tolerance stored beside them:

* ``kind="line"`` (``edgedrive.learn.quantize``): the line points, in 960x544 frame px;
* ``kind="detections"`` (``edgedrive.learn.signs``): the sign detections, matched by class,
  their box corners in the model's image px and their scores;
* ``kind="pilot"`` (``edgedrive.learn.pilot``): the pilot's outputs (steering, throttle), in
  normalised units, each compared on its own; an INT8 pilot's outputs must also stay within
  the INT8 gate's largest drift of the stored FP32 outputs.

The tolerance and difference fields end in ``_px`` because the line kinds came first; for a
pilot they hold normalised steering/throttle units.

Robot-side: numpy, ONNX Runtime and ``edgedrive.contract`` only, so it also runs where nothing
else of the project is installed (the emulated ARM64 checks in the tests).
"""

from __future__ import annotations

import base64
import io
import json
import platform
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from edgedrive import contract
from edgedrive.errors import UserError

#: ONNX metadata_props key holding the JSON-encoded reference.
METADATA_KEY = "edgedrive.selfcheck"
FORMAT_VERSION = 1
#: CPU features that decide which integer kernels ONNX Runtime runs (named in messages).
KERNEL_FEATURES = (
    "avx2",
    "avx512bw",
    "avx512_vnni",
    "avx_vnni",
    "amx_int8",
    "asimd",
    "asimddp",
    "i8mm",
    "sve",
)
#: A channel with at most this many distinct values is stored as uint8 indices into them.
_MAX_TABLE = 256

OnFail = Literal["raise", "warn", "off"]
Kind = Literal["line", "detections", "pilot"]
KINDS = ("line", "detections", "pilot")
#: Detections: the largest score difference accepted, and the band above the stored score
#: floor inside which a detection may appear or vanish on another CPU without failing.
SCORE_TOLERANCE = 0.02
SCORE_MARGIN = 0.05


class SelfCheckError(UserError, RuntimeError):
    """The model computes differently on this CPU than on the machine that exported it."""

    def __init__(self, message: str, result: SelfCheckResult) -> None:
        super().__init__(message)
        self.result = result


def cpu_description() -> str:
    """``machine: features`` with the kernel-relevant CPU features, e.g. ``x86_64: avx2 amx_int8``."""
    flags: set[str] = set()
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            flags.update(value.split())
    found = [f for f in KERNEL_FEATURES if f in flags]
    return f"{platform.machine()}: {' '.join(found) if found else 'no listed kernel features'}"


@dataclass(frozen=True)
class Reference:
    """Reference frames for one model file.

    inputs: (N, 3, H, W) float32 model inputs. outputs: this file's outputs on the exporting
    machine: for ``kind="line"`` (N, K) float32; for ``"detections"`` (M, 7) rows of frame
    index, x1, y1, x2, y2 (model image px), score, label, for every detection scoring at least
    ``score_floor``. fp32_outputs: the FP32 model's outputs for an INT8 file, else None.
    For ``"pilot"`` (N, K) float32, one column per name in ``columns``.
    tolerance_px: the largest difference from ``outputs`` accepted on another CPU on any one
    frame: line points in 960x544 frame px, box corners in image px, or a pilot's outputs in
    normalised units (each column). tolerance_mean_px: for line points, the largest mean over
    the frames (None: ``tolerance_px``). tolerance_fp32: for a pilot with ``fp32_outputs``, the
    largest difference from them accepted on any frame (None: not checked). exported_cpu:
    :func:`cpu_description` of the exporting machine.
    """

    inputs: np.ndarray
    outputs: np.ndarray
    fp32_outputs: np.ndarray | None
    tolerance_px: float
    exported_cpu: str
    kind: Kind = "line"
    score_floor: float = 0.0
    tolerance_mean_px: float | None = None
    columns: tuple[str, ...] = ()
    tolerance_fp32: float | None = None


def _pack_inputs(x: np.ndarray) -> dict[str, np.ndarray]:
    # Normalized frames come from a 256-entry table per channel: store indices, exactly.
    arrays: dict[str, np.ndarray] = {}
    for c in range(x.shape[1]):
        values, idx = np.unique(x[:, c], return_inverse=True)
        if len(values) <= _MAX_TABLE:
            arrays[f"table{c}"] = values.astype(np.float32)
            arrays[f"index{c}"] = idx.reshape(x[:, c].shape).astype(np.uint8)
        else:
            arrays[f"plane{c}"] = x[:, c]
    return arrays


def _unpack_inputs(z: Any, channels: int) -> np.ndarray:
    planes = []
    for c in range(channels):
        if f"table{c}" in z:
            planes.append(z[f"table{c}"][z[f"index{c}"]])
        else:
            planes.append(z[f"plane{c}"])
    return np.ascontiguousarray(np.stack(planes, axis=1), dtype=np.float32)


def encode_reference(ref: Reference) -> str:
    """The metadata value for ``ref``: JSON with the arrays as a base64 npz."""
    x = np.asarray(ref.inputs, np.float32)
    if x.ndim != 4:
        raise ValueError(f"reference inputs: expected (N, C, H, W), got {x.shape}")
    arrays = _pack_inputs(x)
    arrays["outputs"] = np.asarray(ref.outputs, np.float32)
    if ref.fp32_outputs is not None:
        arrays["fp32_outputs"] = np.asarray(ref.fp32_outputs, np.float32)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return json.dumps(
        {
            "version": FORMAT_VERSION,
            "channels": int(x.shape[1]),
            "tolerance_px": float(ref.tolerance_px),
            "tolerance_mean_px": ref.tolerance_mean_px,
            "exported_cpu": ref.exported_cpu,
            "kind": ref.kind,
            "score_floor": float(ref.score_floor),
            "columns": list(ref.columns),
            "tolerance_fp32": ref.tolerance_fp32,
            "npz": base64.b64encode(buf.getvalue()).decode("ascii"),
        }
    )


def decode_reference(text: str, where: str = "model") -> Reference:
    """Parse a metadata value written by :func:`encode_reference`; errors name ``where``."""
    bad = f"{where}: metadata {METADATA_KEY!r}"
    try:
        doc = json.loads(text)
        if not isinstance(doc, dict):
            raise TypeError(f"expected a JSON object, got {type(doc).__name__}")
        if doc.get("version") != FORMAT_VERSION:
            raise UserError(f"version {doc.get('version')!r}, expected {FORMAT_VERSION}")
        raw = base64.b64decode(doc["npz"], validate=True)
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            inputs = _unpack_inputs(z, int(doc["channels"]))
            outputs = z["outputs"]
            fp32 = z.get("fp32_outputs")
        if inputs.ndim != 4 or outputs.ndim < 1:
            raise ValueError(
                f"frames of shape {inputs.shape} and outputs of shape {outputs.shape}, "
                "expected (N, C, H, W) and (N, ...)"
            )
        tolerance = float(doc["tolerance_px"])
        exported_cpu = str(doc["exported_cpu"])
        kind = doc.get("kind", "line")
        floor = float(doc.get("score_floor", 0.0))
        mean_tol = doc.get("tolerance_mean_px")
        mean_tol = None if mean_tol is None else float(mean_tol)
        columns = tuple(str(c) for c in doc.get("columns", ()))
        fp32_tol = doc.get("tolerance_fp32")
        fp32_tol = None if fp32_tol is None else float(fp32_tol)
    except (ValueError, KeyError, TypeError, OSError) as err:
        raise UserError(f"{bad} cannot be read: {err}") from None
    if kind == "line":
        shape_ok = len(outputs) == len(inputs)
    elif kind == "detections":
        shape_ok = outputs.ndim == 2 and outputs.shape[1] == 7
    elif kind == "pilot":
        shape_ok = outputs.shape == (len(inputs), len(columns)) and (
            fp32 is None or fp32.shape == outputs.shape
        )
    else:
        raise UserError(
            f"{where}: metadata {METADATA_KEY!r} has kind {kind!r}, expected one of "
            f"{', '.join(KINDS)} (exported by a newer edgedrive?)"
        )
    if not shape_ok or not np.isfinite(tolerance) or tolerance < 0:
        raise UserError(f"{where}: metadata {METADATA_KEY!r} is inconsistent")
    for tol in (mean_tol, fp32_tol):
        if tol is not None and not (np.isfinite(tol) and tol >= 0):
            raise UserError(f"{where}: metadata {METADATA_KEY!r} is inconsistent")
    return Reference(
        inputs, outputs, fp32, tolerance, exported_cpu, kind, floor, mean_tol, columns, fp32_tol
    )


def line_px_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-row distance between the line points of two (N, >=2) normalized outputs, frame px."""
    ax, ay = contract.norm_to_frame(a[:, 0].astype(np.float64), a[:, 1].astype(np.float64))
    bx, by = contract.norm_to_frame(b[:, 0].astype(np.float64), b[:, 1].astype(np.float64))
    return np.hypot(ax - bx, ay - by)


@dataclass(frozen=True)
class SelfCheckResult:
    """How this CPU's outputs compare with the exporting machine's.

    max_px: the largest difference (line point in frame px, box corner in image px, or a
    pilot output in normalised units); mean_px: for line points and pilots, the mean over the
    frames (and a pilot's outputs). worst_frame: the reference frame (0-based) of ``max_px``,
    worst_output: for a pilot, its output column there. For detections, also the largest
    score difference and how many confident detections found no partner of the same class on
    the other side. tolerance_fp32: for a pilot, the bound on ``max_px_from_fp32``.
    """

    passed: bool
    identical: bool
    max_px: float
    max_px_from_fp32: float | None
    frames: int
    tolerance_px: float
    cpu: str
    exported_cpu: str
    kind: Kind = "line"
    max_score_diff: float = 0.0
    unmatched: int = 0
    mean_px: float = 0.0
    tolerance_mean_px: float | None = None
    worst_frame: int | None = None
    worst_output: str = ""
    tolerance_fp32: float | None = None

    def describe(self, what: str) -> str:
        if self.kind == "pilot":
            return self._describe_pilot(what)
        fp32 = (
            ""
            if self.max_px_from_fp32 is None
            else f"; from the FP32 model up to {self.max_px_from_fp32:.2f} px"
        )
        if self.kind == "line":
            diff = (
                f"the line point differs from the exporting machine's by up to {self.max_px:.2f} px "
                f"(mean {self.mean_px:.2f} px)"
            )
            fix = (
                "Re-export the INT8 model with 7-bit weights "
                "(`edgedrive export line --int8 --weight-bits 7`) or deploy the FP32 model"
            )
        else:
            diff = (
                f"the detections differ from the exporting machine's by up to {self.max_px:.2f} px "
                f"in a box corner and {self.max_score_diff:.3f} in score, with {self.unmatched} "
                "confident detections unmatched"
            )
            fix = "Check the ONNX Runtime version and the model file"
        tol = f"(tolerance {self.tolerance_px:.2f} px"
        if self.tolerance_mean_px is not None:
            tol += f" on a frame, {self.tolerance_mean_px:.2f} px mean"
        tol += ")"
        if self.identical:
            head = f"{what}: self-check passed, bit-identical to the exporting machine"
        elif self.passed:
            head = f"{what}: self-check passed, {diff} {tol}"
        else:
            head = (
                f"{what}: self-check FAILED: on this CPU {diff} {tol}; ONNX Runtime's kernels "
                f"here compute it differently. {fix}"
            )
        return (
            f"{head}{fp32}, over {self.frames} reference frames. This CPU: {self.cpu}; "
            f"exported on: {self.exported_cpu}"
        )

    def _describe_pilot(self, what: str) -> str:
        where = (
            ""
            if self.worst_frame is None
            else f" on reference frame {self.worst_frame} of {self.frames}"
        )
        out = self.worst_output or "output"
        diff = (
            f"the {out} differs from the exporting machine's by {self.max_px:.4f}{where} "
            f"(tolerance {self.tolerance_px:.4f} on any frame, normalised units)"
        )
        fp32 = ""
        if self.max_px_from_fp32 is not None:
            fp32 = f"; its largest drift from the FP32 model is {self.max_px_from_fp32:.4f}"
            if self.tolerance_fp32 is not None:
                fp32 += f" (the INT8 gate's largest: {self.tolerance_fp32:.4f})"
        if self.identical:
            head = f"{what}: self-check passed, bit-identical to the exporting machine{fp32}"
        elif self.passed:
            head = f"{what}: self-check passed, {diff}{fp32}"
        else:
            fix = (
                "Deploy the FP32 pilot, or re-export the INT8 one with 7-bit weights "
                "(`edgedrive export pilot --int8`, the default)"
                if self.max_px_from_fp32 is not None
                else "Check the ONNX Runtime version and the model file"
            )
            head = (
                f"{what}: self-check FAILED, the pilot must not drive: on this CPU {diff}{fp32}; "
                f"ONNX Runtime's kernels here compute it differently. {fix}"
            )
        return (
            f"{head}, over {self.frames} reference frames. This CPU: {self.cpu}; "
            f"exported on: {self.exported_cpu}"
        )


def run_frames(session: Any, inputs: np.ndarray) -> np.ndarray:
    """(N, K) float32 first outputs of an ONNX Runtime ``session``, one batch-1 run per frame
    (the way the runtime calls it, so the exporter's reference and the check run alike)."""
    name = session.get_inputs()[0].name
    out_name = session.get_outputs()[0].name
    return np.concatenate(
        [np.asarray(session.run([out_name], {name: x[None]})[0], np.float32) for x in inputs]
    ).reshape(len(inputs), -1)


def run_detections(session: Any, inputs: np.ndarray, score_floor: float) -> np.ndarray:
    """(M, 7) rows (frame, x1, y1, x2, y2, score, label) of a sign detector's outputs
    (boxes, scores, labels) scoring at least ``score_floor``, one batch-1 run per frame."""
    name = session.get_inputs()[0].name
    rows = []
    for i, x in enumerate(inputs):
        boxes, scores, labels = session.run(None, {name: x[None]})[:3]
        keep = np.asarray(scores) >= score_floor
        n = int(keep.sum())
        rows.append(
            np.column_stack(
                [
                    np.full(n, i, np.float32),
                    np.asarray(boxes, np.float32).reshape(-1, 4)[keep],
                    np.asarray(scores, np.float32)[keep],
                    np.asarray(labels, np.float32)[keep],
                ]
            )
        )
    return np.concatenate(rows).astype(np.float32) if rows else np.zeros((0, 7), np.float32)


def _match_detections(got: np.ndarray, want: np.ndarray, floor: float) -> tuple[float, float, int]:
    """(largest corner difference, largest score difference, unmatched confident detections).

    Each detection is paired with the closest same-class, same-frame box of the other side;
    one scoring under ``floor + SCORE_MARGIN`` may lack a partner (it can fall under the floor
    on another CPU)."""
    max_px = max_score = 0.0
    unmatched = 0
    for a, b in ((want, got), (got, want)):
        for row in a:
            same = b[(b[:, 0] == row[0]) & (b[:, 6] == row[6])]
            if len(same) == 0:
                unmatched += int(row[5] >= floor + SCORE_MARGIN)
                continue
            d = np.abs(same[:, 1:5] - row[1:5]).max(axis=1)
            k = int(np.argmin(d))
            max_px = max(max_px, float(d[k]))
            max_score = max(max_score, float(abs(same[k, 5] - row[5])))
    return max_px, max_score, unmatched


def _max_or_inf(d: np.ndarray) -> float:
    # NaN anywhere is a failure, never a pass by comparison rules.
    return float(np.max(d, initial=0.0)) if np.all(np.isfinite(d)) else float("inf")


def _worst(d: np.ndarray) -> tuple[int, int]:
    """(row, column) of the largest entry of a (N, K) difference, NaN counting as largest."""
    flat = np.where(np.isfinite(d), d, np.inf).reshape(len(d), -1)
    i = int(np.argmax(flat)) if flat.size else 0
    return divmod(i, max(flat.shape[1], 1))


def _run_pilot(session: Any, ref: Reference, common: dict[str, Any]) -> SelfCheckResult:
    got = run_frames(session, ref.inputs)
    want = np.asarray(ref.outputs, np.float32).reshape(len(ref.inputs), -1)
    if got.shape != want.shape:
        raise UserError(
            f"self-check: the model outputs {got.shape[1:]}, reference {want.shape[1:]}"
        )
    d = np.abs(got.astype(np.float64) - want)
    max_diff = _max_or_inf(d)
    row, col = _worst(d)
    fp32 = None
    if ref.fp32_outputs is not None:
        fp32 = _max_or_inf(np.abs(got.astype(np.float64) - ref.fp32_outputs.reshape(got.shape)))
    fp32_ok = fp32 is None or ref.tolerance_fp32 is None or fp32 <= ref.tolerance_fp32
    return SelfCheckResult(
        passed=max_diff <= ref.tolerance_px and fp32_ok,
        identical=bool(np.array_equal(got, want)),
        max_px=max_diff,
        max_px_from_fp32=fp32,
        mean_px=float(np.mean(d)) if np.isfinite(max_diff) else float("inf"),
        worst_frame=row,
        worst_output=ref.columns[col] if col < len(ref.columns) else f"output {col}",
        tolerance_fp32=ref.tolerance_fp32,
        **common,
    )


def run_reference(session: Any, ref: Reference) -> SelfCheckResult:
    """Run ``ref``'s inputs through an ONNX Runtime ``session`` and compare, frame by frame."""
    common = {
        "frames": len(ref.inputs),
        "tolerance_px": ref.tolerance_px,
        "cpu": cpu_description(),
        "exported_cpu": ref.exported_cpu,
        "kind": ref.kind,
    }
    if ref.kind == "detections":
        got = run_detections(session, ref.inputs, ref.score_floor)
        want = np.asarray(ref.outputs, np.float32)
        if not (np.all(np.isfinite(got)) and np.all(np.isfinite(want))):
            max_px, max_score, unmatched = float("inf"), float("inf"), 0
        else:
            max_px, max_score, unmatched = _match_detections(got, want, ref.score_floor)
        return SelfCheckResult(
            passed=max_px <= ref.tolerance_px and max_score <= SCORE_TOLERANCE and not unmatched,
            identical=got.shape == want.shape and bool(np.array_equal(got, want)),
            max_px=max_px,
            max_px_from_fp32=None,
            max_score_diff=max_score,
            unmatched=unmatched,
            **common,
        )
    if ref.kind == "pilot":
        return _run_pilot(session, ref, common)
    got = run_frames(session, ref.inputs)
    want = np.asarray(ref.outputs, np.float32).reshape(len(ref.inputs), -1)
    if got.shape != want.shape:
        raise UserError(
            f"self-check: the model outputs {got.shape[1:]}, reference {want.shape[1:]}"
        )
    d = line_px_distance(got, want)
    max_px = _max_or_inf(d)
    mean_px = float(np.mean(d)) if np.isfinite(max_px) else float("inf")
    mean_tol = ref.tolerance_mean_px if ref.tolerance_mean_px is not None else ref.tolerance_px
    fp32 = None
    if ref.fp32_outputs is not None:
        fp32_out = np.asarray(ref.fp32_outputs, np.float32).reshape(got.shape)
        fp32 = _max_or_inf(line_px_distance(got, fp32_out))
    return SelfCheckResult(
        passed=max_px <= ref.tolerance_px and mean_px <= mean_tol,
        identical=bool(np.array_equal(got, want)),
        mean_px=mean_px,
        tolerance_mean_px=ref.tolerance_mean_px,
        max_px=max_px,
        max_px_from_fp32=fp32,
        worst_frame=_worst(d[:, None])[0],
        **common,
    )


def stored_reference(session: Any, where: str) -> Reference | None:
    """The reference stored in an ONNX Runtime session's model, or None if it has none."""
    text = session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
    if text is None:
        return None
    ref = decode_reference(text, where)
    # The frames must fit the graph's input, or running them fails inside ONNX Runtime.
    dims = list(session.get_inputs()[0].shape)
    got = ref.inputs.shape[1:]
    if len(dims) != 4 or any(
        isinstance(d, int) and d != g for d, g in zip(dims[1:], got, strict=True)
    ):
        raise UserError(
            f"{where}: metadata {METADATA_KEY!r}: its frames are {tuple(got)} (C, H, W), the "
            f"model's input is {dims}"
        )
    return ref


def check_session(session: Any, where: str, on_fail: OnFail = "raise") -> SelfCheckResult | None:
    """Run the model's stored self-check, if it has one (None if not, or ``on_fail="off"``).

    On failure: ``"raise"`` raises :class:`SelfCheckError`, ``"warn"`` issues a RuntimeWarning
    and returns the result.
    """
    if on_fail not in ("raise", "warn", "off"):
        raise ValueError(f"selfcheck: expected 'raise', 'warn' or 'off', got {on_fail!r}")
    if on_fail == "off":
        return None
    ref = stored_reference(session, where)
    if ref is None:
        return None
    result = run_reference(session, ref)
    if not result.passed:
        message = result.describe(where)
        if on_fail == "raise":
            raise SelfCheckError(message, result)
        warnings.warn(message, RuntimeWarning, stacklevel=2)
    return result
