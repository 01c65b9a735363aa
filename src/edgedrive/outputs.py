"""Output folders: never half-written, and never replacing what the user owns.

A verb that writes several files (``sim``, ``eval``, ``export line``) wraps its work in
:func:`removed_on_failure`: when the work raises (or is interrupted), what it created is removed
again, so the next run does not meet an empty or partial folder that looks like a result.
Whatever was there before the run is kept.

Writers that replace a whole folder (``demo``, ``demo signs``, ``dataset export``, the dataset
writer behind ``dataset build`` and ``import``) use :class:`OutputSwap` /
:func:`replaced_output`: the output is written into a hidden temporary sibling and renamed
into place at the end, with a marker file (:data:`MARKER_FILE`) listing every file it wrote.
An existing ``--out`` is replaced only when its marker lists everything in it, and then only
those files are removed; the file-system root, the home folder, a repository root and a
folder overlapping a source are refused (:func:`check_output_dir`).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from edgedrive.errors import UserError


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


# --------------------------------------------------------------------------------------------
# Replacing an output folder: only what edgedrive wrote, swapped in whole at the end
# --------------------------------------------------------------------------------------------

MARKER_FILE = ".edgedrive-output.json"
MARKER_FORMAT = "edgedrive-output"
# A marker lists every file of an output; a million-image dataset's list is ~60 MB.
_MAX_MARKER_BYTES = 256 * 1024 * 1024
# Text files whose paths the relocation rewrites (see OutputSwap.commit), and their size limit.
_TEXT_SUFFIXES = frozenset({".json", ".jsonl", ".md", ".txt", ".yaml", ".yml", ".csv"})
_MAX_RELOCATE_BYTES = 64 * 1024 * 1024
_SHOWN = 5  # foreign files named in a refusal

Listing = Callable[[Path], "tuple[set[str], set[str]] | None"]


class OutputDirError(UserError, FileExistsError):
    """``--out`` may not be written or replaced; the message says why and what to do."""


@dataclass(frozen=True, slots=True)
class ExistingOutput:
    """What an earlier edgedrive command left in an output folder (paths relative to it)."""

    files: frozenset[str]
    dirs: frozenset[str]
    created_by: str


def _walk(root: Path) -> tuple[set[str], set[str], set[str]]:
    """(files, dirs, symlinks) under ``root``, relative POSIX paths; symlinks are not followed."""
    files: set[str] = set()
    dirs: set[str] = set()
    links: set[str] = set()
    stack = [root]
    while stack:
        d = stack.pop()
        with os.scandir(d) as it:
            for e in it:
                rel = Path(e.path).relative_to(root).as_posix()
                if e.is_symlink():
                    links.add(rel)
                elif e.is_dir(follow_symlinks=False):
                    dirs.add(rel)
                    stack.append(Path(e.path))
                else:
                    files.add(rel)
    return files, dirs, links


def _names(paths: Iterable[str]) -> str:
    items = sorted(paths)
    shown = ", ".join(items[:_SHOWN])
    return shown + (f" and {len(items) - _SHOWN} more" if len(items) > _SHOWN else "")


def _relative_entries(raw: Any, marker: Path, key: str) -> set[str]:
    if not isinstance(raw, list) or not all(isinstance(e, str) for e in raw):
        raise OutputDirError(f"{marker}: {key}: expected a list of relative paths")
    out = set()
    for e in raw:
        pp = PurePosixPath(e)
        if pp.is_absolute() or ".." in pp.parts or not pp.parts:
            raise OutputDirError(f"{marker}: {key}: {e!r} is not a path inside the folder")
        out.add(pp.as_posix())
    return out


def read_marker(out: str | Path) -> ExistingOutput | None:
    """The listing in ``out``'s marker file, or None when there is none."""
    marker = Path(out) / MARKER_FILE
    if marker.is_symlink() or not marker.is_file():
        return None
    if marker.stat().st_size > _MAX_MARKER_BYTES:
        raise OutputDirError(f"{marker}: larger than {_MAX_MARKER_BYTES} bytes; not a marker")
    try:
        data = json.loads(marker.read_text(encoding="utf-8"))
    except (ValueError, RecursionError) as err:  # JSONDecodeError, UnicodeDecodeError, nesting
        raise OutputDirError(
            f"{marker}: not valid JSON ({err}); remove the folder yourself"
        ) from None
    if not isinstance(data, dict) or data.get("format") != MARKER_FORMAT:
        raise OutputDirError(f"{marker}: format: expected {MARKER_FORMAT!r}")
    return ExistingOutput(
        frozenset(_relative_entries(data.get("files"), marker, "files")),
        frozenset(_relative_entries(data.get("dirs"), marker, "dirs")),
        str(data.get("created_by") or "edgedrive"),
    )


def _normal(out: str | Path) -> Path:
    """``out`` as given, or resolved when its last part is not a name ('.', '..'): the
    temporary sibling is named after it."""
    p = Path(out)
    return p.resolve() if p.name in ("", "..") else p


