"""Whether a profile argument (``--robot``, ``--camera``, ``--config``, a launch profile)
names a file or an object-store URL rather than a built-in profile, and the local copy of
one that is a URL.

Robot-side: pathlib only; the storage package is imported only when the value looks like a
URL, so a run that names a built-in profile or a local file never loads it.
``config.load_yaml`` reads local files only: a loader that takes URLs passes its argument
through :func:`local_file` first.
"""

from __future__ import annotations

from pathlib import Path


def is_object_url(value: str) -> bool:
    """True for an ``s3://`` or ``gs://`` URL."""
    if "://" not in value:
        return False
    from edgedrive.storage.urls import is_remote

    return is_remote(value)


def names_a_file(value: str) -> bool:
    """True for a ``.yaml``/``.yml`` name, a path that exists, or an ``s3://``/``gs://`` URL.

    The caller checks its built-in names first: a built-in name wins over a file of that name.
    """
    p = Path(value)
    return p.suffix in (".yaml", ".yml") or p.exists() or is_object_url(value)


def local_file(value: str | Path) -> str | Path:
    """``value`` itself, or for an ``s3://``/``gs://`` URL of a file in an uploaded folder its
    fetched, hash-checked local copy (:func:`edgedrive.storage.paths.input_file`)."""
    if not is_object_url(str(value)):
        return value
    from edgedrive.storage.paths import input_file

    return input_file(str(value))
