"""The warnings an export prints that say nothing about the user's model, silenced for the
export call alone (never process-wide: the same warnings from a user's own code still show).

Measured on ``edgedrive export signs --int8`` (torch 2.x, torchvision, onnxruntime), each with
why it is harmless here:

* ``UserWarning: To copy construct from a tensor ...`` (torch.nn.functional, torchvision's
  boxes and detection transform): torchvision calls ``torch.tensor(t)`` on sizes that the
  legacy tracer hands it as tensors; the values are the fixed input size in the model's
  metadata, so the constants traced are the intended ones.
* ``FutureWarning: `torch.jit.script` is deprecated``: torchvision scripts a helper when its
  detection code runs; edgedrive exports with the tracer (``dynamo=False``) on purpose (opset
  11 graphs the robot's runtimes take).
* ``torch.jit.TracerWarning``: Python ints in torchvision's postprocessing, fixed by the input
  size as above.
* onnxruntime's ``Please consider to run pre-processing before quantization`` (the root
  logger, twice): advice on speed of the quantized graph; its accuracy is gated on the val
  split by the caller either way.

Anything else still shows.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

#: (category, message regex) of the warnings silenced during an export.
HARMLESS_WARNINGS: tuple[tuple[type[Warning], str], ...] = (
    (UserWarning, r"To copy construct from a tensor"),
    (FutureWarning, r"`torch\.jit\.script` is deprecated"),
)
#: Start of onnxruntime's quantizer log lines that are silenced.
HARMLESS_LOG_LINES: tuple[str, ...] = (
    "Please consider to run pre-processing before quantization",
    "Please consider pre-processing before quantization",
)


class _DropAdvice(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(HARMLESS_LOG_LINES)


@contextmanager
def harmless_export_warnings_silenced() -> Iterator[None]:
    """Silence :data:`HARMLESS_WARNINGS`, torch's TracerWarning and the quantizer's
    :data:`HARMLESS_LOG_LINES` while the block runs; restored after it."""
    drop = _DropAdvice()
    root = logging.getLogger()
    handlers = list(root.handlers)
    root.addFilter(drop)
    for h in handlers:  # a record logged to root directly meets the logger's filter; one
        h.addFilter(drop)  # propagated from a child logger meets only the handlers'
    try:
        with warnings.catch_warnings():
            for category, message in HARMLESS_WARNINGS:
                warnings.filterwarnings("ignore", message=message, category=category)
            try:
                from torch.jit import TracerWarning
            except ImportError:  # no torch: nothing traces
                pass
            else:
                warnings.simplefilter("ignore", TracerWarning)
            yield
    finally:
        root.removeFilter(drop)
        for h in handlers:
            h.removeFilter(drop)
