"""Paths that may be URLs: ``s3://bucket/prefix``, ``gs://bucket/prefix``, ``file://`` or plain.

Every remote access goes through fsspec (s3fs for ``s3://``, gcsfs for ``gs://``; the ``cloud``
extra). Credentials come from where the client libraries look for them (environment variables,
``~/.aws`` profiles, ``gcloud`` application-default credentials, instance metadata); edgedrive
never takes them as arguments, so they cannot end up in a run's config or a log. An endpoint
other than the cloud's (a MinIO or moto server, the GCS emulator) is set the same standard way:
``AWS_ENDPOINT_URL``, ``STORAGE_EMULATOR_HOST``.

:func:`storage_errors` turns the client libraries' failures into a :class:`StorageError` that
names the URL and what to check, never a credential.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgedrive.errors import UserError

#: URL schemes handled as object stores (fsspec protocol names).
REMOTE_SCHEMES = ("s3", "gs", "gcs")
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")


class StorageError(UserError):
    """A URL cannot be read or written; the message names it and says what to check."""


def scheme_of(path: str | os.PathLike[str]) -> str | None:
    """The URL scheme of ``path`` in lower case (``s3``, ``gs``, ``file``), None for a plain path."""
    m = _SCHEME.match(str(path))
    return m.group(1).lower() if m else None


def is_remote(path: str | os.PathLike[str] | None) -> bool:
    """Whether ``path`` names an object store (``s3://``, ``gs://``), not this machine's disk."""
    return path is not None and scheme_of(path) in REMOTE_SCHEMES


def local_path(path: str | os.PathLike[str]) -> Path:
    """A plain path or a ``file://`` URL as a Path; StorageError for any other scheme."""
    s = str(path)
    scheme = scheme_of(s)
    if scheme is None:
        return Path(s)
    if scheme == "file":
        rest = s[len("file://") :]
        if rest.startswith("localhost/"):
            rest = rest[len("localhost") :]
        if not rest.startswith("/"):
            raise StorageError(f"{s}: a file:// URL needs an absolute path (file:///data/ds)")
        return Path(rest)
    if scheme in REMOTE_SCHEMES:
        raise StorageError(f"{s}: an object-store URL, not a local path")
    raise StorageError(
        f"{s}: unknown URL scheme {scheme!r}; expected s3://, gs://, file:// or a plain path"
    )


@dataclass(frozen=True)
class Remote:
    """An object-store location: its fsspec file system, the bucket and the key prefix."""

    url: str
    fs: Any
    path: str  # bucket/key, without the scheme

    @property
    def bucket(self) -> str:
        return self.path.split("/", 1)[0]

    def child(self, rel: str) -> Remote:
        """The location ``rel`` (a POSIX relative path) below this one."""
        rel = rel.strip("/")
        return Remote(f"{self.url.rstrip('/')}/{rel}", self.fs, f"{self.path.rstrip('/')}/{rel}")


_INSTALL = "install the cloud extra: pip install 'edgedrive[cloud]'"

#: A URL's user-info part (``s3://KEY:SECRET@bucket``) and query parameters that carry secrets.
_USERINFO = re.compile(r"(?i)\b((?:s3|gs|gcs|https?|file)://)([^/@\s]*)@")
_SECRET_PARAM = re.compile(
    r"(?i)([?&;](?:[a-z0-9_.-]*(?:secret|token|password|passwd|signature|credential|"
    r"access[_-]?key|key[_-]?id|session)[a-z0-9_.-]*)=)([^&#\s]*)"
)
_CREDENTIALS_WHERE = (
    "credentials belong in the standard places (AWS_ACCESS_KEY_ID / AWS_PROFILE / ~/.aws for "
    "s3://, GOOGLE_APPLICATION_CREDENTIALS / gcloud auth for gs://), never in a URL"
)


def redact(text: str) -> str:
    """``text`` with every URL's user-info and every secret-looking query value masked."""
    text = _USERINFO.sub(lambda m: f"{m.group(1)}****@", text)
    return _SECRET_PARAM.sub(lambda m: f"{m.group(1)}****", text)


def check_url(url: str) -> None:
    """Refuse an object-store URL that carries credentials, a query string or a fragment, in one
    line that masks any secret. edgedrive addresses objects by bucket and key alone: a
    ``?versionId=...`` would otherwise become part of the key, and every file would be written
    over the same object."""
    shown = redact(url)
    rest = url.split("://", 1)[-1]
    if "@" in rest.split("/", 1)[0]:
        raise StorageError(
            f"{shown}: a URL with credentials in it is refused; {_CREDENTIALS_WHERE}"
        )
    if "?" in rest:
        if _SECRET_PARAM.search("?" + rest.split("?", 1)[1]):
            raise StorageError(
                f"{shown}: a URL with credentials in its query is refused; {_CREDENTIALS_WHERE}"
            )
        raise StorageError(
            f"{shown}: a query string ({shown[shown.index('?') :]}) is not part of an object-store "
            "path here (edgedrive addresses objects by bucket and key only): remove it"
        )
    if "#" in rest:
        raise StorageError(
            f"{shown}: a fragment ({shown[shown.index('#') :]}) is not part of an object-store "
            "path here: remove it"
        )


def remote(url: str) -> Remote:
    """The :class:`Remote` for ``s3://`` or ``gs://`` ``url``; StorageError when it is malformed
    or the client library is not installed."""
    scheme = scheme_of(url)
    if scheme not in REMOTE_SCHEMES:
        raise StorageError(f"{redact(url)}: not an object-store URL (expected s3:// or gs://)")
    check_url(url)
    raw = url.split("://", 1)[1]
    rest = raw.rstrip("/")
    if not rest or raw.startswith("/") or "//" in rest:
        raise StorageError(f"{url}: expected {scheme}://BUCKET/PREFIX")
    try:
        import fsspec
    except ImportError:
        raise StorageError(f"{url}: fsspec is not installed; {_INSTALL}") from None
    try:
        # A fresh instance: credentials and listings are read now, not cached from earlier.
        fs = fsspec.filesystem(scheme, skip_instance_cache=True)
    except ImportError as err:
        raise StorageError(f"{url}: {err}; {_INSTALL}") from None
    return Remote(f"{scheme}://{rest}", fs, rest)


def _names_credentials(err: BaseException) -> bool:
    text = f"{type(err).__name__} {err}".lower()
    keys = ("credential", "accessdenied", "access denied", "forbidden", "invalidaccesskeyid")
    keys += ("signaturedoesnotmatch", "403", "401", "unauthorized", "invalid_grant")
    return any(k in text for k in keys)


def _connection_failure(err: BaseException) -> bool:
    text = f"{type(err).__name__} {err}".lower()
    keys = ("connect", "endpoint", "timed out", "timeout", "connection", "unreachable")
    return any(k in text for k in keys)


@contextmanager
def storage_errors(url: str, action: str) -> Iterator[None]:
    """Within the block, a client library's failure on ``url`` becomes a StorageError saying
    what ``action`` (e.g. "reading the dataset") met: a missing bucket or object, refused
    credentials or a lost connection. A StorageError raised inside passes unchanged."""
    try:
        yield
    except StorageError:
        raise
    except FileNotFoundError as err:
        text = str(err)
        if "bucket" in text.lower():
            bucket = url.split("://", 1)[-1].split("/", 1)[0]
            raise StorageError(
                f"{url}: {action}: the bucket {bucket!r} does not exist (or this account may "
                "not list it); create it or fix the URL"
            ) from None
        raise StorageError(f"{url}: {action}: no such object ({text})") from None
    except PermissionError:
        raise StorageError(
            f"{url}: {action}: access denied; check the credentials in the standard places "
            "(AWS_ACCESS_KEY_ID / AWS_PROFILE / ~/.aws for s3://, "
            "GOOGLE_APPLICATION_CREDENTIALS / gcloud auth for gs://) and the bucket's policy"
        ) from None
    except Exception as err:  # botocore, aiohttp, google-auth: no common base class
        name = type(err).__name__
        if _names_credentials(err) or "nocredentials" in name.lower():
            raise StorageError(
                f"{url}: {action}: the credentials were refused or none were found ({name}); "
                "set them in the standard places (AWS_ACCESS_KEY_ID / AWS_PROFILE for s3://, "
                "GOOGLE_APPLICATION_CREDENTIALS for gs://)"
            ) from None
        if _connection_failure(err):
            raise StorageError(
                f"{url}: {action}: the connection failed ({name}); check the network or the "
                "endpoint (AWS_ENDPOINT_URL, STORAGE_EMULATOR_HOST) and run the command again: "
                "uploads resume where they stopped"
            ) from None
        raise
