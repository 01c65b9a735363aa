"""Output folders that a failed run does not leave behind half-written.

A verb that writes several files (``sim``, ``eval``, ``export line``) wraps its work in
:func:`removed_on_failure`: when the work raises (or is interrupted), what it created is removed
again, so the next run does not meet an empty or partial folder that looks like a result.
Whatever was there before the run is kept.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


@contextmanager
def removed_on_failure(*paths: str | Path) -> Iterator[None]:
    """On an exception (Ctrl-C included), remove what the block created of ``paths``.

    A path that did not exist is removed whole, with the parent folders that were made for
    it; in a folder that existed, only the entries the block added go. The exception is
    re-raised.
    """
    before: list[tuple[Path, Path | None, set[str] | None]] = []
    for raw in paths:
        p = Path(raw)
        if p.exists():
            entries = {e.name for e in p.iterdir()} if p.is_dir() else None
            before.append((p, None, entries))
        else:
            top = p  # the highest folder that a run writing p would create
            while not top.parent.exists() and top.parent != top:
                top = top.parent
            before.append((p, top, None))
    try:
        yield
    except BaseException:
        for p, top, entries in before:
            if top is not None:
                if top.exists():
                    _remove(top)
            elif entries is not None and p.is_dir():
                for e in p.iterdir():
                    if e.name not in entries:
                        _remove(e)
        raise
