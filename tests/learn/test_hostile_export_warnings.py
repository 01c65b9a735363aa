"""The harmless warnings of an export (edgedrive.learn.quiet_export) are silenced for the
block alone: the messages measured on `export signs --int8` go, any other warning and log line
stays, and nothing is left silenced after the block."""

from __future__ import annotations

import logging
import warnings

from edgedrive.learn.quiet_export import harmless_export_warnings_silenced

TORCH_COPY = (
    "To copy construct from a tensor, it is recommended to use sourceTensor.detach().clone() "
    "or sourceTensor.detach().clone().requires_grad_(True), rather than "
    "torch.tensor(sourceTensor)."
)
JIT_SCRIPT = "`torch.jit.script` is deprecated. Please switch to `torch.compile` or `torch.export`."
ORT_ADVICE = (
    "Please consider to run pre-processing before quantization. Refer to example: "
    "https://github.com/microsoft/onnxruntime-inference-examples/blob/main/quantization/"
)


def _emit() -> None:
    warnings.warn(TORCH_COPY, UserWarning, stacklevel=1)
    warnings.warn(JIT_SCRIPT, FutureWarning, stacklevel=1)
    warnings.warn("a real problem", UserWarning, stacklevel=1)
    logging.warning(ORT_ADVICE)
    logging.getLogger("onnxruntime.quantization").warning(ORT_ADVICE)
    logging.warning("a real log line")


def test_only_the_known_harmless_ones_are_silenced_and_only_inside(caplog) -> None:
    caplog.set_level(logging.WARNING)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with harmless_export_warnings_silenced():
            _emit()
        inside = [str(w.message) for w in seen]
        inside_logs = [r.getMessage() for r in caplog.records]
        seen.clear()
        caplog.clear()
        _emit()
        after = [str(w.message) for w in seen]
        after_logs = [r.getMessage() for r in caplog.records]
    assert inside == ["a real problem"]
    assert inside_logs == ["a real log line"]
    assert after == [TORCH_COPY, JIT_SCRIPT, "a real problem"]  # restored after the block
    assert after_logs.count(ORT_ADVICE) == 2 and "a real log line" in after_logs


def test_the_tracer_warning_is_silenced_when_torch_is_there() -> None:
    import pytest

    torch = pytest.importorskip("torch")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with harmless_export_warnings_silenced():
            warnings.warn("Converting a tensor to a Python integer", torch.jit.TracerWarning,
                          stacklevel=1)  # fmt: skip
        assert not seen
