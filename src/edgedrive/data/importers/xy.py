"""``xy_`` folders (the JetBot road-following format): the label in crop px in the file name.

``xy_XXX_YYY_<uuid>.jpg``, x and y in px of the 960x224 crop (the network target is
``contract.crop_to_norm`` of them).
"""

from __future__ import annotations

import math
import re
import uuid
from collections.abc import Iterator
from pathlib import Path

import cv2

from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import (
    DatasetWriter,
    ImageFileError,
    LabelError,
    Problem,
    Task,
    check_label,
    probe_image,
    read_image_bgr,
    safe_name,
)
from edgedrive.data.importers.common import (
    ImportReport,
    Item,
    SessionSpec,
    _drain,
    _image_files,
    _session_of,
)
from edgedrive.errors import UserError

# The OriginBot write-up writes 'xy_%03d_%03d_%s' % (x, y, uuid1()); a mouse click left of or
# above the window gives a negative number, which we parse and then reject as outside the image.
# ASCII digits only: \d would take Arabic-Indic and other digits, which int() then reads.
XY_NAME = re.compile(r"^xy_(-?[0-9]+)_(-?[0-9]+)_([^_/\\]+)\.(jpe?g|png)$", re.IGNORECASE)
_UUID_EPOCH_100NS = 0x01B21DD213814000  # 1582-10-15 to 1970-01-01 in 100 ns ticks


def parse_xy_name(name: str) -> tuple[int, int, str]:
    """Parse ``xy_XXX_YYY_<uuid>.jpg`` into (x, y, uuid) with x, y in integer crop px.

    Raises ``ValueError`` naming the expected pattern.
    """
    m = XY_NAME.match(name)
    if not m:
        raise UserError(f"file name {name!r} does not match xy_<x>_<y>_<uuid>.jpg")
    return int(m.group(1)), int(m.group(2)), m.group(3)


def uuid1_stamp(text: str) -> float | None:
    """Unix time in s encoded in a version-1 UUID (the xy_ collector names files with uuid1()), else None."""
    try:
        u = uuid.UUID(text)
    except ValueError:
        return None
    if u.version != 1:
        return None
    return (u.time - _UUID_EPOCH_100NS) / 1e7


def xy_name(x: float, y: float, uid: str, ext: str = ".jpg") -> str:
    """The xy_ file name for a label, rounding px half up: ``xy_%03d_%03d_<uid>.jpg``."""
    return f"xy_{round_half_up(x):03d}_{round_half_up(y):03d}_{uid}{ext}"


def round_half_up(v: float) -> int:
    """Round to the nearest integer px, halves upward (412.5 -> 413, -0.5 -> 0)."""
    return int(math.floor(v + 0.5))


def iter_xy_folder(
    src: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    rescale: bool = False,
) -> Iterator[Item | Problem]:
    """Yield the samples of an ``xy_`` folder (files in sub-folders get the sub-folder's path as
    session; files directly in ``src`` get ``src``'s name), or problems for files that fail.

    Images must be the 960x224 crop; ``rescale=True`` instead resizes other sizes (e.g. JetBot's
    224x224) to it, scaling the label by the same factors.
    """
    root = Path(src)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a directory")
    files, unsafe = _image_files(root)
    yield from unsafe
    if not files:
        if not unsafe:
            yield Problem(str(root), "no_images", "no .jpg/.png files found")
        return
    for p in files:
        try:
            x, y, uid = parse_xy_name(p.name)
        except ValueError as err:
            yield Problem(str(p), "bad_name", str(err))
            continue
        try:
            w, h = probe_image(p)
        except ImageFileError as err:
            yield Problem(str(p), err.reason, err.detail)
            continue
        rel_dir = p.parent.relative_to(root).as_posix()
        default = root.resolve().name if rel_dir == "." else rel_dir
        sess = _session_of(session, p, default)
        label = {"x": float(x), "y": float(y)}
        image = None
        if (w, h) != (CROP_WIDTH, CROP_HEIGHT):
            if not rescale:
                yield Problem(
                    str(p),
                    "wrong_size",
                    f"image is {w}x{h}, expected the {CROP_WIDTH}x{CROP_HEIGHT} crop "
                    "(`dataset import --rescale` resizes it)",
                )
                continue
            if not (0 <= x <= w and 0 <= y <= h):
                yield Problem(
                    str(p), "label_outside_image", f"({x}, {y}) outside the {w}x{h} image"
                )
                continue
            image = cv2.resize(
                read_image_bgr(p), (CROP_WIDTH, CROP_HEIGHT), interpolation=cv2.INTER_AREA
            )
            label = {"x": x * CROP_WIDTH / w, "y": y * CROP_HEIGHT / h}
        try:
            label = check_label(Task.LINE, label, (CROP_WIDTH, CROP_HEIGHT), source="label")
        except LabelError as err:
            yield Problem(str(p), "label_outside_image", str(err))
            continue
        prov = {
            "bag": None,
            "stamp": uuid1_stamp(uid),
            "world": None,
            "condition": condition,
            "source": p.relative_to(root).as_posix(),
            "uuid": uid,
        }
        yield Item(p, label, sess, prov, (w, h), f"{safe_name(sess)}-{safe_name(uid)}", image)


def import_xy_folder(
    src: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    rescale: bool = False,
    strict: bool = False,
) -> ImportReport:
    """Import an ``xy_`` folder into a line-task ``writer``; see :func:`iter_xy_folder`."""
    if writer.task is not Task.LINE:
        raise UserError(f"xy_ folders hold line labels; the writer's task is {writer.task.value}")
    report = ImportReport(str(src), "xy")
    items = iter_xy_folder(src, session=session, condition=condition, rescale=rescale)
    return _drain(items, writer, report, strict)