def _refuse_special(out: Path, sources: Sequence[str | Path], flag: str) -> None:
    """Refuse the file-system root, the home folder, a repository root and any overlap with a
    source: replacing one of these loses what the user owns."""
    r = out.resolve()
    if r.parent == r:
        raise OutputDirError(f"{flag} {out}: is the file-system root; choose a folder of its own")
    if r == Path.home().resolve():
        raise OutputDirError(f"{flag} {out}: is your home folder; choose a folder of its own")
    if (r / ".git").exists():
        raise OutputDirError(
            f"{flag} {out}: is a repository root (holds .git); choose a folder of its own"
        )
    if out.is_symlink():
        raise OutputDirError(
            f"{flag} {out}: is a symbolic link; name the folder it points to, or another one"
        )
    for src in sources:
        s = Path(src).resolve()
        if r == s or r in s.parents:
            what = "is" if r == s else "contains"
            raise OutputDirError(
                f"{flag} {out}: {what} the source {src}; write the output somewhere else"
            )
        if s in r.parents:
            raise OutputDirError(
                f"{flag} {out}: lies inside the source {src}; write the output somewhere else"
            )


def check_output_dir(
    out: str | Path,
    *,
    sources: Sequence[str | Path] = (),
    listing: Listing | None = None,
    flag: str = "--out",
) -> ExistingOutput | None:
    """Check that ``out`` may be written by an edgedrive command; return what an earlier one
    left there (None when ``out`` is missing or empty).

    Raises :class:`OutputDirError` when ``out`` is the file-system root, the home folder, a
    repository root or a symbolic link, is, contains or lies inside one of ``sources``, is not
    a folder, or holds anything that the marker file (or, for output written before markers,
    ``listing(out)``: (files, dirs)) does not list.
    """
    p = _normal(out)
    _refuse_special(p, sources, flag)
    if not p.exists():
        return None
    if not p.is_dir():
        raise OutputDirError(f"{flag} {p}: exists and is not a folder; {flag} must name a folder")
    with os.scandir(p) as it:
        top = [e.name for e in it]
    if not top:
        return None
    found = read_marker(p)
    if found is None and listing is not None:
        legacy = listing(p)
        if legacy is not None:
            found = ExistingOutput(frozenset(legacy[0]), frozenset(legacy[1]), "edgedrive")
    if found is None:  # refused before walking it: it may be a whole home folder
        raise OutputDirError(
            f"{flag} {p}: holds files that no edgedrive command wrote ({_names(top)}); "
            f"edgedrive replaces only its own output (listed in {MARKER_FILE}). Move them "
            f"away or choose another {flag}"
        )
    files, dirs, links = _walk(p)
    foreign = (files - found.files - {MARKER_FILE}) | (dirs - found.dirs) | links
    if foreign:
        raise OutputDirError(
            f"{flag} {p}: holds files that `{found.created_by}` did not write "
            f"({_names(foreign)}); edgedrive removes only what it listed in {MARKER_FILE}. "
            f"Move them away or choose another {flag}"
        )
    return ExistingOutput(
        frozenset(files & found.files) | ({MARKER_FILE} & files),
        frozenset(dirs),
        found.created_by,
    )


def write_marker(out: str | Path, created_by: str, extra: Iterable[str] = ()) -> Path:
    """Write ``out``'s marker listing every file and folder now in it (plus ``extra``)."""
    root = Path(out)
    files, dirs, links = _walk(root)
    files = (files | links | set(extra)) - {MARKER_FILE}
    marker = root / MARKER_FILE
    data = {
        "format": MARKER_FORMAT,
        "version": 1,
        "created_by": created_by,
        "note": "written by edgedrive: the files it may replace or remove in this folder",
        "files": sorted(files),
        "dirs": sorted(dirs),
    }
    tmp = marker.with_name(MARKER_FILE + ".tmp")
    tmp.write_text(json.dumps(data, indent=0) + "\n", encoding="utf-8")
    os.replace(tmp, marker)
    return marker


def record_in_marker(out: str | Path, *names: str) -> None:
    """Add files written into a finished output (e.g. stats beside a dataset) to its marker,
    so that the next run may replace them too."""
    found = read_marker(out)
    if found is None:
        raise OutputDirError(f"{out}: has no {MARKER_FILE}; it was not written by edgedrive")
    write_marker(out, found.created_by, extra=[*found.files, *names])


