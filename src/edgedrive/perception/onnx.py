"""One way to open an ONNX model: session options, execution provider, errors and model kind.

Every loader (the line detector, the pilot, the sign detectors, export checks, eval) opens its
file through :func:`open_session`, so threads, logging, the provider choice and the error a bad
file gives are the same everywhere, and a model of another kind (a pilot passed where a line
model is expected) is refused by name instead of running and driving badly.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from edgedrive.errors import UserError

ModelKind = Literal["line", "pilot", "signs"]

#: Where a model of each kind is used: named in the error when a file of that kind is
#: given to a loader of another.
KIND_USE: dict[str, str] = {
    "line": "`edgedrive eval line`, `edgedrive node line_follower`",
    "pilot": "`edgedrive eval pilot`, `edgedrive node pilot`, `edgedrive node predict_service`",
    "signs": "`edgedrive eval signs`, `edgedrive detect`, `edgedrive node sign_detector`",
}

#: Metadata keys that mark each kind (written by the exporters).
PILOT_METADATA_PREFIX = "edgedrive.pilot."
LINE_METADATA_KEY = "edgedrive.input_spec"
SIGNS_METADATA_KEYS = ("classes", "image_size", "label_offset")
ULTRALYTICS_METADATA_KEY = "names"

#: Execution providers by their short names, with the onnxruntime package that brings each.
#: Those packages replace the CPU wheel (one onnxruntime per environment).
PROVIDERS: dict[str, tuple[str, str]] = {
    "cpu": ("CPUExecutionProvider", "onnxruntime"),
    "cuda": ("CUDAExecutionProvider", "onnxruntime-gpu"),
    "tensorrt": ("TensorrtExecutionProvider", "onnxruntime-gpu (with TensorRT installed)"),
    "openvino": ("OpenVINOExecutionProvider", "onnxruntime-openvino"),
}

_ORT_TO_SHORT = {ort_name: short for short, (ort_name, _) in PROVIDERS.items()}


def model_kind(meta: Mapping[str, str]) -> ModelKind | None:
    """The kind an ONNX file's ``metadata_props`` say it is, or None when they say nothing
    (a model exported elsewhere, or an old edgedrive export)."""
    if any(k.startswith(PILOT_METADATA_PREFIX) for k in meta):
        return "pilot"
    if all(k in meta for k in SIGNS_METADATA_KEYS) or ULTRALYTICS_METADATA_KEY in meta:
        return "signs"
    if LINE_METADATA_KEY in meta:
        return "line"
    return None


def resolve_providers(providers: Sequence[str] | str | None) -> list[str]:
    """ONNX Runtime provider names for short names (cpu, cuda, tensorrt, openvino) or full
    ones, in order of preference, with the CPU last as the fallback for unsupported ops.

    A provider this onnxruntime lacks is a :class:`UserError` naming the package to install.
    """
    import onnxruntime as ort

    if providers is None:
        return ["CPUExecutionProvider"]
    names = [p.strip() for p in providers.split(",")] if isinstance(providers, str) else providers
    available = set(ort.get_available_providers())
    out: list[str] = []
    for name in names:
        if not name:
            continue
        key = name.lower().removesuffix("executionprovider")
        if name in _ORT_TO_SHORT:
            key = _ORT_TO_SHORT[name]
        if key not in PROVIDERS:
            raise UserError(
                f"provider {name!r}: expected one of {', '.join(PROVIDERS)} "
                "(or an ONNX Runtime provider name)"
            )
        ort_name, package = PROVIDERS[key]
        if ort_name not in available:
            have = ", ".join(_ORT_TO_SHORT.get(p, p) for p in sorted(available))
            raise UserError(
                f"provider {key}: not in this onnxruntime (it has: {have}); install {package} "
                "in place of onnxruntime"
            )
        if ort_name not in out:
            out.append(ort_name)
    if "CPUExecutionProvider" not in out:
        out.append("CPUExecutionProvider")
    return out


def open_session(
    path: str | Path,
    *,
    threads: int = 1,
    providers: Sequence[str] | str | None = None,
    expect: ModelKind | None = None,
    flag: str | None = None,
) -> Any:
    """An ``onnxruntime.InferenceSession`` of ``path``: ``threads`` intra-op threads, one
    inter-op thread, sequential execution, all graph optimizations, ORT's logs at errors only.

    ``expect``: the kind the caller runs; a file whose metadata name another kind is refused
    with the verbs and nodes that take it (a file with no kind metadata is accepted).
    ``flag``: the option the path came from, for the messages. A missing file is a
    FileNotFoundError, an unloadable one a :class:`UserError`, both naming the file.
    """
    import onnxruntime as ort

    where = f"{flag} {path}" if flag else str(path)
    if threads < 1:
        raise UserError(f"{where}: threads: expected >= 1, got {threads}")
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{where}: ONNX model not found")
    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    chosen = resolve_providers(providers)
    try:
        session = ort.InferenceSession(str(p), sess_options=so, providers=chosen)
    except Exception as err:  # ONNX Runtime raises several private types for a bad file
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UserError(
            f"{where}: not an ONNX model that ONNX Runtime can load ({first})"
        ) from None
    if expect is not None:
        check_kind(session, where, expect)
    return session


def session_kind(session: Any) -> ModelKind | None:
    """:func:`model_kind` of an open session's metadata."""
    return model_kind(session.get_modelmeta().custom_metadata_map)


def check_kind(session: Any, where: str, expect: ModelKind) -> None:
    """Refuse a session whose metadata name a kind other than ``expect``."""
    if expect not in KIND_USE:
        raise ValueError(f"expect: one of {', '.join(KIND_USE)}, got {expect!r}")
    kind = session_kind(session)
    if kind is not None and kind != expect:
        raise UserError(
            f"{where}: this is a {kind} model (it runs with {KIND_USE[kind]}), not a {expect} "
            f"model ({KIND_USE[expect]})"
        )


_ZIP_MAGIC = b"PK\x03\x04"  # torch.save writes a zip archive
_CHECKPOINT_SUFFIXES = (".pt", ".pth", ".ckpt")


def check_model_file(
    model: str | Path, flag: str = "--model", expect: ModelKind | None = None, export: str = ""
) -> None:
    """Refuse what is not an ONNX model of the expected kind before any driving starts.

    A missing file, a PyTorch checkpoint (with ``export``, how to make the ONNX file: a
    command in backquotes and any note, when given) and a file ONNX Runtime cannot load are each an error naming ``flag``
    and the file; so is a model of another kind than ``expect``.
    """
    p = Path(model)
    if not p.is_file():
        raise FileNotFoundError(f"{flag} {model}: no such ONNX file")
    with p.open("rb") as f:
        head = f.read(4)
    if head == _ZIP_MAGIC or p.suffix.lower() in _CHECKPOINT_SUFFIXES:
        hint = f"; export it first: {export}, then pass the .onnx file" if export else ""
        raise UserError(f"{flag} {model}: this is a PyTorch checkpoint, not an ONNX model{hint}")
    open_session(p, expect=expect, flag=flag)
