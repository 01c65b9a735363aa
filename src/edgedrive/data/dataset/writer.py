"""The dataset writer: images under images/<session>/, one index line per sample, then the header."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any, Literal

import cv2
import numpy as np
from pydantic import ValidationError

from edgedrive import __version__
from edgedrive.data.dataset.images import _as_bgr, probe_image
from edgedrive.data.dataset.paths import UnsafePathError, safe_name
from edgedrive.data.dataset.schema import (
    _DATASET_ENTRIES,
    DEFAULT_JPEG_QUALITY,
    DEFAULT_SALT,
    FORMAT_NAME,
    FORMAT_VERSION,
    HEADER_FILE,
    IMAGE_EXTENSIONS,
    IMAGE_PATH_TEMPLATE,
    IMAGES_DIR,
    LINE_IMAGE_SIZE,
    SAMPLES_FILE,
    SPLITS,
    DuplicateIdError,
    Provenance,
    Task,
    check_label,
    default_sign_classes,
    load_json,
)
from edgedrive.data.dataset.splits import _check_fractions, split_for_session
from edgedrive.errors import UserError
from edgedrive.outputs import ExistingOutput, OutputSwap


def dataset_listing(root: str | Path) -> tuple[set[str], set[str]] | None:
    """(files, folders) of a dataset written before output markers existed, from its own
    index: dataset.json, samples.jsonl (or the .partial of an unfinished one) and the images
    they name; None when ``root`` holds no dataset. Anything else in ``root`` is foreign."""
    base = Path(root)
    files = {n for n in _DATASET_ENTRIES if n != IMAGES_DIR and (base / n).is_file()}
    if not files:
        return None
    dirs = {IMAGES_DIR}
    for index in (SAMPLES_FILE, SAMPLES_FILE + ".partial"):
        if index not in files:
            continue
        with (base / index).open(encoding="utf-8", errors="replace") as f:
            for line in f:
                try:
                    rel = load_json(line).get("image")
                except (ValueError, AttributeError):
                    continue  # an unreadable line names no file
                if not isinstance(rel, str):
                    continue
                pp = PurePosixPath(rel)
                if pp.is_absolute() or ".." in pp.parts or len(pp.parts) < 2:
                    continue
                files.add(pp.as_posix())
                dirs.update(p.as_posix() for p in pp.parents if p.parts)
    return files, dirs


class DatasetWriter:
    """Writes a version-1 dataset: images under images/<session>/, one index line per sample.

    Each session's split is fixed on its first sample by :func:`split_for_session` (or
    ``split_overrides``). ``image_size`` (width, height px), if given, is enforced for every
    image; the line task always requires the 960x224 crop. Nothing is dropped: a bad label or
    image raises (:class:`LabelError`, :class:`DuplicateIdError`, ``ValueError``) and the caller
    counts it. Everything is written into a hidden sibling folder of ``out_dir``; ``close()``
    writes dataset.json and moves the dataset in, ``abort()`` (or an exception inside a ``with``
    block) deletes it, leaving ``out_dir`` as it was. ``sources`` (the folders or files read)
    may not overlap ``out_dir``; ``overwrite`` replaces only an earlier dataset, never
    foreign files (:func:`edgedrive.outputs.check_output_dir`).
    """

    def __init__(
        self,
        out_dir: str | Path,
        task: Task | str,
        classes: Sequence[str] | None = None,
        image_size: tuple[int, int] | None = None,
        val_fraction: float = 0.1,
        test_fraction: float = 0.0,
        salt: str = DEFAULT_SALT,
        *,
        jpeg_quality: int = DEFAULT_JPEG_QUALITY,
        image_format: Literal["jpg", "png"] = "jpg",
        split_overrides: Mapping[str, str] | None = None,
        overwrite: bool = False,
        created_by: str | None = None,
        notes: str = "",
        sources: Sequence[str | Path] = (),
    ) -> None:
        self.task = Task.parse(task)
        _check_fractions(val_fraction, test_fraction)
        if not 0 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 0..100 (got {jpeg_quality})")
        if image_format not in ("jpg", "png"):
            raise ValueError(f"image_format must be 'jpg' or 'png' (got {image_format!r})")
        if self.task is Task.BOXES:
            self.classes = list(classes) if classes is not None else default_sign_classes()
            if not self.classes or len(set(self.classes)) != len(self.classes):
                raise UserError(f"classes must be non-empty and unique (got {self.classes})")
        else:
            if classes:
                raise ValueError(
                    f"classes are only used by the boxes task (task is {self.task.value})"
                )
            self.classes = []
        if self.task is Task.LINE:
            if image_size is not None and tuple(image_size) != LINE_IMAGE_SIZE:
                raise ValueError(
                    f"line-task images are the {LINE_IMAGE_SIZE[0]}x{LINE_IMAGE_SIZE[1]} crop "
                    f"(edgedrive.contract); got image_size={tuple(image_size)}"
                )
            image_size = LINE_IMAGE_SIZE
        self._fixed_size = tuple(image_size) if image_size is not None else None
        self._sizes: set[tuple[int, int]] = set()
        self.root = Path(out_dir)
        self.val_fraction = val_fraction
        self.test_fraction = test_fraction
        self.salt = salt
        self.jpeg_quality = int(jpeg_quality)
        self.image_format = image_format
        self.created_by = created_by or f"edgedrive {__version__} DatasetWriter"
        self.notes = notes
        self._overrides: dict[str, str] = {}
        self._session_split: dict[str, str] = {}
        self.set_split_overrides(split_overrides or {})
        self._prepare_dir(overwrite, sources)
        self._index = (self._work / (SAMPLES_FILE + ".partial")).open("w", encoding="utf-8")
        self._ids: set[str] = set()
        self._slugs: dict[str, str] = {}
        self._session_count: Counter[str] = Counter()
        self._split_count: Counter[str] = Counter()
        self._closed = False

    def _prepare_dir(self, overwrite: bool, sources: Sequence[str | Path]) -> None:
        """Check ``root`` and make the work folder the dataset is written into.

        The work folder is a hidden sibling of ``root`` (:class:`~edgedrive.outputs.OutputSwap`,
        same file system, so ``close()`` moves it in with a rename): a run that fails leaves
        ``root`` as it was, and the corrected rerun is not blocked by the failed run's
        half-written files. An existing ``root`` is replaced (with ``overwrite``) only when
        everything in it is an edgedrive dataset's: its marker file or its index lists it.
        """

        def what(existing: ExistingOutput) -> str:
            if HEADER_FILE in existing.files:
                return "a dataset"
            return "the remains of an unfinished dataset (no dataset.json)"

        self._swap = OutputSwap(
            self.root,
            self.created_by,
            sources=sources,
            overwrite=overwrite,
            listing=dataset_listing,
            what=what,
        )
        self._work = self._swap.work
        (self._work / IMAGES_DIR).mkdir()

    def abort(self) -> None:
        """Give up: close the index and delete the work folder; ``root`` is left as it was."""
        if self._closed:
            return
        self._index.close()
        self._swap.abort()
        self._closed = True

    # -- public -------------------------------------------------------------------------------

    def set_split_overrides(self, overrides: Mapping[str, str]) -> None:
        """Fix sessions' splits, as ``split_overrides`` does, before their first sample (an
        importer decides a time split once it has read every frame)."""
        for s, sp in overrides.items():
            if sp not in SPLITS:
                raise ValueError(f"split_overrides[{s!r}]: expected one of {SPLITS}, got {sp!r}")
            if self._session_split.get(s, sp) != sp:
                raise ValueError(f"session {s!r} is written in {self._session_split[s]} already")
            self._overrides[s] = sp

    def split_of(self, session: str) -> str:
        """The split a session gets (fixed by overrides, else by the salted hash)."""
        if session in self._overrides:
            return self._overrides[session]
        return split_for_session(session, self.val_fraction, self.test_fraction, self.salt)

    def add(
        self,
        image_bgr: np.ndarray,
        label: Mapping[str, Any],
        session: str,
        provenance: Mapping[str, Any] | None = None,
        *,
        sample_id: str | None = None,
    ) -> str:
        """Encode ``image_bgr`` (uint8 BGR, HxWx3) and index it; returns the sample id."""
        img = _as_bgr(image_bgr)
        size = (int(img.shape[1]), int(img.shape[0]))
        sid, norm_label, prov = self._prepare(label, session, provenance, sample_id, size)
        ext = ".png" if self.image_format == "png" else ".jpg"
        params = [] if ext == ".png" else [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality]
        ok, buf = cv2.imencode(ext, img, params)
        if not ok:
            raise ValueError(f"OpenCV could not encode the image of sample {sid} as {ext}")
        rel = self._image_rel(session, sid, ext)
        (self._work / rel).parent.mkdir(parents=True, exist_ok=True)
        (self._work / rel).write_bytes(buf.tobytes())
        self._commit(sid, rel, session, norm_label, prov, size)
        return sid

    def add_file(
        self,
        src: str | Path,
        label: Mapping[str, Any],
        session: str,
        provenance: Mapping[str, Any] | None = None,
        *,
        sample_id: str | None = None,
        size: tuple[int, int] | None = None,
    ) -> str:
        """Copy an encoded image file (JPEG/PNG) byte for byte, so importing never re-encodes.

        ``size`` is the (width, height) the caller already decoded; else the file is decoded
        here (:func:`probe_image`, raising :class:`ImageFileError`).
        """
        src = Path(src)
        if src.is_symlink():  # the caller checked its root; a link could still point anywhere
            raise UnsafePathError(src, "symlink", f"a symbolic link to {os.readlink(src)}")
        ext = src.suffix.lower()
        if ext not in IMAGE_EXTENSIONS:
            raise UserError(f"{src}: expected one of {IMAGE_EXTENSIONS}, got {ext!r}")
        if size is None:
            size = probe_image(src)
        sid, norm_label, prov = self._prepare(label, session, provenance, sample_id, size)
        rel = self._image_rel(session, sid, ".jpg" if ext == ".jpeg" else ext)
        (self._work / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, self._work / rel)
        self._commit(sid, rel, session, norm_label, prov, size)
        return sid

    @property
    def num_samples(self) -> int:
        return len(self._ids)

    @property
    def split_counts(self) -> dict[str, int]:
        """Samples per split so far."""
        return {s: self._split_count.get(s, 0) for s in SPLITS}

    @property
    def session_splits(self) -> dict[str, str]:
        """The split of every session written so far."""
        return dict(self._session_split)

    def close(self) -> Path:
        """Finish the index and write dataset.json; returns the dataset directory. Idempotent."""
        if self._closed:
            return self.root
        self._index.close()
        os.replace(self._work / (SAMPLES_FILE + ".partial"), self._work / SAMPLES_FILE)
        size = next(iter(self._sizes)) if len(self._sizes) == 1 else None
        if self._fixed_size is not None:
            size = self._fixed_size
        header = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "task": self.task.value,
            "classes": self.classes,
            "image_size": list(size) if size is not None else None,
            "created_by": self.created_by,
            "notes": self.notes,
            "counts": {
                "samples": self.num_samples,
                "sessions": len(self._session_split),
                **self.split_counts,
            },
            "split": {
                "method": "session-sha256",
                "salt": self.salt,
                "val_fraction": self.val_fraction,
                "test_fraction": self.test_fraction,
                "overrides": self._overrides,
            },
            "jpeg_quality": self.jpeg_quality,
        }
        (self._work / HEADER_FILE).write_text(json.dumps(header, indent=2) + "\n", encoding="utf-8")
        self._closed = True
        self._swap.commit()
        return self.root

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            # Nothing of a failed run is left behind: root is as it was before.
            self.abort()

    # -- internals ----------------------------------------------------------------------------

    def _prepare(
        self,
        label: Mapping[str, Any],
        session: str,
        provenance: Mapping[str, Any] | None,
        sample_id: str | None,
        size: tuple[int, int],
    ) -> tuple[str, dict[str, Any], dict[str, Any]]:
        if self._closed:
            raise RuntimeError(f"{self.root}: writer is closed")
        if not isinstance(session, str) or not session:
            raise UserError(f"session must be a non-empty string (got {session!r})")
        if self._fixed_size is not None and size != self._fixed_size:
            raise UserError(
                f"image is {size[0]}x{size[1]} px but this dataset's images are "
                f"{self._fixed_size[0]}x{self._fixed_size[1]}"
            )
        sid = sample_id or f"{self._slug(session)}-{self._session_count[session]:06d}"
        if sid in self._ids:
            raise DuplicateIdError(f"{self.root}: duplicate sample id {sid!r}")
        norm_label = check_label(
            self.task, label, size, len(self.classes) or None, source=f"sample {sid}: label"
        )
        try:
            prov = Provenance.model_validate(dict(provenance or {})).model_dump()
            json.dumps(prov, allow_nan=False)
        except (ValidationError, TypeError, ValueError) as err:
            raise ValueError(f"sample {sid}: provenance is not valid JSON data: {err}") from None
        return sid, norm_label, prov

    def _slug(self, session: str) -> str:
        """safe_name(session), made unique: 'a b' and 'a_b' must not share ids or a folder."""
        slug = self._slugs.get(session)
        if slug is None:
            slug = safe_name(session)
            if slug in self._slugs.values():
                slug += "-" + hashlib.sha256(session.encode()).hexdigest()[:8]
            self._slugs[session] = slug
        return slug

    def _image_rel(self, session: str, sid: str, ext: str) -> str:
        return IMAGE_PATH_TEMPLATE.format(
            session_dir=self._slug(session), id=safe_name(sid), ext=ext
        )

    def _commit(
        self,
        sid: str,
        rel: str,
        session: str,
        label: dict[str, Any],
        prov: dict[str, Any],
        size: tuple[int, int],
    ) -> None:
        split = self._session_split.get(session)
        if split is None:
            split = self._session_split[session] = self.split_of(session)
        record = {
            "id": sid,
            "image": rel,
            "session": session,
            "split": split,
            "provenance": prov,
            "label": label,
            "width": size[0],
            "height": size[1],
        }
        self._index.write(json.dumps(record, allow_nan=False) + "\n")
        self._ids.add(sid)
        self._sizes.add(size)
        self._session_count[session] += 1
        self._split_count[split] += 1
