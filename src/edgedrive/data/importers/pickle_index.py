"""A pickle index ``{"images": [...], "control_commands": [[throttle, steer], ...]}``.

Read with an unpickler that refuses every Python object (only lists, dicts, strings, numbers).
"""

from __future__ import annotations

import io
import os
import pickle
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from edgedrive.data.dataset import (
    DatasetWriter,
    ImageFileError,
    LabelError,
    Problem,
    Task,
    check_label,
    probe_image,
    safe_name,
    safe_path,
)
from edgedrive.data.importers.common import (
    _ASCII_INT,
    ImportReport,
    Item,
    SessionSpec,
    _drain,
    _session_of,
    _short,
)
from edgedrive.errors import UserError


class UnsafePickleError(UserError):
    """A pickle refers to a Python object (class or function) and was refused unread."""


class _DataOnlyUnpickler(pickle.Unpickler):
    """Loads only lists, dicts, tuples, strings, bytes, numbers, bools and None.

    Every reference to a global (a class, a function like ``os.system``, numpy's array
    reconstructor) goes through ``find_class``, which refuses all of them, so nothing in the
    file can run; persistent ids are refused by the base class.
    """

    def find_class(self, module: str, name: str) -> Any:
        raise UnsafePickleError(
            f"the pickle contains Python objects ({module}.{name}); only lists, dicts, strings "
            "and numbers are loaded, because unpickling objects can run arbitrary code. If the "
            "file is yours, convert it where you trust it (e.g. numpy arrays with .tolist())."
        )


# A pickle index is ~100 bytes a frame: 256 MiB is two million frames.
MAX_PICKLE_BYTES = 256 * 1024 * 1024


def load_data_pickle(path: str | Path) -> Any:
    """Load a pickle holding only plain data; raises :class:`UnsafePickleError` otherwise.

    The file may be at most :data:`MAX_PICKLE_BYTES`; a string or list it declares larger than
    memory (15 bytes can declare 2^40) is refused as unreadable instead of raising MemoryError.
    """
    p = Path(path)
    size = p.stat().st_size
    if size > MAX_PICKLE_BYTES:
        raise UserError(
            f"{p}: {size} bytes, more than the {MAX_PICKLE_BYTES} a pickle index may have"
        )
    data = p.read_bytes()
    try:
        return _DataOnlyUnpickler(io.BytesIO(data), encoding="utf-8").load()
    except UnsafePickleError as err:
        raise UnsafePickleError(f"{p}: {err}") from None
    except MemoryError:
        raise UserError(
            f"{p}: not a readable pickle: it declares an object larger than memory "
            f"(the file has {size} bytes)"
        ) from None
    except (
        pickle.UnpicklingError,
        EOFError,
        ValueError,
        TypeError,
        IndexError,
        KeyError,
        OverflowError,
        RecursionError,
    ) as err:
        raise UserError(f"{p}: not a readable pickle: {_short(str(err))}") from None


def iter_pickle_index(
    path: str | Path,
    *,
    images_root: str | Path | None = None,
    session: SessionSpec = None,
    condition: str | None = None,
) -> Iterator[Item | Problem]:
    """Yield the samples of a pickle index ``{"images": [paths], "control_commands":
    [[throttle, steer], ...]}`` as drive labels (steering, throttle in [-1, 1]).

    A path is used as stored when it exists inside ``images_root`` (default: the pickle's
    folder), else looked up there by file name, as the index's own loader does; nothing outside
    that folder is read, and a symbolic link is refused. A file name that is an integer
    (``{rostime}.png``, ns) gives the stamp.
    """
    p = Path(path)
    data = load_data_pickle(p)
    if not isinstance(data, dict) or "images" not in data or "control_commands" not in data:
        raise UserError(f"{p}: expected a dict with 'images' and 'control_commands'")
    images, commands = data["images"], data["control_commands"]
    if not isinstance(images, list | tuple) or not isinstance(commands, list | tuple):
        raise UserError(f"{p}: 'images' and 'control_commands' must be lists")
    base = Path(images_root) if images_root is not None else p.parent
    base_abs = Path(os.path.abspath(base))
    if len(images) != len(commands):
        yield Problem(
            str(p),
            "length_mismatch",
            f"{len(images)} images but {len(commands)} commands; the extra entries are skipped",
        )
    for i in range(max(len(images), len(commands))):
        if i >= len(images) or i >= len(commands):
            yield Problem(
                str(p), "missing_label" if i >= len(commands) else "missing_image", f"entry {i}"
            )
            continue
        raw = images[i]
        if isinstance(raw, bytes):
            raw = raw.decode("utf-8", "replace")
        if not isinstance(raw, str):
            yield Problem(
                str(p),
                "bad_record",
                f"images[{i}]: expected a path string, got {type(raw).__name__}",
            )
            continue
        if not raw or "\x00" in raw:
            yield Problem(str(p), "bad_record", f"images[{i}]: not a file name: {_short(raw)}")
            continue
        # The Donkey write-up stored absolute paths of the recording machine: one under the images
        # folder is used as stored when it exists, any other is looked up by its file name
        # in the folder (as the index's own loader does), so nothing outside the folder is read.
        stored = Path(os.path.normpath(raw)) if Path(raw).is_absolute() else None
        rel: str | Path = Path(raw.replace("\\", "/")).name
        if stored is not None and stored.is_relative_to(base_abs) and stored.is_file():
            rel = stored.relative_to(base_abs)
        cmd = commands[i]
        if not (isinstance(cmd, list | tuple) and len(cmd) == 2):
            yield Problem(
                str(p),
                "bad_label",
                f"control_commands[{i}]: expected [throttle, steer], got {_short(cmd)}",
            )
            continue
        try:
            label = check_label(
                Task.DRIVE,
                {"throttle": cmd[0], "steering": cmd[1]},
                source=f"control_commands[{i}]",
            )
        except LabelError as err:
            yield Problem(str(p), "bad_label", str(err))
            continue
        try:
            img = safe_path(base, rel)
            size = probe_image(img)
        except ImageFileError as err:
            yield Problem(err.path, err.reason, f"{err.detail} (images[{i}])")
            continue
        digits = _ASCII_INT.fullmatch(img.stem) and not img.stem.startswith("-")
        stamp = int(img.stem) / 1e9 if digits and len(img.stem) > 12 else None
        sess = _session_of(session, img, p.parent.resolve().name)
        prov = {
            "bag": None,
            "stamp": stamp,
            "world": None,
            "condition": condition,
            "source": raw,
            "index": i,
        }
        yield Item(img, label, sess, prov, size, f"{safe_name(sess)}-{i:06d}")


def import_pickle_index(
    path: str | Path,
    writer: DatasetWriter,
    *,
    images_root: str | Path | None = None,
    session: SessionSpec = None,
    condition: str | None = None,
    strict: bool = False,
) -> ImportReport:
    """Import a pickle index into a drive-task ``writer``; see :func:`iter_pickle_index`."""
    if writer.task is not Task.DRIVE:
        raise UserError(
            f"the Donkey index holds drive commands; the writer's task is {writer.task.value}"
        )
    report = ImportReport(str(path), "pickle")
    items = iter_pickle_index(path, images_root=images_root, session=session, condition=condition)
    return _drain(items, writer, report, strict)
