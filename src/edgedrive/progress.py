"""Progress bars that suit both a terminal and a log file.

On a terminal, :func:`progress_bar` is a plain tqdm bar. Anywhere else (a pipe, a file, CI)
tqdm would write every carriage-return frame, which a log keeps in full: the demo's log ran to
megabytes. There it writes one plain line when the bar starts, at most one every
``interval_s`` (5 s) while it runs, and a final one when it ends; a bar made with
``leave=False`` (a transient one, whose result is reported by the caller) writes nothing
unless it runs longer than ``interval_s``, and no final line.

Every tqdm bar of the project is made here (``tests/test_progress.py`` checks).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterable
from typing import Any, TextIO, TypeVar

from tqdm import tqdm

T = TypeVar("T")

LOG_INTERVAL_S = 5.0  # at most one progress line per this many seconds in a log


def _is_tty(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


class _LineStream:
    """A file for tqdm that writes each of its frames as a whole line.

    tqdm redraws with ``'\\r' + frame + padding`` and ends or clears with ``'\\n'`` or
    ``'\\r'``; here every non-blank frame becomes one line and the rest is dropped.
    """

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    @property
    def encoding(self) -> str:
        # tqdm asks for it to decide between unicode and ASCII; the log line has no bar anyway.
        return getattr(self._stream, "encoding", None) or "utf-8"

    def write(self, s: str) -> int:
        for frame in re.split(r"[\r\n]", s):
            text = frame.strip()
            if text:
                self._stream.write(text + "\n")
        return len(s)

    def flush(self) -> None:
        self._stream.flush()


class _LogBar(tqdm):
    """tqdm for a log: a new postfix or description waits for the next timed line.

    tqdm's setters redraw at once by default, which for ``set_postfix`` once per batch would
    be one log line per batch.
    """

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True, **kwargs: Any) -> None:
        super().set_postfix(ordered_dict, refresh=False, **kwargs)

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        super().set_postfix_str(s, refresh=False)

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        super().set_description(desc, refresh=False)

    def set_description_str(self, desc: str | None = None, refresh: bool = True) -> None:
        super().set_description_str(desc, refresh=False)


def progress_bar(
    iterable: Iterable[T] | None = None,
    *,
    desc: str | None = None,
    total: float | None = None,
    unit: str = "it",
    leave: bool = True,
    disable: bool = False,
    file: TextIO | None = None,
    interval_s: float = LOG_INTERVAL_S,
) -> tqdm:
    """A tqdm bar on ``file`` (default: stderr): a bar on a terminal, timed lines otherwise.

    Use it as tqdm: iterate over it, or call ``update``/``set_postfix`` and ``close``.
    """
    stream = sys.stderr if file is None else file  # looked up now: tests swap sys.stderr
    kw: dict[str, Any] = dict(desc=desc, total=total, unit=unit, leave=leave, disable=disable)
    if _is_tty(stream):
        return tqdm(iterable, file=stream, **kw)
    return _LogBar(
        iterable,
        file=_LineStream(stream),
        mininterval=interval_s,
        # A transient bar shows up in a log only if it is slow enough to be worth a line.
        delay=0.0 if leave else interval_s,
        ncols=0,  # the counts and rates only: a drawn bar is noise in a log
        # Lines in a log have no screen position: without this, a bar left open elsewhere (a
        # loop that raised) makes tqdm move the cursor up ("\x1b[A") for the next one.
        position=0,
        **kw,
    )
