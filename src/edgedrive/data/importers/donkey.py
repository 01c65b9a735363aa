"""DonkeyCar tubs as real cars leave them: v2 (``manifest.json``, ``catalog_*.catalog`` JSON
lines, ``images/``) and v1 (:mod:`.donkey_v1`), one tub or a folder holding several.

What a real tub v2 holds and how it is taken (each counted in the report):

* catalogs on disk that ``manifest.json`` does not list (DonkeyCar rewrites the manifest when
  it starts, and a crash or a copy loses the newer list): read, quirk
  ``catalog_not_in_manifest``; a listed catalog that is missing is ``missing_file``;
* records whose image is not there: ``missing_image``; images no record names:
  ``image_without_record`` (no label, so not a frame);
* ``deleted_indexes`` are excluded (``excluded deleted``); one that matches no record is quirk
  ``deleted_index_without_record``;
* macOS ``.DS_Store`` and ``._*`` files: quirk ``macos_metadata``, ignored;
* a null ``_timestamp_ms``: quirk ``no_timestamp`` (the session is then ordered by index);
* an integer where the manifest's types say float: quirk ``int_for_float``, read as a float;
* the tub may be named anything (not only ``data``): a folder without a manifest is searched
  for tubs (:func:`find_tubs`).
"""

from __future__ import annotations

import json
import os
import re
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
    Quirk,
    SessionSpec,
    _drain,
    _session_of,
    _short,
    is_macos_metadata,
)
from edgedrive.errors import UserError

_MAX_MANIFEST_BYTES = 64 * 1024 * 1024
_CATALOG = re.compile(r"^catalog_([0-9]+)\.catalog$")
_MAX_TUB_DEPTH = 3  # folders searched below the one given for tubs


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


def tub_version(folder: Path) -> int | None:
    """2 for a tub v2 (``manifest.json``), 1 for a v1 (``meta.json``), else None."""
    if (folder / "manifest.json").is_file():
        return 2
    if (folder / "meta.json").is_file():
        return 1
    return None


def find_tubs(root: str | Path) -> list[tuple[Path, int]]:
    """The tubs (folder, version) at ``root`` or in folders below it (at most
    :data:`_MAX_TUB_DEPTH` deep, links not followed), sorted by path; a tub's own folders
    are not searched further."""
    base = Path(root)
    version = tub_version(base)
    if version is not None:
        return [(base, version)]
    found: list[tuple[Path, int]] = []
    stack = [(base, 0)]
    while stack:
        folder, depth = stack.pop()
        try:
            with os.scandir(folder) as it:
                subs = sorted(e.path for e in it if e.is_dir(follow_symlinks=False))
        except OSError:
            continue
        for sub in subs:
            sp = Path(sub)
            v = tub_version(sp)
            if v is not None:
                found.append((sp, v))
            elif depth + 1 < _MAX_TUB_DEPTH:
                stack.append((sp, depth + 1))
    return sorted(found)


def _catalog_number(name: str) -> int:
    m = _CATALOG.match(name)
    return int(m.group(1)) if m else -1


def _tub_catalogs(root: Path, listed: list[str]) -> tuple[list[str], list[str]]:
    """(catalogs to read: the listed ones and those on disk, by number; those on disk the
    manifest does not list)."""
    on_disk = sorted(
        (e.name for e in os.scandir(root) if _CATALOG.match(e.name) and e.is_file()),
        key=_catalog_number,
    )
    extra = [c for c in on_disk if c not in listed]
    every = list(dict.fromkeys([*listed, *extra]))
    return sorted(every, key=lambda c: (_catalog_number(Path(c).name), c)), extra


