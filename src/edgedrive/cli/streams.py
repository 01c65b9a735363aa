"""Standard streams that survive their reader going away (``edgedrive ... | head``)."""

from __future__ import annotations

import os
from typing import TextIO


class ClosedPipeGuard:
    """A standard stream whose reader may go away (``edgedrive ... | head``).

    A write to a closed pipe raises BrokenPipeError; here it points the stream's file
    descriptor at /dev/null instead (the recipe of Python's signal documentation), so the
    command finishes its work, keeps what it wrote and exits as it would have, and the
    interpreter's final flush does not fail either. Everything else is the wrapped stream's.
    """

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.broken = False

    def _silence(self) -> None:
        self.broken = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, self._stream.fileno())
        finally:
            os.close(devnull)

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._silence()
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._silence()

    def __getattr__(self, name: str) -> object:
        return getattr(self._stream, name)


def guarded(stream: TextIO) -> TextIO:
    """``stream`` guarded against a closed pipe when it is a real file (not a test capture)."""
    try:
        stream.fileno()
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError
        return stream
    return ClosedPipeGuard(stream)  # type: ignore[return-value]
