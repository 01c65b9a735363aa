"""INT8 (ONNX Runtime static QDQ) of a pilot, through a gate in steering and throttle units.

The quantization is ``learn.quantize``'s, for the same reasons (docs/models.md): uint8
activations and int8 weights (U8S8, which ONNX Runtime's x86 EP fuses into QLinearConv),
7-bit weights by default (``int8_rewrites.WEIGHT_RANGE``: the same integer sums on every
CPU's kernels), and its exact rewrites (``rebase_conv_weights``, ``space_to_depth_stem``,
``drop_value_info``), calibrated on training frames with MinMax.

The gate: FP32 and INT8 run on the validation frames; the P95 of |INT8 - FP32| must be at
most :data:`GATE_P95_STEERING` in steering and :data:`GATE_P95_THROTTLE` in throttle
(normalised units, 0.05 = 2.5 % of the full range), and the largest at most
:data:`GATE_MAX_STEERING` / :data:`GATE_MAX_THROTTLE`. A model that fails is written as
``<name>.rejected.onnx``, never under the deployable name, and :class:`PilotInt8GateError`
is raised. A model that passes carries the runtime self-check (``perception.selfcheck``): the
gate frames that drifted most and evenly spread ones, with this machine's INT8 and FP32
outputs for them; on another CPU each output may move from this machine's INT8 output by at
most the gate's P95 (:data:`SELFCHECK_TOLERANCE`), and from the FP32 output by at most the
gate's largest drift (:data:`SELFCHECK_TOLERANCE_FP32`).
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from edgedrive.errors import UserError
from edgedrive.perception.pilot import INPUT_NAME, OUTPUT_NAME

#: The gate: P95 |INT8 - FP32| on validation frames, normalised units.
GATE_P95_STEERING = 0.05
GATE_P95_THROTTLE = 0.05
#: ... and the largest drift on any of them: a pilot whose P95 passed at 0.0065 left the line
#: at the one bend where it drifted by 0.215 (docs/pilot_eval.md).
GATE_MAX_STEERING = 0.15
GATE_MAX_THROTTLE = 0.15
DEFAULT_CALIBRATION = 100
#: The self-check's bounds, normalised units, the gate's own: another CPU may move a reference
#: frame's output from the exporting machine's by at most the gate's P95, and an INT8 pilot's
#: output from FP32 by at most the gate's largest drift (what the gate let through here).
SELFCHECK_TOLERANCE = min(GATE_P95_STEERING, GATE_P95_THROTTLE)
SELFCHECK_TOLERANCE_FP32 = min(GATE_MAX_STEERING, GATE_MAX_THROTTLE)


class PilotInt8GateError(UserError, RuntimeError):
    """The INT8 pilot drifts too far from FP32; ``report`` has the figures and paths."""

    def __init__(self, message: str, report: PilotInt8Report) -> None:
        super().__init__(message)
        self.report = report


@dataclass
class PilotInt8Report:
    """FP32-to-INT8 drift per output (normalised units) and where the file went."""

    passed: bool
    drift: dict[str, dict[str, float]]  # output -> mean, p95, max of |INT8 - FP32|
    limits_p95: dict[str, float]
    n_gate: int
    n_calibration: int
    weight_bits: int
    path: str  # the deployable INT8 file, or the .rejected.onnx file
    fp32_path: str
    notes: list[str] = field(default_factory=list)
    limits_max: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _run(path: str | Path, x: np.ndarray) -> np.ndarray:
    from edgedrive.learn.export import ort_session

    s = ort_session(path)
    return np.concatenate([s.run([OUTPUT_NAME], {INPUT_NAME: x[i : i + 64]})[0]
                           for i in range(0, len(x), 64)])  # fmt: skip


def quantize_pilot(
    fp32_path: str | Path,
    out_path: str | Path,
    calibration: np.ndarray,
    gate: np.ndarray,
    outputs: tuple[str, ...],
    *,
    weight_bits: int = 7,
    raise_on_fail: bool = True,
) -> PilotInt8Report:
    """Quantize ``fp32_path`` to ``out_path`` and gate it (see the module docstring).

    ``calibration`` (train frames) and ``gate`` (val frames): float32 (N, 3, H, W)
    preprocessed as the runtime does. ``outputs``: the model's columns.
    """
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    from edgedrive.learn.int8_rewrites import (
        WEIGHT_RANGE,
        drop_value_info,
        rebase_conv_weights,
        space_to_depth_stem,
    )
    from edgedrive.learn.pilot.export import embed_pilot_selfcheck
    from edgedrive.learn.quantize import CalibrationReader, rejected_path, selfcheck_frames
    from edgedrive.perception.selfcheck import METADATA_KEY as SELFCHECK_KEY

    if weight_bits not in WEIGHT_RANGE:
        raise UserError(f"weight_bits: expected one of {sorted(WEIGHT_RANGE)}, got {weight_bits}")
    if len(calibration) == 0 or len(gate) == 0:
        raise UserError("INT8 needs calibration (train) and gate (val) frames; got none")
    fp32_path, out_path = Path(fp32_path), Path(out_path)
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="edgedrive-pilot-int8-") as td:
        prepped = Path(td) / "prepped.onnx"
        quant_pre_process(str(fp32_path), str(prepped), skip_symbolic_shape=True)
        tmp = Path(td) / "int8.onnx"
        quantize_static(
            str(prepped),
            str(tmp),
            CalibrationReader(np.ascontiguousarray(calibration, dtype=np.float32), INPUT_NAME),
            quant_format=QuantFormat.QDQ,
            per_channel=False,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            reduce_range=weight_bits == 7,
        )
        proto = onnx.load(str(tmp))
        n_s2d = space_to_depth_stem(proto)
        n_moved = rebase_conv_weights(proto, weight_range=WEIGHT_RANGE[weight_bits])
        drop_value_info(proto)
        notes.append(f"{n_s2d} stem conv(s) as SpaceToDepth, {n_moved} conv weights rebased")
        # The FP32 file's metadata (the PilotSpec) travels with the INT8 one; its self-check
        # reference does not (the INT8 file gets its own once it passes the gate).
        fp32_meta = {
            p.key: p.value
            for p in onnx.load(str(fp32_path)).metadata_props
            if p.key != SELFCHECK_KEY
        }
        onnx.helper.set_model_props(proto, {**fp32_meta, "edgedrive.pilot.precision": "int8"})
        onnx.save(proto, str(tmp))
        ref, got = _run(fp32_path, gate), _run(tmp, gate)
        limits = {"steering": GATE_P95_STEERING, "throttle": GATE_P95_THROTTLE}
        limits_max = {"steering": GATE_MAX_STEERING, "throttle": GATE_MAX_THROTTLE}
        drift: dict[str, dict[str, float]] = {}
        passed = True
        per_frame = np.zeros(len(gate))
        for j, name in enumerate(outputs):
            d = np.abs(got[:, j].astype(np.float64) - ref[:, j])
            if not np.all(np.isfinite(d)):
                d = np.where(np.isfinite(d), d, np.inf)
            per_frame = np.maximum(per_frame, d)
            drift[name] = {"mean": float(d.mean()), "p95": float(np.percentile(d, 95)),
                           "max": float(d.max())}  # fmt: skip
            passed = (
                passed
                and drift[name]["p95"] <= limits[name]
                and drift[name]["max"] <= limits_max[name]
            )
        if passed:
            pick = selfcheck_frames(per_frame)
            embed_pilot_selfcheck(tmp, gate[pick], tuple(outputs), fp32_path=fp32_path)
            notes.append(
                f"self-check: {len(pick)} reference frames stored (tolerance "
                f"{SELFCHECK_TOLERANCE} on a frame, {SELFCHECK_TOLERANCE_FP32} from FP32)"
            )
        final = out_path if passed else rejected_path(out_path)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        if not passed and out_path.exists():
            out_path.unlink()  # a stale accepted model beside a new FP32 one would be deployed
            notes.append(f"removed the stale {out_path.name}")
        tmp.replace(final)
    report = PilotInt8Report(
        passed=bool(passed),
        drift=drift,
        limits_p95={k: limits[k] for k in outputs},
        n_gate=len(gate),
        n_calibration=len(calibration),
        weight_bits=weight_bits,
        path=str(final),
        fp32_path=str(fp32_path),
        notes=notes,
        limits_max={k: limits_max[k] for k in outputs},
    )
    final.with_name(final.name[: -len(".onnx")] + ".report.json").write_text(
        json.dumps(report.to_dict(), indent=2), encoding="utf-8"
    )
    if not passed and raise_on_fail:
        what = ", ".join(
            f"{k} P95 {v['p95']:.3f} (limit {limits[k]}), largest {v['max']:.3f} "
            f"(limit {limits_max[k]})"
            for k, v in drift.items()
        )
        raise PilotInt8GateError(
            f"INT8 REJECTED: FP32-to-INT8 drift {what} normalised units over {len(gate)} val "
            f"frames; written as {final}, not as {out_path}",
            report,
        )
    return report