class OutputSwap:
    """Write an output into a hidden temporary sibling of ``out`` and swap it in at the end.

    A crash or a failure (``abort()``) leaves ``out`` exactly as it was; ``commit()`` writes the
    marker, moves the old output (checked by :func:`check_output_dir`) aside with one rename,
    renames the new one into place and then removes only the old files its marker listed.
    ``overwrite=False`` refuses an ``out`` that already holds an output. ``relocate=True``
    rewrites the temporary folder's name to ``out``'s in the output's small text files, for
    runs that record their own paths (reports, metrics, provenance).
    """

    def __init__(
        self,
        out: str | Path,
        created_by: str,
        *,
        sources: Sequence[str | Path] = (),
        overwrite: bool = False,
        listing: Listing | None = None,
        what: Callable[[ExistingOutput], str] | None = None,
        flag: str = "--out",
        overwrite_flag: str = "--overwrite",
        relocate: bool = False,
    ) -> None:
        self.out = _normal(out)
        self.created_by = created_by
        self._check = dict(sources=sources, listing=listing, flag=flag)
        self.relocate = relocate
        existing = check_output_dir(self.out, **self._check)  # type: ignore[arg-type]
        if existing is not None and not overwrite:
            desc = what(existing) if what else f"the output of `{existing.created_by}`"
            raise OutputDirError(
                f"{self.out}: already holds {desc}; pass {overwrite_flag} to replace it, or "
                f"choose another {flag}"
            )
        self._made: Path | None = None  # the highest parent folder made for the work folder
        parent = self.out.parent
        if not parent.exists():
            top = parent
            while not top.parent.exists() and top.parent != top:
                top = top.parent
            self._made = top
            parent.mkdir(parents=True, exist_ok=True)
        # Not tempfile.mkdtemp: its folder is private (0700), and it becomes the output.
        self.work = parent / f".{self.out.name}.partial-{secrets.token_hex(4)}"
        self.work.mkdir()
        self.done = False

    def abort(self) -> None:
        """Delete the temporary folder (and the parents made for it); ``out`` is untouched."""
        if self.done:
            return
        self.done = True
        shutil.rmtree(self.work, ignore_errors=True)
        if self._made is not None:
            for d in [self.work.parent, *self.work.parent.parents]:
                try:
                    d.rmdir()  # only empty folders: never something another run put there
                except OSError:
                    break
                if d == self._made:
                    break

    def commit(self) -> Path:
        """Swap the finished output into ``out``; returns ``out``."""
        if self.done:
            return self.out
        if self.relocate:
            _relocate(self.work, self.out)
        write_marker(self.work, self.created_by)
        try:
            # Checked again: the folder may have changed during a long run.
            existing = check_output_dir(self.out, **self._check)  # type: ignore[arg-type]
        except OutputDirError as err:
            self.done = True
            raise OutputDirError(f"{err}. The new output is kept in {self.work}") from None
        if self.out.is_dir() and existing is None:
            self.out.rmdir()  # empty
        if existing is None:
            os.rename(self.work, self.out)
        else:
            old = self.out.parent / f".{self.out.name}.old-{secrets.token_hex(4)}"
            os.rename(self.out, old)
            os.rename(self.work, self.out)
            _remove_listed(old, existing)
        self.done = True
        return self.out


def _remove_listed(old: Path, listed: ExistingOutput) -> None:
    """Remove the listed files and folders of a replaced output; keep anything else."""
    for rel in listed.files:
        p = old / rel
        if p.is_symlink() or p.is_file():
            p.unlink()
    for rel in sorted(listed.dirs, key=lambda d: d.count("/"), reverse=True):
        with suppress(OSError):  # not empty: something unlisted is in it, and stays
            (old / rel).rmdir()
    try:
        old.rmdir()
    except OSError:
        warnings.warn(
            f"{old}: kept; it holds files that appeared while the new output was written",
            stacklevel=3,
        )


def _relocate(work: Path, out: Path) -> None:
    """Replace the temporary folder's name by ``out``'s in the output's small text files.

    The name (``.<out>.partial-<8 hex>``) is unique, so every occurrence is a path into the
    temporary folder, relative or absolute; after the swap it must read ``out``.
    """
    token, final = work.name, out.name
    files, _, _ = _walk(work)
    for rel in files:
        p = work / rel
        if p.suffix.lower() not in _TEXT_SUFFIXES or p.stat().st_size > _MAX_RELOCATE_BYTES:
            continue
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        if token in text:
            p.write_text(text.replace(token, final), encoding="utf-8")


def relocated(value: Any, work: Path, out: Path) -> Any:
    """``value`` (dicts, lists, tuples, strings) with the temporary folder's name replaced by
    ``out``'s in every string: a run's returned summary, to match the files it wrote."""
    if isinstance(value, str):
        return value.replace(work.name, out.name)
    if isinstance(value, dict):
        return {k: relocated(v, work, out) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(relocated(v, work, out) for v in value)
    return value


@contextmanager
def replaced_output(out: str | Path, created_by: str, **kw: Any) -> Iterator[Path]:
    """Yield a temporary folder to write the output into; on success it replaces ``out``
    (see :class:`OutputSwap`), on an exception it is deleted and ``out`` is left as it was."""
    swap = OutputSwap(out, created_by, **kw)
    try:
        yield swap.work  # swap.out is where it will be
    except BaseException:
        swap.abort()
        raise
    swap.commit()
