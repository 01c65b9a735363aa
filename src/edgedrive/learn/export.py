"""Export a line checkpoint to ONNX with the OriginBot interface, and check it against torch.

The graph has one input ``contract.ONNX_INPUT_NAME`` (float32 (1, 3, H, W), normalized RGB as
``edgedrive.perception.preprocess.normalize`` makes it) and one output
``contract.ONNX_OUTPUT_NAME`` (float32 (1, 2) = the write-up's normalized (xn, yn)).

It uses the TorchScript exporter (``dynamo=False``) because the vendor toolchain of the OriginBot's
board reads opset 10/11 and the dynamo exporter starts at opset 18. The input spec, label
convention and model name are written into ``metadata_props`` so the runtime reads the input
size and normalization from the file instead of guessing it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from edgedrive.contract import LINE_ONNX_OPSET, ONNX_INPUT_NAME, ONNX_OUTPUT_NAME
from edgedrive.errors import UserError
from edgedrive.learn.models import LABEL_CONVENTION, load_checkpoint
from edgedrive.perception.onnx import open_session
from edgedrive.perception.preprocess import InputSpec
from edgedrive.perception.selfcheck import METADATA_KEY as SELFCHECK_METADATA_KEY
from edgedrive.perception.selfcheck import Reference, encode_reference

#: Largest |torch - ONNX Runtime| difference accepted on the normalized output.
EXPORT_ATOL = 1e-4


class ExportMismatchError(RuntimeError):
    """The exported graph's output differs from torch's by more than the tolerance."""


def ort_session(path: str | Path, threads: int = 1) -> ort.InferenceSession:
    """A CPU ONNX Runtime session with ``threads`` intra-op threads
    (:func:`edgedrive.perception.onnx.open_session`, no kind check: a file being exported)."""
    return open_session(path, threads=threads)


def run_onnx(session: ort.InferenceSession, images: np.ndarray) -> np.ndarray:
    """Run a batch-1 line model on (N, 3, H, W) float32 images one by one; (N, 2) outputs."""
    out = [session.run([ONNX_OUTPUT_NAME], {ONNX_INPUT_NAME: x[None]})[0][0] for x in images]
    return np.asarray(out, dtype=np.float32).reshape(-1, 2)


def store_reference(path: str | Path, ref: Reference) -> None:
    """Write a self-check reference into the model's metadata, in place
    (``edgedrive.perception.selfcheck``; the graph is not touched)."""
    proto = onnx.load(str(path))
    props = {p.key: p.value for p in proto.metadata_props}
    props[SELFCHECK_METADATA_KEY] = encode_reference(ref)
    onnx.helper.set_model_props(proto, props)
    onnx.save(proto, str(path))


#: The sign detector's self-check: how many reference frames (the val frames with the most
#: signs), the lowest score stored, and the box-corner tolerance in the model's image px.
DETECTOR_SELFCHECK_FRAMES = 4
DETECTOR_SELFCHECK_FLOOR = 0.3
DETECTOR_SELFCHECK_TOLERANCE_PX = 1.0


def embed_detector_selfcheck(
    onnx_path: str | Path, data_dir: str | Path, split: str = "val"
) -> int:
    """Store a sign detector's reference frames and this machine's detections in the model.

    The frames are the ``split`` images of the boxes dataset ``data_dir`` with the most
    labelled signs; returns how many were stored. ``OnnxSignDetector`` reruns them on load.
    """
    import cv2

    from edgedrive.data.dataset.boxes import read_boxes_dataset
    from edgedrive.perception.detector import OnnxSignDetector
    from edgedrive.perception.selfcheck import cpu_description, run_detections

    _, samples = read_boxes_dataset(data_dir)
    chosen = sorted(
        (s for s in samples if s.split == split and s.boxes), key=lambda s: (-len(s.boxes), s.id)
    )[:DETECTOR_SELFCHECK_FRAMES]
    if not chosen:
        raise UserError(f"{data_dir}: no {split!r} images with signs for the self-check")
    det = OnnxSignDetector(onnx_path, selfcheck="off")
    frames = []
    for s in chosen:
        bgr = cv2.imread(str(s.image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"{s.image}: image missing or unreadable (sample {s.id})")
        frames.append(det.preprocess(bgr)[0])
    x = np.concatenate(frames)
    ref = Reference(
        inputs=x,
        outputs=run_detections(det.session, x, DETECTOR_SELFCHECK_FLOOR),
        fp32_outputs=None,
        tolerance_px=DETECTOR_SELFCHECK_TOLERANCE_PX,
        exported_cpu=cpu_description(),
        kind="detections",
        score_floor=DETECTOR_SELFCHECK_FLOOR,
    )
    store_reference(onnx_path, ref)
    return len(chosen)


def onnx_opset(path: str | Path) -> int:
    """The default-domain opset a model file imports."""
    model = onnx.load(str(path), load_external_data=False)
    return next(o.version for o in model.opset_import if o.domain in ("", "ai.onnx"))


def check_matches_torch(
    model: torch.nn.Module,
    onnx_path: str | Path,
    spec: InputSpec,
    n: int = 4,
    seed: int = 0,
    atol: float = EXPORT_ATOL,
) -> float:
    """Compare torch and ONNX Runtime on ``n`` random inputs; return the max |difference|.

    Raises :class:`ExportMismatchError` above ``atol`` (normalized output units; 1e-4 is
    0.05 frame px).
    """
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 3, spec.height, spec.width)).astype(np.float32)
    model.eval()
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    got = run_onnx(ort_session(onnx_path), x)
    diff = float(np.max(np.abs(ref - got)))
    if not diff <= atol:
        raise ExportMismatchError(
            f"{onnx_path}: ONNX Runtime output differs from torch by {diff:.3g} (> {atol:.1g})"
        )
    return diff


def trace_to_onnx(
    model: torch.nn.Module,
    shape: tuple[int, ...],
    path: Path,
    opset: int,
    input_name: str,
    output_name: str,
    batch_axis: bool = False,
) -> None:
    """The legacy (TorchScript) exporter with the settings every image model here uses:
    one input of ``shape`` (NCHW), one output, folded constants; ``batch_axis`` makes N
    dynamic. Legacy on purpose: opset 11 for the X3 board's toolchain."""
    axes = {input_name: {0: "batch"}, output_name: {0: "batch"}} if batch_axis else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the legacy exporter's notice
        torch.onnx.export(
            model,
            (torch.zeros(shape),),
            str(path),
            export_params=True,
            opset_version=opset,
            do_constant_folding=True,
            input_names=[input_name],
            output_names=[output_name],
            dynamic_axes=axes,
            dynamo=False,
        )


def export_onnx(
    checkpoint: str | Path,
    out_path: str | Path,
    opset: int = LINE_ONNX_OPSET,
    check: bool = True,
) -> Path:
    """Export a checkpoint (``model.pt``) to ONNX at ``opset`` (11: the OriginBot's) and verify it.

    The check (``check=True``) compares ONNX Runtime with torch on random inputs and raises
    :class:`ExportMismatchError` on a mismatch; the file is then not left at ``out_path``.
    """
    model, spec, ckpt = load_checkpoint(checkpoint)
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    trace_to_onnx(model, spec.shape, tmp, opset, ONNX_INPUT_NAME, ONNX_OUTPUT_NAME)
    proto = onnx.load(str(tmp))
    meta = {
        **spec.to_metadata(),
        "edgedrive.model": str(ckpt["model"]),
        "edgedrive.label": LABEL_CONVENTION,
        "edgedrive.checkpoint": Path(checkpoint).name,
    }
    onnx.helper.set_model_props(proto, meta)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(tmp))
    try:
        if check:
            check_matches_torch(model, tmp, spec)
    except Exception:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(out_path)
    return out_path
