"""Datasets in a bucket: immutable shards, each committed by a small commit object.

Layout under a dataset URL::

    shards/<writer>-<sha16>.tar     one dataset folder (dataset.json, samples.jsonl, images/)
    commits/<writer>-<sha16>.json   {"shard", "sha256", "bytes", "samples", "task", ...}

A writer (one machine, one episode, one ``dataset build``) uploads its shard under a name no
other writer uses, and only then writes its commit. Readers take the shards the commits name,
so a half-written or abandoned shard never shows up in the dataset; two writers never write
the same object, so no locking is needed. :func:`open_dataset` fetches the shards through the
content-hash cache and gives a local dataset folder (several shards are merged into one,
image files copied byte for byte).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
import shutil
import socket
import tarfile
import tempfile
import time
from pathlib import Path

from edgedrive.storage.cache import ContentCache
from edgedrive.storage.transfer import sha256_file
from edgedrive.storage.urls import StorageError, remote, storage_errors

SHARDS_DIR = "shards"
COMMITS_DIR = "commits"
COMMIT_FORMAT = "edgedrive-shard-commit"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def default_writer_id() -> str:
    """A writer name unique to this process: host, process id and a random token."""
    host = _UNSAFE.sub("_", socket.gethostname())[:40] or "host"
    return f"{host}-{os.getpid()}-{secrets.token_hex(3)}"


def _tar_folder(folder: Path, out: Path) -> None:
    with tarfile.open(out, "w", format=tarfile.PAX_FORMAT) as tar:
        for p in sorted(folder.rglob("*")):
            if p.is_symlink():
                raise StorageError(f"{p}: a symbolic link; a shard holds regular files only")
            info = tar.gettarinfo(str(p), arcname=p.relative_to(folder).as_posix())
            info.mtime, info.uid, info.gid, info.uname, info.gname = 0, 0, 0, "", ""
            if p.is_file():
                with p.open("rb") as f:
                    tar.addfile(info, f)
            else:
                tar.addfile(info)


def write_shard(dataset_dir: str | Path, url: str, writer: str | None = None) -> dict:
    """Upload the local dataset folder ``dataset_dir`` as one shard of the dataset at ``url``
    and commit it; returns the commit. Nothing is committed when the upload fails."""
    from edgedrive.data.dataset import Dataset

    ds = Dataset.open(dataset_dir)
    dest = remote(url)
    writer = _UNSAFE.sub("_", writer or default_writer_id())
    with tempfile.TemporaryDirectory(prefix="edgedrive-shard-") as tmp:
        tar_path = Path(tmp) / "shard.tar"
        _tar_folder(Path(dataset_dir), tar_path)
        digest = sha256_file(tar_path)
        name = f"{writer}-{digest[:16]}"
        commit = {
            "format": COMMIT_FORMAT,
            "version": 1,
            "shard": f"{SHARDS_DIR}/{name}.tar",
            "sha256": digest,
            "bytes": tar_path.stat().st_size,
            "samples": len(ds.all_samples),
            "task": ds.task.value,
            "writer": writer,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        with storage_errors(dest.url, "writing a dataset shard"):
            from edgedrive.storage.transfer import check_bucket

            check_bucket(dest)
            dest.fs.put_file(str(tar_path), dest.child(commit["shard"]).path)
            # The commit last: until it exists, readers do not see the shard.
            dest.fs.pipe_file(
                dest.child(f"{COMMITS_DIR}/{name}.json").path,
                (json.dumps(commit, indent=1) + "\n").encode(),
            )
    return commit


def read_commits(url: str) -> list[dict]:
    """The dataset's commits, sorted by shard name; StorageError when there are none."""
    src = remote(url)
    with storage_errors(src.url, "reading the dataset"):
        from edgedrive.storage.transfer import check_bucket

        check_bucket(src)
        try:
            names = sorted(src.fs.ls(src.child(COMMITS_DIR).path, detail=False))
        except FileNotFoundError:
            names = []
        names = [n for n in names if n.endswith(".json")]
        if not names:
            raise StorageError(
                f"{src.url}: no dataset here (no {COMMITS_DIR}/*.json); write one with "
                f"`edgedrive dataset build BAGS --out {src.url}`"
            )
        commits = []
        for n in names:
            raw = src.fs.cat_file(n)
            try:
                c = json.loads(raw)
                if c.get("format") != COMMIT_FORMAT:
                    raise ValueError
                c["shard"], c["sha256"] = str(c["shard"]), str(c["sha256"])
            except (ValueError, KeyError, TypeError, AttributeError):
                raise StorageError(f"{src.fs.unstrip_protocol(n)}: not a shard commit") from None
            if not c["shard"].startswith(f"{SHARDS_DIR}/") or ".." in c["shard"]:
                raise StorageError(f"{src.fs.unstrip_protocol(n)}: shard: not under {SHARDS_DIR}/")
            commits.append(c)
    return sorted(commits, key=lambda c: c["shard"])


