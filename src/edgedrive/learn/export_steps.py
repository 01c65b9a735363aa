"""The export step of each model, one function per model kind, for the CLI and the demos alike.

:func:`export_line_model`: a line checkpoint -> ONNX (FP32), optionally INT8 through the
accuracy gate (with the self-check's reference frames when it passes) and the X3 board's
toolchain files, then the ONNX Runtime latency of what was written.
:func:`export_sign_model`: a sign-detector checkpoint -> ONNX with the self-check's
reference frames (when a dataset is given), optionally INT8 through the detector's gate.
A rejected INT8 model is written as ``*.int8.rejected.onnx``, never under the deployable name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edgedrive.errors import UserError

#: Runs per latency measurement of an exported model.
LATENCY_RUNS = 50
LATENCY_THREADS = (1, 2)


@dataclass
class ExportResult:
    """What an export step wrote: paths, the INT8 report (None without INT8), why INT8 was
    rejected (None when it passed or was not asked for), and the latency rows."""

    fp32: Path
    int8: Path | None = None
    int8_report: Any = None
    int8_rejected: str | None = None
    x3_dir: Path | None = None
    latency: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def models(self) -> dict[str, Path]:
        """The deployable files by name (``fp32``, and ``int8`` when it passed)."""
        return {"fp32": self.fp32, **({"int8": self.int8} if self.int8 else {})}


def int8_path_for(onnx_path: str | Path) -> Path:
    """``model.onnx`` -> ``model.int8.onnx`` (beside it)."""
    p = Path(onnx_path)
    return p.with_name(p.stem + ".int8.onnx")


def export_line_model(
    checkpoint: str | Path,
    out: str | Path,
    *,
    data: str | Path | None = None,
    int8: bool = False,
    opset: int = 11,
    per_channel: bool = False,
    weight_bits: int | None = None,
    x3: bool = False,
    latency_runs: int = LATENCY_RUNS,
) -> ExportResult:
    """Export a line checkpoint to ``out`` (ONNX at ``opset``), then INT8 and X3 files.

    ``int8`` and ``x3`` need ``data`` (a line dataset: calibration on its train split, the gate
    on its val split). INT8 goes to ``out``'s ``.int8.onnx``; a model the gate rejects is
    reported in ``int8_rejected`` (and ``int8_report``), not raised.
    """
    from edgedrive.learn.export import export_onnx
    from edgedrive.learn.latency import latency_table
    from edgedrive.learn.models import load_checkpoint
    from edgedrive.learn.quantize import (
        DEFAULT_WEIGHT_BITS,
        Int8GateError,
        dataset_images,
        quantize_from_dataset,
    )

    if (int8 or x3) and data is None:
        raise UserError(
            "--int8 needs --data DATASET (calibration and the accuracy gate)"
            if int8
            else "--x3 needs --data DATASET (its calibration images)"
        )
    out = Path(out)
    res = ExportResult(fp32=export_onnx(checkpoint, out, opset=opset))
    _, spec, _ = load_checkpoint(checkpoint)
    if int8:
        try:
            res.int8_report = quantize_from_dataset(
                res.fp32,
                int8_path_for(out),
                data,
                spec,
                per_channel=per_channel,
                weight_bits=DEFAULT_WEIGHT_BITS if weight_bits is None else weight_bits,
            )
            res.int8 = Path(res.int8_report.path)
        except Int8GateError as err:
            res.int8_report, res.int8_rejected = err.report, str(err)
    if x3:
        from edgedrive.learn.x3_toolchain import write_hb_mapper_files

        rgb, _ = dataset_images(data, spec, "train", 100)
        res.x3_dir = write_hb_mapper_files(res.fp32, out.parent / "x3", rgb, spec).parent
    if latency_runs:
        res.latency = latency_table(res.models(), threads=LATENCY_THREADS, runs=latency_runs)
    return res


def export_sign_model(
    checkpoint: str | Path,
    out: str | Path,
    *,
    data: str | Path | None = None,
    int8: bool = False,
    latency_runs: int = LATENCY_RUNS,
) -> ExportResult:
    """Export a sign-detector checkpoint to ``out`` (ONNX, decoding and NMS in the graph).

    With ``data`` (a boxes dataset) the self-check's reference frames (its val images with the
    most signs) are stored in the model. ``int8`` (needs ``data``): INT8 through the
    detector's gate (:mod:`edgedrive.learn.signs.quantize`), beside ``out`` as
    ``.int8.onnx``; a rejected model is reported in ``int8_rejected``, not raised.
    """
    from edgedrive.learn.export import embed_detector_selfcheck
    from edgedrive.learn.latency import latency_table
    from edgedrive.learn.signs.onnx_export import export_detector_onnx

    if int8 and data is None:
        raise UserError("--int8 needs --data DATASET (calibration and the accuracy gate)")
    res = ExportResult(fp32=export_detector_onnx(checkpoint, out))
    if data is not None:
        n = embed_detector_selfcheck(res.fp32, data)
        res.notes.append(f"self-check: {n} reference frames stored")
    if int8:
        from edgedrive.learn.signs.quantize import DetectorGateError, quantize_detector

        try:
            res.int8_report = quantize_detector(res.fp32, int8_path_for(out), data)
            res.int8 = Path(res.int8_report.path)
        except DetectorGateError as err:
            res.int8_report, res.int8_rejected = err.report, str(err)
    if latency_runs:
        res.latency = latency_table(res.models(), threads=LATENCY_THREADS, runs=latency_runs)
    return res
