"""DonkeyCar tub v1 (DonkeyCar 2.x-3.x): ``meta.json`` + ``record_<N>.json`` + images, all in
the tub's folder.

``meta.json`` is one JSON object: ``inputs`` and ``types`` (as a tub v2's first two manifest
lines) and, from later versions, ``start`` (the tub's start, Unix s). Each ``record_<N>.json``
is one object: the inputs by name, the image's file name (``<N>_cam-image_array_.jpg``) and
``milliseconds`` since the start. Quirks real v1 tubs have, each counted:

* integers where meta.json says float (``"user/angle": 0``): quirk ``int_for_float``;
* ``milliseconds`` null or missing: quirk ``no_timestamp``; the session is ordered by the
  record number instead (the report says so);
* images that no record names: ``image_without_record``; macOS files: ``macos_metadata``;
* tubs of different image sizes in one import are kept at their sizes (the report lists them).

Session: the tub's folder name (v1 has no session id); stamp: ``start`` + milliseconds/1000 s
when meta.json has ``start``, else milliseconds/1000 s from the tub's start.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from edgedrive.data.dataset import (
    ImageFileError,
    LabelError,
    Problem,
    Task,
    check_label,
    load_json,
    probe_image,
    safe_name,
    safe_path,
)
from edgedrive.data.importers.common import (
    Item,
    Quirk,
    SessionSpec,
    _session_of,
    _short,
    read_json_object,
)
from edgedrive.errors import UserError

_RECORD = re.compile(r"^record_([0-9]+)\.json$")
_V1_IMAGE = re.compile(r"^[0-9]+_.*\.(jpe?g|png)$", re.IGNORECASE)
_MAX_META_BYTES = 1024 * 1024
_MAX_RECORD_BYTES = 1024 * 1024


def read_tub_meta(tub: str | Path) -> dict[str, Any]:
    """``meta.json`` of a tub v1 as a dict with ``inputs`` and ``types`` lists (and ``start``
    when it is a number); raises a UserError naming the file and field."""
    p = safe_path(tub, "meta.json")
    meta = read_json_object(p, _MAX_META_BYTES, "a DonkeyCar tub v1", "a tub meta.json")
    for key in ("inputs", "types"):
        val = meta.get(key, [])
        if not isinstance(val, list) or not all(isinstance(v, str) for v in val):
            raise UserError(f"{p}: {key}: expected a list of strings, got {_short(val)}")
    out = {"inputs": meta.get("inputs", []), "types": meta.get("types", [])}
    start = meta.get("start")
    if isinstance(start, int | float) and not isinstance(start, bool):
        out["start"] = float(start)
    return out


def _num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def iter_donkey_v1(
    tub: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    angle_key: str = "user/angle",
    throttle_key: str = "user/throttle",
    angle_sign: float = -1.0,
) -> Iterator[Item | Problem | Quirk]:
    """Yield the records of one tub v1 as drive samples (``steering = angle_sign * angle``, as
    for tub v2), ordered by record number, with every problem and quirk."""
    from edgedrive.data.importers.donkey import unrecorded_images

    root = Path(tub)
    meta = read_tub_meta(root)
    types = dict(zip(meta["inputs"], meta["types"], strict=False))
    image_key = next(
        (i for i, t in types.items() if t in ("image_array", "image")), "cam/image_array"
    )
    float_keys = [k for k in (angle_key, throttle_key) if types.get(k) == "float"]
    with os.scandir(root) as it:
        records = sorted(
            (int(m.group(1)), e.name)
            for e in it
            if (m := _RECORD.match(e.name)) and e.is_file(follow_symlinks=False)
        )
    named: set[str] = set()
    start = meta.get("start")
    default = root.resolve().name
    for index, name in records:
        path = root / name
        if path.stat().st_size > _MAX_RECORD_BYTES:
            yield Problem(str(path), "bad_record", f"larger than {_MAX_RECORD_BYTES} bytes")
            continue
        try:
            rec = load_json(path.read_bytes())
            if not isinstance(rec, dict):
                raise UserError(f"expected a JSON object, got {type(rec).__name__}")
        except (ValueError, UnicodeDecodeError) as err:
            yield Problem(str(path), "bad_record", str(err))
            continue
        img_name = rec.get(image_key)
        if not isinstance(img_name, str):
            yield Problem(str(path), "missing_image", f"record has no {image_key!r}")
            continue
        named.add(img_name)
        try:
            img = safe_path(root, img_name)
            size = probe_image(img)
        except ImageFileError as err:
            yield Problem(err.path, err.reason, f"{err.detail} (record {name})")
            continue
        angle, throttle = rec.get(angle_key), rec.get(throttle_key)
        try:
            label = check_label(
                Task.DRIVE,
                {"steering": angle_sign * angle if _num(angle) else angle, "throttle": throttle},
                source=f"{name}: {angle_key}/{throttle_key}",
            )
        except LabelError as err:
            yield Problem(str(path), "bad_label", str(err))
            continue
        quirks = ["int_for_float"] if any(_is_int(rec.get(k)) for k in float_keys) else []
        ms = rec.get("milliseconds")
        stamp = None
        if _num(ms):
            stamp = (start or 0.0) + ms / 1000.0
        else:
            quirks.append("no_timestamp")
        sess = _session_of(session, img, default)
        prov = {
            "bag": root.as_posix(),
            "stamp": stamp,
            "world": None,
            "condition": condition,
            "source": name,
            "index": index,
        }
        yield Item(img, label, sess, prov, size, f"{safe_name(sess)}-{index}", quirks=quirks)
    if not records:
        yield Problem(str(root), "no_images", "a tub v1 without record_<N>.json files")
    yield from unrecorded_images(root, root, named, _V1_IMAGE)
