"""The labelling app's store: an append-only label log from which a dataset folder is kept.

A labelling session writes into one dataset folder (``--out``)::

    <out>/labels.jsonl      the log: one JSON object per save, appended, flushed and fsynced
    <out>/images/<session>/<id>.jpg   each image written once, before its first log line
    <out>/samples.jsonl     rewritten atomically (temporary file, fsync, rename) after each save
    <out>/dataset.json      likewise; together with samples.jsonl a version-1 dataset
    <out>/.edgedrive-output.json      the output marker (edgedrive.outputs)

The log is the truth; ``samples.jsonl`` and ``dataset.json`` are rebuilt from it, so a server
killed between the two still leaves every confirmed label in the log and the next start
rebuilds the dataset. Each item has a revision number: a save names the revision it was made
on, and one made on a stale revision (another tab saved in between) is refused with
:class:`ConflictError`, never applied over the other save.

Statuses: ``labelled`` (in the dataset), ``no_line`` (point mode: no line in view) and
``skipped`` are kept in the log; only ``labelled`` items are dataset samples, the others are
counted in ``dataset.json``'s ``labelling`` entry. ``unlabelled`` is what an undo of an item's
first save returns to.
"""

from __future__ import annotations

import fcntl
import json
import os
import threading
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgedrive import __version__
from edgedrive.compat import UTC
from edgedrive.data.dataset import (
    DEFAULT_JPEG_QUALITY,
    DEFAULT_SALT,
    FORMAT_NAME,
    FORMAT_VERSION,
    HEADER_FILE,
    IMAGE_PATH_TEMPLATE,
    IMAGES_DIR,
    LINE_IMAGE_SIZE,
    SAMPLES_FILE,
    SPLITS,
    LabelError,
    Provenance,
    Task,
    check_label,
    default_sign_classes,
    load_json,
    safe_name,
    split_for_session,
)
from edgedrive.errors import UserError
from edgedrive.outputs import MARKER_FILE, OutputDirError, check_output_dir, write_marker

LOG_FILE = "labels.jsonl"
MARKER_EVERY = 100  # saves between rewrites of the output marker (it walks every image)
STATUSES: tuple[str, ...] = ("labelled", "no_line", "skipped", "unlabelled")
# Provenance keys the store writes; a caller's provenance may not override them.
_OWN_KEYS = ("labelled_by", "labelled_at", "verified", "model", "revision", "status")


# A label record's fields: name -> (types, what is expected, required).
_RECORD_FIELDS: dict[str, tuple[tuple[type, ...], str, bool]] = {
    "key": ((str,), "the item's key, a non-empty string", True),
    "rev": ((int,), "the revision, an integer >= 1", True),
    "status": ((str,), f"one of {', '.join(STATUSES)}", True),
    "label": ((dict, type(None)), "a JSON object or null", False),
    "id": ((str,), "the sample id, a string", False),
    "image": ((str,), "the image path, a string", False),
    "session": ((str,), "the session, a string", False),
    "width": ((int,), "the image width in px, an integer >= 0", False),
    "height": ((int,), "the image height in px, an integer >= 0", False),
    "provenance": ((dict, type(None)), "a JSON object or null", False),
    "at": ((str,), "a time, a string", False),
    "undo": ((bool,), "true or false", False),
}


def _check_record(rec: Mapping[str, Any], where: str) -> None:
    """UserError naming ``where`` (file:line) and the first field of a label record that is
    missing or of the wrong type or range (a log edited by hand)."""
    for name, (types, want, required) in _RECORD_FIELDS.items():
        if name not in rec:
            if required:
                raise UserError(f"{where}: field {name!r} is missing: expected {want}")
            continue
        v = rec[name]
        ok = isinstance(v, types) and not (isinstance(v, bool) and bool not in types)
        if ok and name == "rev":
            ok = v >= 1
        elif ok and name in ("width", "height"):
            ok = v >= 0
        elif ok and name == "key":
            ok = bool(v)
        elif ok and name == "status":
            ok = v in STATUSES
        if not ok:
            raise UserError(f"{where}: field {name!r}: expected {want}, got {str(v)[:80]!r}")
    if rec["status"] == "labelled" and not isinstance(rec.get("label"), dict):
        raise UserError(f"{where}: field 'label': a labelled item needs a label (a JSON object)")