def iter_donkey_tub(
    tub: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    angle_key: str = "user/angle",
    throttle_key: str = "user/throttle",
    image_key: str | None = None,
    angle_sign: float = -1.0,
) -> Iterator[Item | Problem | Excluded | Quirk]:
    """Yield the records of one DonkeyCar tub v2 as drive samples, and every quirk of it.

    Donkey's ``angle`` is +1 for full *right*; edgedrive's ``steering`` is +1 for full left
    (REP 103), so ``steering = angle_sign * angle`` with ``angle_sign = -1`` by default.
    Session is the record's ``_session_id`` (else the tub's name); stamp is ``_timestamp_ms``/1000 s.
    Records whose ``_index`` is in ``deleted_indexes`` are yielded as :class:`Excluded`.
    """
    root = Path(tub)
    man = read_tub_manifest(root)
    types = dict(zip(man.inputs, man.types, strict=False))
    if image_key is None:
        image_key = next((i for i, t in types.items() if t == "image_array"), "cam/image_array")
    float_keys = [k for k in (angle_key, throttle_key) if types.get(k) == "float"]
    position = 0
    try:
        images_dir = safe_path(root, "images")
    except UnsafePathError as err:
        yield Problem(err.path, err.reason, err.detail)
        return
    catalogs, extra = _tub_catalogs(root, man.catalog_paths)
    if extra:
        yield Quirk(str(root / extra[0]), "catalog_not_in_manifest", len(extra))
    numbers = {_catalog_number(Path(c).name) for c in catalogs if (root / c).is_file()}
    numbers.discard(-1)
    gaps = sorted(set(range(max(numbers, default=-1) + 1)) - numbers)
    if gaps:
        yield Quirk(f"{root} (catalog numbers {_short(gaps)})", "catalog_gap", len(gaps))
    named: set[str] = set()  # image names that records give (deleted ones too)
    seen_indexes: set[int] = set()
    for cat in catalogs:
        try:
            cpath = safe_path(root, cat)  # manifest.json's paths are the tub's own files
        except UnsafePathError as err:
            yield Problem(err.path, err.reason, f"{err.detail} (manifest.json: paths)")
            continue
        if not cpath.is_file():
            yield Problem(str(cpath), "missing_file", "catalog listed in manifest.json is missing")
            continue
        with cpath.open(encoding="utf-8", errors="replace") as f:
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
                seen_indexes.add(index)
                img_name = rec.get(image_key)
                if isinstance(img_name, str):
                    named.add(img_name)
                if index in man.deleted_indexes:
                    yield Excluded(f"{where}:{n}", "deleted")
                    continue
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
                quirks = ["int_for_float"] if any(_is_int(rec.get(k)) for k in float_keys) else []
                if not _num(ts):
                    quirks.append("no_timestamp")
                prov = {
                    "bag": root.as_posix(),
                    "stamp": ts / 1000.0 if _num(ts) else None,
                    "world": None,
                    "condition": condition,
                    "source": f"{cat}:{n}",
                    "index": index,
                }
                yield Item(
                    img, label, sess, prov, size, f"{safe_name(sess)}-{index}", quirks=quirks
                )
    stray = sorted(man.deleted_indexes - seen_indexes)
    if stray:
        yield Quirk(
            f"{root / 'manifest.json'} (deleted_indexes {_short(stray)})",
            "deleted_index_without_record",
            len(stray),
        )
    yield from unrecorded_images(root, images_dir, named)


def unrecorded_images(
    root: Path, folder: Path, named: set[str], pattern: re.Pattern[str] | None = None
) -> Iterator[Problem | Quirk]:
    """``image_without_record`` for each image in ``folder`` that no record names (matching
    ``pattern`` when given), and one ``macos_metadata`` quirk for the tub's Finder files."""
    mac: list[str] = []
    for where in dict.fromkeys([root, folder]):
        try:
            with os.scandir(where) as it:
                entries = sorted(it, key=lambda e: e.name)
        except OSError:
            continue
        for e in entries:
            if is_macos_metadata(e.name):
                mac.append(e.path)
                continue
            if where != folder or e.name in named:
                continue
            if e.is_symlink():
                yield Problem(e.path, "symlink", "a symbolic link no record names; not followed")
                continue
            if not e.is_file(follow_symlinks=False):
                continue
            if Path(e.name).suffix.lower() not in (".jpg", ".jpeg", ".png"):
                continue
            if pattern is not None and not pattern.match(e.name):
                continue
            yield Problem(e.path, "image_without_record", "no record names this image")
    if mac:
        yield Quirk(mac[0], "macos_metadata", len(mac))


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def iter_donkey_folder(src: str | Path, **kw: Any) -> Iterator[Item | Problem | Excluded | Quirk]:
    """Every tub (v1 or v2) at or below ``src`` (:func:`find_tubs`); ``kw`` go to
    :func:`iter_donkey_tub` or :func:`~edgedrive.data.importers.donkey_v1.iter_donkey_v1`."""
    from edgedrive.data.importers.donkey_v1 import iter_donkey_v1

    root = Path(src)
    if not root.is_dir():
        raise UserError(f"{root}: not a folder (a DonkeyCar tub is a folder)")
    tubs = find_tubs(root)
    if not tubs:
        raise UserError(
            f"{root}: no DonkeyCar tub here or in its folders: a tub v2 has manifest.json, a "
            "tub v1 meta.json and record_*.json"
        )
    if tubs != [(root, tub_version(root))]:
        yield Quirk(
            ", ".join(f"{t.relative_to(root)} (v{v})" for t, v in tubs), "tub_found", len(tubs)
        )
    for tub, version in tubs:
        if version == 2:
            yield from iter_donkey_tub(tub, **kw)
        else:
            kw1 = {k: v for k, v in kw.items() if k != "image_key"}
            yield from iter_donkey_v1(tub, **kw1)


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
    """Import DonkeyCar tubs (v2 or v1, one tub or a folder of tubs) into a drive-task
    ``writer``; see :func:`iter_donkey_folder`."""
    if writer.task is not Task.DRIVE:
        raise UserError(
            f"Donkey tubs hold drive commands; the writer's task is {writer.task.value}"
        )
    report = ImportReport(str(tub), "donkey")
    items = iter_donkey_folder(
        tub,
        session=session,
        condition=condition,
        angle_key=angle_key,
        throttle_key=throttle_key,
        angle_sign=angle_sign,
    )
    return _drain(items, writer, report, strict)
