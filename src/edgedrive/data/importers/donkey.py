"""DonkeyCar tub v2: ``manifest.json``, ``catalog_*.catalog`` JSON lines and ``images/``.

``deleted_indexes`` are honoured and counted as excluded.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgedrive.data.dataset import (
    DatasetWriter,
    ImageFileError,
    JSONNestingError,
    LabelError,
    Problem,
    Task,
    UnsafePathError,
    check_label,
    load_json,
    probe_image,
    safe_name,
    safe_path,
)
from edgedrive.data.importers.common import (
    Excluded,
    ImportReport,
    Item,
    SessionSpec,
    _drain,
    _session_of,
    _short,
)
from edgedrive.errors import UserError

_MAX_MANIFEST_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True, slots=True)
class TubManifest:
    """The parts of a tub v2 manifest.json an importer needs."""

    inputs: list[str]
    types: list[str]
    metadata: dict[str, Any]
    catalog_paths: list[str]
    deleted_indexes: frozenset[int]


def read_tub_manifest(tub: str | Path) -> TubManifest:
    """Parse ``manifest.json``: lines of JSON (inputs, types, metadata, manifest metadata,
    catalog metadata with ``paths`` and ``deleted_indexes``). Raises ``ValueError`` naming the line."""
    p = safe_path(tub, "manifest.json")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: file not found (not a DonkeyCar tub v2)")
    if p.stat().st_size > _MAX_MANIFEST_BYTES:
        raise UserError(f"{p}: larger than {_MAX_MANIFEST_BYTES} bytes; not a tub manifest")
    lines = [ln for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()]
    parsed: list[Any] = []
    for n, ln in enumerate(lines, start=1):
        try:
            parsed.append(load_json(ln))
        except JSONNestingError as err:
            raise UserError(f"{p}:{n}: {err}") from None
        except json.JSONDecodeError as err:
            raise UserError(f"{p}:{n}: not valid JSON: {err}") from None
    if len(parsed) < 5:
        raise UserError(
            f"{p}: expected 5 JSON lines (inputs, types, metadata, manifest, catalogs), got {len(parsed)}"
        )
    inputs, types, metadata, _manifest_meta, catalogs = parsed[:5]
    if not isinstance(inputs, list) or not isinstance(types, list):
        raise UserError(f"{p}:1-2: expected JSON arrays of input names and types")
    if not isinstance(catalogs, dict) or "paths" not in catalogs:
        raise UserError(f"{p}:5: expected the catalog metadata object with 'paths'")
    paths = catalogs["paths"]
    if not isinstance(paths, list) or not all(isinstance(c, str) for c in paths):
        raise UserError(f"{p}:5: paths: expected a list of catalog file names, got {_short(paths)}")
    deleted = catalogs.get("deleted_indexes", [])
    if not isinstance(deleted, list) or not all(_is_int(i) for i in deleted):
        raise UserError(
            f"{p}:5: deleted_indexes: expected a list of integers, got {_short(deleted)}"
        )
    return TubManifest(
        [str(i) for i in inputs],
        [str(t) for t in types],
        metadata if isinstance(metadata, dict) else {},
        list(paths),
        frozenset(deleted),
    )


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def iter_donkey_tub(
    tub: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    angle_key: str = "user/angle",
    throttle_key: str = "user/throttle",
    image_key: str | None = None,
    angle_sign: float = -1.0,
) -> Iterator[Item | Problem | Excluded]:
    """Yield the records of a DonkeyCar tub v2 as drive samples.

    Donkey's ``angle`` is +1 for full *right*; edgedrive's ``steering`` is +1 for full left
    (REP 103), so ``steering = angle_sign * angle`` with ``angle_sign = -1`` by default.
    Session is the record's ``_session_id`` (else the tub's name); stamp is ``_timestamp_ms``/1000 s.
    Records whose ``_index`` is in ``deleted_indexes`` are yielded as :class:`Excluded`.
    """
    root = Path(tub)
    man = read_tub_manifest(root)
    if image_key is None:
        image_key = next(
            (i for i, t in zip(man.inputs, man.types, strict=False) if t == "image_array"),
            "cam/image_array",
        )
    position = 0
    try:
        images_dir = safe_path(root, "images")
    except UnsafePathError as err:
        yield Problem(err.path, err.reason, err.detail)
        return
    for cat in man.catalog_paths:
        try:
            cpath = safe_path(root, cat)  # manifest.json's paths are the tub's own files
        except UnsafePathError as err:
            yield Problem(err.path, err.reason, f"{err.detail} (manifest.json: paths)")
            continue
        if not cpath.is_file():
            yield Problem(str(cpath), "missing_file", "catalog listed in manifest.json is missing")
            continue
        with cpath.open(encoding="utf-8") as f:
            for n, raw in enumerate(f, start=1):
                if not raw.strip():
                    continue
                where = f"{cpath}"
                try:
                    rec = load_json(raw)
                    if not isinstance(rec, dict):
                        raise UserError(f"expected a JSON object, got {type(rec).__name__}")
                except ValueError as err:  # bad JSON, too deeply nested, not an object
                    position += 1
                    yield Problem(where, "bad_record", str(err), n)
                    continue
                index = rec.get("_index", position)
                position += 1
                if not _is_int(index):
                    yield Problem(
                        where, "bad_record", f"_index: expected an integer, got {_short(index)}", n
                    )
                    continue
                if index in man.deleted_indexes:
                    yield Excluded(f"{where}:{n}", "deleted")
                    continue
                img_name = rec.get(image_key)
                if not isinstance(img_name, str):
                    yield Problem(where, "missing_image", f"record has no {image_key!r}", n)
                    continue
                try:
                    # A name that is absolute or climbs with '..' would read outside the tub.
                    img = safe_path(images_dir, img_name)
                    size = probe_image(img)
                except ImageFileError as err:
                    # err.path: the offending path of this record (img may be unset or stale).
                    yield Problem(err.path, err.reason, f"{err.detail} (record {cpath.name}:{n})")
                    continue
                angle, throttle = rec.get(angle_key), rec.get(throttle_key)
                try:
                    label = check_label(
                        Task.DRIVE,
                        {
                            "steering": angle_sign * angle if _num(angle) else angle,
                            "throttle": throttle,
                        },
                        source=f"{angle_key}/{throttle_key}",
                    )
                except LabelError as err:
                    yield Problem(where, "bad_label", str(err), n)
                    continue
                default = str(rec.get("_session_id") or root.resolve().name)
                sess = _session_of(session, img, default)
                ts = rec.get("_timestamp_ms")
                prov = {
                    "bag": root.as_posix(),
                    "stamp": ts / 1000.0 if _num(ts) else None,
                    "world": None,
                    "condition": condition,
                    "source": f"{cat}:{n}",
                    "index": index,
                }
                yield Item(img, label, sess, prov, size, f"{safe_name(sess)}-{index}")


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def import_donkey_tub(
    tub: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    angle_key: str = "user/angle",
    throttle_key: str = "user/throttle",
    angle_sign: float = -1.0,
    strict: bool = False,
) -> ImportReport:
    """Import a DonkeyCar tub v2 into a drive-task ``writer``; see :func:`iter_donkey_tub`."""
    if writer.task is not Task.DRIVE:
        raise UserError(
            f"Donkey tubs hold drive commands; the writer's task is {writer.task.value}"
        )
    report = ImportReport(str(tub), "donkey")
    items = iter_donkey_tub(
        tub,
        session=session,
        condition=condition,
        angle_key=angle_key,
        throttle_key=throttle_key,
        angle_sign=angle_sign,
    )
    return _drain(items, writer, report, strict)