class ConflictError(UserError):
    """A save made on a stale revision of an item (another tab saved it in between)."""

    def __init__(self, key: str, expected: int, current: LabelState) -> None:
        super().__init__(
            f"item {key!r} was saved elsewhere meanwhile: this save was made on revision "
            f"{expected}, the item is at revision {current.rev}"
        )
        self.key = key
        self.current = current


@dataclass(slots=True)
class LabelState:
    """The current label of one source item (its last log record)."""

    key: str
    rev: int = 0
    status: str = "unlabelled"
    label: dict[str, Any] | None = None
    sample_id: str = ""
    image: str = ""
    session: str = ""
    width: int = 0
    height: int = 0
    provenance: dict[str, Any] = field(default_factory=dict)
    at: str = ""

    def public(self) -> dict[str, Any]:
        """What the page is told about the item."""
        return {
            "rev": self.rev,
            "status": self.status,
            "label": self.label,
            "id": self.sample_id,
            "labelled_by": self.provenance.get("labelled_by"),
            "verified": bool(self.provenance.get("verified", False)),
            "at": self.at,
        }


_UNSEEN = LabelState(key="")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _replace(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary sibling and rename it over ``path`` (readers see the old
    file or the new one, never a part)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class LabelStore:
    """Labels of one session's items, saved one by one into a dataset folder ``out``.

    ``task`` is ``line`` (960x224 crop images, points in crop px) or ``boxes`` (whole images,
    boxes in image px). Reopening a folder that holds a log continues it (same task and
    classes, else :class:`UserError`); a folder holding anything else is refused as every
    edgedrive output is (:func:`edgedrive.outputs.check_output_dir`). ``split_overrides``
    pins sessions to a split; the others are split by the session hash (docs/dataset-format.md),
    except that once a session is pinned to val, every unpinned one is train (as ``dataset
    build --val-session`` does: left to the hash, the only other session could land in val too).
    Thread-safe: the server calls it from its worker threads.
    """

    def __init__(
        self,
        out: str | Path,
        task: Task | str,
        *,
        classes: Sequence[str] | None = None,
        sources: Sequence[str | Path] = (),
        val_fraction: float = 0.1,
        split_overrides: Mapping[str, str] | None = None,
        jpeg_quality: int = DEFAULT_JPEG_QUALITY,
        created_by: str | None = None,
        fsync: bool = True,
    ) -> None:
        self.task = Task.parse(task)
        if self.task is Task.DRIVE:
            raise UserError("the labelling app labels line points or boxes, not drive commands")
        self.classes = (
            (list(classes) if classes is not None else default_sign_classes())
            if self.task is Task.BOXES
            else []
        )
        self.root = Path(out)
        self.val_fraction = val_fraction
        self.overrides = dict(split_overrides or {})
        for s, sp in self.overrides.items():
            if sp not in SPLITS:
                raise UserError(f"split of session {s!r}: expected one of {SPLITS}, got {sp!r}")
        self.jpeg_quality = jpeg_quality
        self.created_by = created_by or f"edgedrive {__version__} label"
        self.fsync = fsync
        self._lock = threading.RLock()
        self.states: dict[str, LabelState] = {}
        self._history: dict[str, list[LabelState]] = {}
        self._ids: dict[str, str] = {}  # sample id -> key
        self.log_lines = 0
        self.torn_tail: bytes | None = None  # a last log line cut short by a crash, dropped
        self._saves_since_marker = 0
        self._open(sources)

    # -- opening ------------------------------------------------------------------------------

    def _lock_folder(self) -> None:
        """One server per folder: revisions are checked in this process, so a second process
        on the same --out could not see the first one's saves. An advisory lock on the log
        refuses it (released when this process ends, however it ends)."""
        self._lock_file = (self.root / LOG_FILE).open("ab")
        try:
            fcntl.flock(self._lock_file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock_file.close()
            raise UserError(
                f"{self.root}: another `edgedrive label` is writing this folder; open its page "
                "in another tab instead (two tabs of one server are checked against each other)"
            ) from None

    def close(self) -> None:
        """Bring the output marker up to date and release the folder (the process ending
        releases it too)."""
        f = getattr(self, "_lock_file", None)
        if f is not None and not f.closed:
            with self._lock:
                self._materialize(force_marker=True)
            f.close()

    def _open(self, sources: Sequence[str | Path]) -> None:
        log = self.root / LOG_FILE
        if log.is_file() and not log.is_symlink():
            self._check_own(sources)
            self._lock_folder()
            self._replay(log)
            self._tidy()
        else:
            check_output_dir(self.root, sources=sources)
            self.root.mkdir(parents=True, exist_ok=True)
            (self.root / IMAGES_DIR).mkdir(exist_ok=True)
            with self._log_handle("x") as f:  # a header line: what this log labels
                head = {"op": "start", "task": self.task.value, "classes": self.classes}
                f.write((json.dumps(head) + "\n").encode("utf-8"))
                self._sync(f)
            self.log_lines = 1
            self._lock_folder()
        self._materialize(force_marker=True)

    def _listing(self, root: Path) -> tuple[set[str], set[str]] | None:
        """What a session of this store may have left (its marker may lag behind a kill):
        the log, the dataset files, their temporary copies and everything under images/."""
        files = {LOG_FILE, HEADER_FILE, SAMPLES_FILE, MARKER_FILE}
        files |= {f".{n}.tmp" for n in (HEADER_FILE, SAMPLES_FILE)}
        files.add(MARKER_FILE + ".tmp")
        dirs = {IMAGES_DIR}
        for base, ds, fs in os.walk(root / IMAGES_DIR):
            rel = Path(base).relative_to(root).as_posix()
            dirs.add(rel)
            files.update(f"{rel}/{f}" for f in fs)
            dirs.update(f"{rel}/{d}" for d in ds)
        return files, dirs

    def _check_own(self, sources: Sequence[str | Path]) -> None:
        """A folder with a label log is continued when it holds nothing but this store's files
        (its marker may lag behind a kill, so the marker alone cannot say) and overlaps no
        source."""
        r = self.root.resolve()
        for src in sources:
            s = Path(src).resolve()
            if r == s or s in r.parents or r in s.parents:
                raise OutputDirError(f"--out {self.root}: overlaps the source {src}")
        listed = self._listing(self.root)
        assert listed is not None
        foreign = []
        for base, ds, fs in os.walk(self.root):
            for n in [*ds, *fs]:
                p = Path(base, n)
                rel = p.relative_to(self.root).as_posix()
                if p.is_symlink() or rel not in listed[0] | listed[1]:
                    foreign.append(rel)
        if foreign:
            raise OutputDirError(
                f"--out {self.root}: holds files the label app did not write "
                f"({', '.join(sorted(foreign)[:5])}); move them away or choose another --out"
            )

    def _tidy(self) -> None:
        """Remove what a killed session left half-done: temporary files, and images written
        just before the kill whose log line never came (that save was never confirmed)."""
        for base, _, fs in os.walk(self.root):
            for f in fs:
                if f.endswith(".tmp"):
                    Path(base, f).unlink()
        named = {s.image for h in self._history.values() for s in h if s.image}
        for base, _, fs in os.walk(self.root / IMAGES_DIR):
            for f in fs:
                rel = Path(base, f).relative_to(self.root).as_posix()
                if rel not in named:
                    Path(base, f).unlink()

    def _replay(self, log: Path) -> None:
        data = log.read_bytes()
        lines = data.split(b"\n")
        good = len(data)
        for n, raw in enumerate(lines, start=1):
            if not raw.strip():
                continue
            try:
                rec = load_json(raw.decode("utf-8"))
            except ValueError as err:
                if n == len(lines):
                    # A torn last line: the process died inside its write, before the fsync
                    # returned, so that save was never confirmed to the page. Cut it off, or
                    # the next record would be glued to it.
                    self.torn_tail = raw
                    good = len(data) - len(raw)
                    continue
                raise UserError(f"{log}:{n}: not valid JSON: {err}") from None
            self._apply_record(rec, f"{log}:{n}")
            self.log_lines += 1
        if self.log_lines == 0:
            raise UserError(f"{log}: empty; remove it or choose another --out")
        if good != len(data) or not data.endswith(b"\n"):
            with log.open("r+b") as f:
                f.truncate(good)
                if good and not data[:good].endswith(b"\n"):
                    f.seek(0, os.SEEK_END)
                    f.write(b"\n")
                self._sync(f)

    def _apply_record(self, rec: Any, where: str) -> None:
        if not isinstance(rec, dict):
            raise UserError(f"{where}: expected a JSON object")
        if rec.get("op") == "start":
            if rec.get("task") != self.task.value:
                raise UserError(
                    f"{where}: this folder labels task {rec.get('task')!r}, not "
                    f"{self.task.value!r}; choose another --out or the matching --mode"
                )
            if self.task is Task.BOXES and rec.get("classes") != self.classes:
                raise UserError(f"{where}: classes {rec.get('classes')} differ from {self.classes}")
            return
        if rec.get("op") != "label":
            raise UserError(f"{where}: op: expected 'start' or 'label', got {rec.get('op')!r}")
        _check_record(rec, where)
        if rec["status"] == "labelled":
            size = (rec.get("width", 0), rec.get("height", 0))
            try:
                check_label(
                    self.task, rec["label"], size if all(size) else None,
                    len(self.classes) or None, source="label",
                )  # fmt: skip
            except LabelError as err:
                raise UserError(f"{where}: field 'label': {err}") from None
        st = LabelState(
            key=rec["key"],
            rev=rec["rev"],
            status=rec["status"],
            label=rec.get("label"),
            sample_id=rec.get("id", ""),
            image=rec.get("image", ""),
            session=rec.get("session", ""),
            width=rec.get("width", 0),
            height=rec.get("height", 0),
            provenance=dict(rec.get("provenance") or {}),
            at=rec.get("at", ""),
        )
        if rec.get("undo"):
            self._drop_undone(st.key)
        self._set(st)

    def _drop_undone(self, key: str) -> None:
        """Undo walks back: the undone state and the one it restores leave the history (the
        restored copy is appended as the new revision), so a second undo goes further back."""
        hist = self._history.get(key, [])
        del hist[-2:]

    def _set(self, st: LabelState) -> None:
        self._history.setdefault(st.key, []).append(st)
        self.states[st.key] = st
        if st.sample_id:
            self._ids[st.sample_id] = st.key

    # -- public -------------------------------------------------------------------------------

    def state(self, key: str) -> LabelState:
        with self._lock:
            return self.states.get(key) or LabelState(key=key)

    def split_of(self, session: str) -> str:
        if session in self.overrides:
            return self.overrides[session]
        if "val" in self.overrides.values():
            return "train"
        return split_for_session(session, self.val_fraction, 0.0, DEFAULT_SALT)

    def save(
        self,
        key: str,
        base_rev: int,
        status: str,
        label: Mapping[str, Any] | None,
        *,
        image: np.ndarray | None,
        session: str,
        provenance: Mapping[str, Any] | None = None,
        labelled_by: str = "human",
        verified: bool = False,
        model: str | None = None,
    ) -> LabelState:
        """Save one item's label; returns its new state (written and synced when it returns).

        ``base_rev`` is the revision the page showed; a different current revision raises
        :class:`ConflictError`. ``image`` is the dataset image (BGR uint8: the 960x224 crop for
        the line task), written once at the item's first save; may be None after that.
        ``label`` is checked against the task (:class:`LabelError`); statuses other than
        ``labelled`` carry no label.
        """
        if status not in STATUSES:
            raise UserError(f"status: expected one of {STATUSES}, got {status!r}")
        if status == "no_line" and self.task is not Task.LINE:
            raise UserError("status no_line is for the line task only")
        with self._lock:
            cur = self.state(key)
            if base_rev != cur.rev:
                raise ConflictError(key, base_rev, cur)
            sid, rel, size = cur.sample_id, cur.image, (cur.width, cur.height)
            new_image = not rel or not (self.root / rel).is_file()
            if new_image:
                if image is None:
                    raise UserError(f"item {key!r}: its image is needed at its first save")
                size = self._image_size(image)
            # Everything is checked before the image is written: a refused save leaves no
            # image that no log line names.
            norm: dict[str, Any] | None = None
            if status == "labelled":
                if label is None:
                    raise LabelError("label: a labelled item needs a label")
                norm = check_label(
                    self.task, label, size, len(self.classes) or None, source="label"
                )
            prov = {k: v for k, v in dict(provenance or {}).items() if k not in _OWN_KEYS}
            prov.update(labelled_by=labelled_by, labelled_at=_now(), verified=bool(verified))
            if model:
                prov["model"] = model
            try:
                prov = Provenance.model_validate(prov).model_dump()
                json.dumps(prov, allow_nan=False)
            except (ValueError, TypeError) as err:
                raise UserError(f"provenance is not valid JSON data: {err}") from None
            if new_image:
                sid, rel, size = self._write_image(key, session, image)
            st = LabelState(
                key=key,
                rev=cur.rev + 1,
                status=status,
                label=norm,
                sample_id=sid,
                image=rel,
                session=session,
                width=size[0],
                height=size[1],
                provenance=prov,
                at=prov["labelled_at"],
            )
            self._append(st)
            self._set(st)
            self._materialize()
            return st

    def undo(self, key: str, base_rev: int) -> LabelState:
        """Take back an item's last save: its previous state is saved again as a new revision
        (the log keeps both). Raises :class:`ConflictError` on a stale ``base_rev``."""
        with self._lock:
            cur = self.state(key)
            if base_rev != cur.rev:
                raise ConflictError(key, base_rev, cur)
            if cur.rev == 0:
                raise UserError(f"item {key!r} has nothing to undo")
            # The state the last save replaced: the history's entries are per revision.
            hist = self._history[key]
            prev = hist[-2] if len(hist) >= 2 else LabelState(key=key)
            st = LabelState(
                key=key,
                rev=cur.rev + 1,
                status=prev.status,
                label=prev.label,
                sample_id=cur.sample_id,
                image=cur.image,
                session=cur.session,
                width=cur.width,
                height=cur.height,
                provenance={**prev.provenance, "undo_of": cur.rev},
                at=_now(),
            )
            self._drop_undone(key)
            self._append(st, undo=True)
            self._set(st)
            self._materialize()
            return st

    def counts(self, keys: Iterable[str] | None = None) -> dict[str, int]:
        """Items by status. With ``keys`` (the source's items), ``unlabelled`` counts those of
        them with no label yet, never saved or undone back; without, only the undone ones the
        log knows of (the store does not know which items the source has)."""
        with self._lock:
            c = Counter(s.status for s in self.states.values())
            out = {s: c.get(s, 0) for s in STATUSES}
            if keys is not None:
                out["unlabelled"] = sum(
                    1 for k in set(keys) if self.states.get(k, _UNSEEN).status == "unlabelled"
                )
            return out

    # -- writing ------------------------------------------------------------------------------

    def _log_handle(self, mode: str) -> Any:
        return (self.root / LOG_FILE).open(mode + "b")

    def _sync(self, f: Any) -> None:
        f.flush()
        if self.fsync:
            os.fsync(f.fileno())

    def _append(self, st: LabelState, *, undo: bool = False) -> None:
        rec = {
            "op": "label",
            "key": st.key,
            "rev": st.rev,
            "status": st.status,
            "label": st.label,
            "id": st.sample_id,
            "image": st.image,
            "session": st.session,
            "width": st.width,
            "height": st.height,
            "provenance": st.provenance,
            "at": st.at,
        }
        if undo:
            rec["undo"] = True
        line = (json.dumps(rec, allow_nan=False) + "\n").encode("utf-8")
        with (self.root / LOG_FILE).open("ab") as f:
            f.write(line)  # one write of one line: a crash leaves at most a torn last line
            self._sync(f)
        self.log_lines += 1

    def _image_size(self, image: Any) -> tuple[int, int]:
        """(width, height) px of an image the store can write; UserError otherwise."""
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3:
            raise UserError("image: expected a BGR uint8 HxWx3 array")
        size = (int(image.shape[1]), int(image.shape[0]))
        if self.task is Task.LINE and size != LINE_IMAGE_SIZE:
            raise UserError(
                f"line-task images are the {LINE_IMAGE_SIZE[0]}x{LINE_IMAGE_SIZE[1]} crop; "
                f"got {size[0]}x{size[1]}"
            )
        return size

    def _write_image(
        self, key: str, session: str, image: np.ndarray
    ) -> tuple[str, str, tuple[int, int]]:
        size = self._image_size(image)
        slug = safe_name(session)
        n = sum(1 for s in self.states.values() if s.session == session and s.sample_id)
        sid = f"{slug}-{n:06d}"
        while sid in self._ids:
            n += 1
            sid = f"{slug}-{n:06d}"
        self._ids[sid] = key
        rel = IMAGE_PATH_TEMPLATE.format(session_dir=slug, id=sid, ext=".jpg")
        ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality])
        if not ok:
            raise UserError(f"item {key!r}: OpenCV could not encode its image")
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        # Written in place, not renamed: until its log line is synced no save names it, and a
        # killed session's half-written image is removed on the next start (_tidy).
        with path.open("wb") as f:
            f.write(buf.tobytes())
            self._sync(f)
        if self.fsync:
            _fsync_dir(path.parent)  # the new name itself must survive a power cut
        return sid, rel, size

    def _materialize(self, force_marker: bool = False) -> None:
        """Rewrite samples.jsonl and dataset.json from the current states (atomic renames)."""
        lines: list[str] = []
        splits: Counter[str] = Counter()
        sessions: dict[str, str] = {}
        sizes: set[tuple[int, int]] = set()
        for st in self.states.values():
            if st.status != "labelled" or st.label is None:
                continue
            split = sessions.setdefault(st.session, self.split_of(st.session))
            splits[split] += 1
            sizes.add((st.width, st.height))
            prov = {**st.provenance, "revision": st.rev, "label_key": st.key}
            rec = {
                "id": st.sample_id,
                "image": st.image,
                "session": st.session,
                "split": split,
                "provenance": prov,
                "label": st.label,
                "width": st.width,
                "height": st.height,
            }
            lines.append(json.dumps(rec, allow_nan=False))
        size: tuple[int, int] | None = next(iter(sizes)) if len(sizes) == 1 else None
        if self.task is Task.LINE:
            size = LINE_IMAGE_SIZE
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "task": self.task.value,
            "classes": self.classes,
            "image_size": list(size) if size else None,
            "created_by": self.created_by,
            "notes": f"labelled with `edgedrive label`; the label log is {LOG_FILE}",
            "counts": {
                "samples": len(lines),
                "sessions": len(sessions),
                **{s: splits.get(s, 0) for s in SPLITS},
            },
            "split": {
                "method": "session-sha256",
                "salt": DEFAULT_SALT,
                "val_fraction": self.val_fraction,
                "test_fraction": 0.0,
                "overrides": self.overrides,
            },
            "jpeg_quality": self.jpeg_quality,
            "labelling": self.counts(),
        }
        # Renamed into place but not synced: the synced log is the truth, and every start
        # rebuilds these two from it (what a power cut could cost them, a process kill cannot).
        _replace(self.root / SAMPLES_FILE, "".join(x + "\n" for x in lines).encode("utf-8"))
        _replace(self.root / HEADER_FILE, (json.dumps(header, indent=2) + "\n").encode("utf-8"))
        self._saves_since_marker += 1
        if self._saves_since_marker >= MARKER_EVERY or force_marker:
            # The marker lists every file (a walk of images/): kept up to date every
            # MARKER_EVERY saves and at close; a reopen does not need it (_check_own).
            write_marker(self.root, self.created_by)
            self._saves_since_marker = 0
