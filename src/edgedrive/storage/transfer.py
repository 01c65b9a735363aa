"""Folder uploads and downloads with content hashes; an interrupted upload resumes.

An upload puts each file as its own object (an object appears whole or not at all on S3 and
GCS), appends it to a local journal once it is there, and writes :data:`UPLOAD_MANIFEST`
(every file's size and SHA-256) last: a folder without it is an unfinished upload, which
readers refuse. Run the same upload again after a lost connection or a kill and it skips the
files the journal holds (same size, mtime and hash, and the object still there), so only the
rest travels. A download checks each file against the manifest's hash.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import queue
import re
import secrets
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edgedrive.storage.urls import Remote, StorageError, remote, storage_errors

#: The last object of an upload: lists every file (relative path, bytes, sha256).
UPLOAD_MANIFEST = ".edgedrive-upload.json"
MANIFEST_FORMAT = "edgedrive-upload"
_BLOCK = 1 << 20
#: How long a stop waits for an upload that hangs (a connection that never answers), s.
STOP_WAIT_S = 10.0
log = logging.getLogger(__name__)


def sha256_file(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_BLOCK):
            h.update(block)
    return h.hexdigest()


def cache_root() -> Path:
    """edgedrive's local cache: ``$EDGEDRIVE_CACHE``, else ``$XDG_CACHE_HOME/edgedrive``, else
    ``~/.cache/edgedrive``."""
    if os.environ.get("EDGEDRIVE_CACHE"):
        return Path(os.environ["EDGEDRIVE_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "edgedrive"


def _journal_path(url: str) -> Path:
    key = hashlib.sha256(url.rstrip("/").encode()).hexdigest()[:24]
    return cache_root() / "uploads" / f"{key}.jsonl"


@dataclass
class TransferReport:
    """What an upload or download did: files moved, files skipped (already there), bytes."""

    url: str
    sent: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    bytes: int = 0
    seconds: float = 0.0

    def describe(self, verb: str = "uploaded") -> str:
        return (
            f"{verb} {len(self.sent)} files ({self.bytes / 1e6:.1f} MB) to {self.url} in "
            f"{self.seconds:.1f} s; {len(self.skipped)} already there"
        )


def _local_files(root: Path) -> list[str]:
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames):
            p = Path(dirpath) / name
            if p.is_symlink():
                raise StorageError(f"{p}: a symbolic link; uploads take regular files only")
            out.append(p.relative_to(root).as_posix())
    return out


def _read_journal(path: Path) -> dict[str, dict]:
    done: dict[str, dict] = {}
    if not path.is_file():
        return done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            entry = json.loads(line)
            done[entry["rel"]] = entry
        except (ValueError, KeyError, TypeError):
            continue  # a line cut short by a kill: that file is sent again
    return done


#: MCAP's magic bytes, which a finished file also ends with (the writer closed it).
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _finished_mcap(path: Path) -> bool:
    """False for an ``.mcap`` file that does not end with MCAP's magic (its writer never
    closed it); True for a finished one and for any other file."""
    if path.suffix != ".mcap":
        return True
    with path.open("rb") as f:
        f.seek(0, os.SEEK_END)
        if f.tell() < 2 * len(_MCAP_MAGIC):
            return False
        f.seek(-len(_MCAP_MAGIC), os.SEEK_END)
        return f.read() == _MCAP_MAGIC


def upload_tree(
    local_dir: str | Path,
    url: str,
    *,
    on_file: Callable[[str], None] | None = None,
) -> TransferReport:
    """Upload every file under ``local_dir`` to the ``s3://``/``gs://`` prefix ``url``, then
    the manifest; resumes an earlier interrupted upload of the same folder to the same URL.

    ``on_file(rel)`` is called after each file is stored (progress, tests). A lost connection,
    refused credentials or a missing bucket raise :class:`StorageError`; run it again to
    resume.
    """
    root = Path(local_dir)
    if not root.is_dir():
        raise StorageError(f"{root}: not a folder; nothing to upload")
    dest = remote(url)
    unfinished = [rel for rel in _local_files(root) if not _finished_mcap(root / rel)]
    if unfinished:
        raise StorageError(
            f"{root}: {', '.join(unfinished[:3])}{' ...' if len(unfinished) > 3 else ''} "
            f"{'is' if len(unfinished) == 1 else 'are'} unfinished MCAP (a recording that was "
            f"killed); run `edgedrive bag recover {root}` and push the recovered folder, so "
            "that no reader takes a cut-off file for a whole one"
        )
    t0 = time.perf_counter()
    report = TransferReport(dest.url)
    journal = _journal_path(dest.url)
    journal.parent.mkdir(parents=True, exist_ok=True)
    done = _read_journal(journal)
    entries = []
    with storage_errors(dest.url, "uploading"):
        check_bucket(dest)
        with journal.open("a", encoding="utf-8") as journal_file:
            for rel in _local_files(root):
                if rel == UPLOAD_MANIFEST:
                    continue
                p = root / rel
                st = p.stat()
                prev = done.get(rel)
                if (
                    prev is not None
                    and prev.get("size") == st.st_size
                    and prev.get("mtime_ns") == st.st_mtime_ns
                ):
                    digest = str(prev["sha256"])  # unchanged since it was hashed and stored
                else:
                    digest = sha256_file(p)
                entry = {"rel": rel, "size": st.st_size, "sha256": digest}
                entries.append(entry)
                if (
                    prev is not None
                    and prev.get("sha256") == digest
                    and prev.get("size") == st.st_size
                    and _remote_size(dest.child(rel)) == st.st_size
                ):
                    report.skipped.append(rel)
                    continue
                _put(dest, p, rel, {**entry, "mtime_ns": st.st_mtime_ns}, journal_file)
                report.sent.append(rel)
                report.bytes += st.st_size
                if on_file is not None:
                    on_file(rel)
        verify_upload(dest, entries)  # before the manifest: a bad upload reads as unfinished
        manifest = {"format": MANIFEST_FORMAT, "version": 1, "files": entries}
        dest.fs.pipe_file(
            dest.child(UPLOAD_MANIFEST).path, (json.dumps(manifest, indent=1) + "\n").encode()
        )
    journal.unlink(missing_ok=True)
    report.seconds = time.perf_counter() - t0
    return report


def verify_upload(dest: Remote, entries: list[dict]) -> None:
    """List what arrived under ``dest`` and compare every entry's key and size (bytes) with
    what was sent; StorageError naming each missing or short object. A store that wrote
    every file over one key (a URL whose query became part of the key) fails here, not later
    when the data are read."""
    dest.fs.invalidate_cache(dest.path)  # the listing must be the store's, not our cache's
    prefix = dest.path.rstrip("/") + "/"
    listed = {
        path.strip("/"): int(info.get("size") or 0)
        for path, info in dest.fs.find(prefix, detail=True).items()
    }
    bad = []
    for e in entries:
        got = listed.get(dest.child(e["rel"]).path.strip("/"))
        if got is None:
            bad.append(f"{e['rel']} is missing")
        elif got != e["size"]:
            bad.append(f"{e['rel']} holds {got} bytes, {e['size']} were sent")
    if bad:
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        raise StorageError(
            f"{dest.url}: {len(bad)} of {len(entries)} uploaded file(s) did not arrive whole: "
            f"{'; '.join(bad[:5])}{more}; no manifest written (run the push again)"
        )


def _put(dest: Remote, path: Path, rel: str, entry: dict, journal_file: Any) -> None:
    """Store one file as the object ``rel`` under ``dest``; journal it once it is there."""
    dest.fs.put_file(str(path), dest.child(rel).path)
    journal_file.write(json.dumps(entry) + "\n")
    journal_file.flush()


class LiveUpload:
    """Uploads the files of a folder that is still being written, each once it is finished.

    :meth:`finished` hands over a file that will not change again (a split bag's finished MCAP
    file); a thread of its own stores it as its own object and journals it, as
    :func:`upload_tree` does, so a later :func:`upload_tree` of the folder (:meth:`finish`, or
    ``edgedrive storage push`` after a kill) skips it. A failed upload (a lost connection) is
    retried, waiting ``retry_s`` and doubling up to ``max_retry_s``, until it goes through; the
    files behind it wait their turn. :meth:`finish` waits for the queue, then uploads the rest
    of the folder (metadata.yaml, the last file) and the manifest.
    """

    def __init__(
        self, local_dir: str | Path, url: str, *, retry_s: float = 0.5, max_retry_s: float = 10.0
    ) -> None:
        self.root = Path(local_dir)
        self.dest = remote(url)
        self.retry_s, self.max_retry_s = retry_s, max_retry_s
        self.handed = 0  # files given to finished()
        self.sent: list[str] = []
        self.bytes = 0
        self.failures = 0  # failed attempts, each retried
        self.last_error = ""
        #: Handed-over files that could not be read (removed under us): rel -> why.
        self.unreadable: dict[str, str] = {}
        self.crash: BaseException | None = None  # what stopped the thread, if anything
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="edgedrive-upload", daemon=True)
        self._journal = _journal_path(self.dest.url)

    def start(self) -> LiveUpload:
        self._journal.parent.mkdir(parents=True, exist_ok=True)
        self._thread.start()
        return self

    def finished(self, path: str | Path) -> None:
        """``path`` (inside the folder) is complete: upload it in the background."""
        self.handed += 1
        self._queue.put(Path(path).relative_to(self.root).as_posix())

    def _run(self) -> None:
        try:
            with self._journal.open("a", encoding="utf-8") as journal_file:
                while (rel := self._queue.get()) is not None:
                    try:
                        self._send(rel, journal_file)
                    finally:
                        self._queue.task_done()
                    if self._stop.is_set():
                        return
                self._queue.task_done()
        except BaseException as err:  # the journal unwritable: finish() says so
            self.crash = err
            log.error("%s: the uploader stopped: %r", self.dest.url, err)

    def _send(self, rel: str, journal_file: Any) -> None:
        """Store one handed-over file, retrying until it goes through or :meth:`stop`."""
        p = self.root / rel
        try:
            st = p.stat()
            entry = {"rel": rel, "size": st.st_size, "sha256": sha256_file(p)}
        except OSError as err:  # removed or unreadable under us: finish() checks it again
            self.unreadable[rel] = f"{type(err).__name__}: {err.strerror or err}"
            log.error("%s: cannot read %s for upload: %s", self.dest.url, p, err)
            return
        entry["mtime_ns"] = st.st_mtime_ns
        wait = self.retry_s
        while not self._stop.is_set():
            try:
                with storage_errors(self.dest.url, "uploading"):
                    _put(self.dest, p, rel, entry, journal_file)
                self.sent.append(rel)
                self.bytes += entry["size"]
                return
            except Exception as err:  # a lost connection, mostly: StorageError
                self.failures += 1
                self.last_error = str(err)
                log.warning("%s: upload of %s failed, retrying in %.1f s", err, rel, wait)
                self._stop.wait(wait)
                wait = min(2 * wait, self.max_retry_s)

    def stop(self, wait_s: float = STOP_WAIT_S) -> None:
        """Stop after the file being stored (the rest stays for ``storage push``); waits at
        most ``wait_s`` for a store that hangs (the thread is a daemon)."""
        self._stop.set()
        self._queue.put(None)
        self._thread.join(wait_s)
        if self._thread.is_alive():
            log.warning("%s: an upload still hangs after %g s; left behind", self.dest.url, wait_s)

    def finish(
        self, timeout_s: float = 120.0, *, stop_wait_s: float = STOP_WAIT_S
    ) -> TransferReport:
        """Wait up to ``timeout_s`` for the handed-over files, then upload the rest of the
        folder and the manifest (:func:`upload_tree`, retried within the same time).
        StorageError when the connection does not come back in time (an upload that hangs is
        given ``stop_wait_s`` more to stop, then left to its daemon thread) or when a
        handed-over file cannot be read: the folder is left as it is, for ``edgedrive storage
        push``, and no manifest is written."""
        deadline = time.monotonic() + timeout_s
        self._queue.put(None)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self._stop.set()
            self._thread.join(stop_wait_s)
            if self._thread.is_alive():
                why = (
                    f"an upload hangs: no answer after {timeout_s:g} s, and it did not stop "
                    f"within {stop_wait_s:g} s more"
                )
            else:
                why = f"uploads still failing after {timeout_s:g} s ({self.last_error})"
            raise StorageError(
                f"{self.dest.url}: {why}; {self.handed - len(self.sent)} of {self.handed} "
                f"finished files not uploaded; the recording is kept in the staging folder "
                f"{self.root}"
            )
        if self.crash is not None:
            raise StorageError(
                f"{self.dest.url}: the uploader stopped ({self.crash!r}); the recording is "
                f"kept in the staging folder {self.root}"
            )
        lost = {rel: why for rel, why in self.unreadable.items() if not (self.root / rel).is_file()}
        if lost:
            names = ", ".join(f"{rel} ({why})" for rel, why in sorted(lost.items()))
            raise StorageError(
                f"{self.dest.url}: {len(lost)} finished file(s) could not be read for upload: "
                f"{names}; nothing more uploaded, no manifest written; the staging folder "
                f"{self.root} is kept"
            )
        wait = self.retry_s
        while True:
            try:
                report = upload_tree(self.root, self.dest.url)
                break
            except StorageError as err:
                self.failures += 1
                if time.monotonic() + wait > deadline:
                    raise StorageError(f"{err} (still failing after {timeout_s:g} s)") from None
                log.warning("%s; retrying in %.1f s", err, wait)
                time.sleep(wait)
                wait = min(2 * wait, self.max_retry_s)
        report.skipped = [r for r in report.skipped if r not in self.sent]
        report.sent = self.sent + report.sent
        report.bytes += self.bytes
        return report


def check_bucket(dest: Remote) -> None:
    """Fail before any work when the bucket is missing or the credentials are refused."""
    if not dest.fs.exists(dest.bucket):
        # s3fs answers False both for a missing bucket and for refused credentials: ask again
        # for an error that says which (PermissionError for the credentials).
        with contextlib.suppress(FileNotFoundError):
            dest.fs.ls(dest.bucket)
        raise FileNotFoundError(f"bucket {dest.bucket} does not exist")


def _remote_size(loc: Remote) -> int | None:
    try:
        return int(loc.fs.info(loc.path)["size"])
    except FileNotFoundError:
        return None


def read_manifest(url: str) -> dict:
    """The upload manifest at ``url``; StorageError when the upload is missing or unfinished."""
    src = remote(url)
    with storage_errors(src.url, "reading the upload manifest"):
        check_bucket(src)
        try:
            raw = src.fs.cat_file(src.child(UPLOAD_MANIFEST).path)
        except FileNotFoundError:
            if src.fs.exists(src.path):
                raise StorageError(
                    f"{src.url}: holds no {UPLOAD_MANIFEST}: the upload is unfinished (rerun "
                    "`edgedrive storage push` to finish it) or was not made by edgedrive"
                ) from None
            raise StorageError(f"{src.url}: no such object or folder") from None
    try:
        data = json.loads(raw)
        files = data["files"]
        if data.get("format") != MANIFEST_FORMAT or not isinstance(files, list):
            raise ValueError("format")
    except (ValueError, KeyError, TypeError):
        raise StorageError(
            f"{src.url}/{UPLOAD_MANIFEST}: not an edgedrive upload manifest"
        ) from None
    for i, entry in enumerate(files):
        why = _bad_entry(entry)
        if why:
            name = entry.get("rel") if isinstance(entry, dict) else None
            raise StorageError(
                f"{src.url}/{UPLOAD_MANIFEST}: file entry {i}"
                f"{f' ({name!r})' if isinstance(name, str) else ''}: {why}; the manifest is "
                "damaged or not edgedrive's: push the folder again"
            )
    return data


def _bad_entry(entry: Any) -> str | None:
    """Why a manifest file entry is unusable (None when it is fine): it needs ``rel`` (a
    string), ``size`` (an integer >= 0) and ``sha256`` (64 hex digits)."""
    if not isinstance(entry, dict):
        return f"expected an object with rel, size and sha256, got {type(entry).__name__}"
    if not isinstance(entry.get("rel"), str) or not entry["rel"]:
        return "no rel (the file's path, a string)"
    size = entry.get("size")
    if isinstance(size, bool) or not isinstance(size, int) or size < 0:
        return f"size must be an integer >= 0, got {size!r}"
    digest = entry.get("sha256")
    if "sha256" not in entry:
        return "no sha256 (expected 64 hex digits)"
    if not isinstance(digest, str) or re.fullmatch(r"[0-9a-f]{64}", digest) is None:
        return f"sha256 must be 64 hex digits, got {str(digest)[:80]!r}"
    return None


def download_tree(url: str, local_dir: str | Path) -> TransferReport:
    """Download the finished upload at ``url`` into the new folder ``local_dir``, every file
    checked against the manifest's SHA-256. Written into a temporary sibling and renamed at
    the end: a failure leaves no partial folder."""
    src = remote(url)
    t0 = time.perf_counter()
    report = TransferReport(src.url)
    manifest = read_manifest(src.url)
    out = Path(local_dir)
    if out.exists():
        raise StorageError(f"{out}: already exists; download into a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    work = out.parent / f".{out.name}.partial-{secrets.token_hex(4)}"
    work.mkdir()
    try:
        with storage_errors(src.url, "downloading"):
            for entry in manifest["files"]:
                rel = str(entry["rel"])
                target = _inside(work, rel, src.url)
                target.parent.mkdir(parents=True, exist_ok=True)
                src.fs.get_file(src.child(rel).path, str(target))
                if sha256_file(target) != entry["sha256"]:
                    raise StorageError(
                        f"{src.url}/{rel}: its SHA-256 differs from the upload manifest's (the "
                        "object changed or is damaged); upload it again"
                    )
                report.sent.append(rel)
                report.bytes += target.stat().st_size
        os.rename(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    report.seconds = time.perf_counter() - t0
    return report


def _inside(root: Path, rel: str, url: str) -> Path:
    from pathlib import PurePosixPath

    pp = PurePosixPath(rel)
    if pp.is_absolute() or ".." in pp.parts or not pp.parts:
        raise StorageError(f"{url}/{UPLOAD_MANIFEST}: {rel!r} is not a path inside the folder")
    return root.joinpath(*pp.parts)
