"""Path safety: every file a dataset or a source names is opened through :func:`safe_path`."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

from edgedrive.data.dataset.schema import ImageFileError

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(name: str) -> str:
    """A file-system-safe form of a session or id (``[A-Za-z0-9._-]``; other runs become '_')."""
    s = _UNSAFE.sub("_", name).strip("._") or "_"
    return s[:120]


class UnsafePathError(ImageFileError):
    """A path leaves its root (``outside_root``) or goes through a symbolic link
    (``symlink``). An :class:`ImageFileError`, so every reader that counts bad image files with
    their reason counts these too."""


def safe_path(root: str | Path, rel: str | Path, *, follow_symlinks: bool = False) -> Path:
    """``root / rel`` normalized, checked to stay inside ``root``; raises
    :class:`UnsafePathError`. Open the path it returns, not your own join.

    ``rel`` is relative to ``root`` (an absolute path is accepted only when it lies under
    ``root``, e.g. from a directory listing). A path that climbs out of ``root`` (``..``, an
    absolute path elsewhere) is ``outside_root``; a name the OS cannot use (a NUL byte) is
    ``bad_path``. A symbolic link below ``root`` is refused as ``symlink`` (it may point
    anywhere: a dataset's "image" could be /etc/passwd); with ``follow_symlinks`` it is
    followed only while the resolved path stays inside the resolved ``root``. ``root`` itself
    may be a link: it is what the user named. Every reader of source files goes through here.
    """
    base = Path(root)
    path = base / rel
    abs_base, abs_path = Path(os.path.abspath(base)), Path(os.path.abspath(path))
    if abs_path != abs_base and abs_base not in abs_path.parents:
        raise UnsafePathError(path, "outside_root", f"{str(rel)!r} leaves {base}")
    cur = abs_base
    for part in abs_path.relative_to(abs_base).parts:
        cur = cur / part
        try:
            st = os.lstat(cur)
        except (FileNotFoundError, NotADirectoryError):
            break  # nothing below exists: the caller reports the missing file
        except (OSError, ValueError) as err:  # a NUL byte, a name too long, ...
            raise UnsafePathError(path, "bad_path", f"not a usable path: {err}") from None
        if not stat.S_ISLNK(st.st_mode):
            continue
        if not follow_symlinks:
            raise UnsafePathError(
                path, "symlink", f"{cur} is a symbolic link to {os.readlink(cur)}"
            )
        real, real_base = Path(os.path.realpath(path)), Path(os.path.realpath(base))
        if real != real_base and real_base not in real.parents:
            raise UnsafePathError(path, "outside_root", f"{cur} links outside {base}")
        break
    return Path(os.path.normpath(path))