def _extract(tar_path: Path, out: Path, where: str) -> None:
    """Unpack a shard that holds only plain files and folders below its root; anything else
    (a link, a device, an absolute or ``..`` path: a damaged or hostile shard) is a
    StorageError naming ``where`` and the member, before anything is written."""
    try:
        with tarfile.open(tar_path, "r") as tar:
            for m in tar.getmembers():
                parts = Path(m.name).parts
                if m.name.startswith("/") or ".." in parts:
                    raise StorageError(f"{where}: shard member {m.name!r} points outside it")
                if not (m.isfile() or m.isdir()):
                    kind = "a link" if m.issym() or m.islnk() else "not a plain file"
                    raise StorageError(
                        f"{where}: shard member {m.name!r} is {kind}; a shard holds only files"
                    )
            tar.extractall(out, filter="data")  # and the standard library's checks as well
    except tarfile.TarError as err:
        raise StorageError(f"{where}: not a readable shard ({err})") from None


def open_dataset(url: str, cache: ContentCache | None = None) -> Path:
    """A local dataset folder with every committed shard of the dataset at ``url``.

    Shards come through the content-hash cache (a shard already there is not downloaded
    again); the folder is built once per set of shards, in a temporary sibling renamed at the
    end, so a failure leaves nothing that looks like a dataset.
    """
    cache = cache or ContentCache()
    src = remote(url)
    commits = read_commits(src.url)
    key = hashlib.sha256("".join(c["sha256"] for c in commits).encode()).hexdigest()[:24]
    out = cache.root / "datasets" / key
    if (out / "dataset.json").is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    work = out.parent / f".{key}.partial-{secrets.token_hex(4)}"
    try:
        parts = []
        for i, c in enumerate(commits):
            tar_path = cache.get(src.child(c["shard"]), c["sha256"])
            part = work / f"shard{i}"
            part.mkdir(parents=True)
            _extract(tar_path, part, src.child(c["shard"]).url)
            parts.append(part)
        if len(parts) == 1:
            os.rename(parts[0], out)
        else:
            merge_datasets(parts, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def merge_datasets(parts: list[Path], out: Path) -> Path:
    """One dataset at ``out`` from several of one task, image files copied byte for byte and
    every session keeping its split. Sample ids must be unique across the parts."""
    from edgedrive.data.dataset import Dataset, DatasetWriter

    sets = [Dataset.open(p) for p in parts]
    tasks = {d.task for d in sets}
    if len(tasks) != 1:
        raise StorageError(f"{out}: shards of different tasks ({sorted(t.value for t in tasks)})")
    splits: dict[str, str] = {}
    for d in sets:
        for session, split in d.sessions().items():
            if splits.setdefault(session, split) != split:
                raise StorageError(
                    f"session {session!r} has split {split} in one shard, "
                    f"{splits[session]} in another"
                )
    first = sets[0]
    # Frames excluded with `dataset exclude` stay out of the merged dataset too.
    with DatasetWriter(
        out,
        first.task,
        classes=first.classes or None,
        split_overrides=splits,
        created_by="edgedrive.storage.shards.merge_datasets",
    ) as w:
        for d in sets:
            for s in d:
                size = (s.width, s.height) if s.width and s.height else None
                w.add_file(d.image_path(s), s.label, s.session, s.provenance,
                           sample_id=s.id, size=size)  # fmt: skip
    return out
