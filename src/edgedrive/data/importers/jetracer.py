"""JetRacer road-following folders: ``<x>_<y>_<uuid>.jpg`` in category folders.

NVIDIA's JetRacer notebooks save each labelled frame as ``'%d_%d_%s.jpg' % (x, y, uuid1())``
(no ``xy_`` prefix, no zero padding), x and y the clicked point in px of the camera frame
(224x224), in one folder per category (``road_following/apex/``); the sensor variant adds two
range readings, ``<x>_<y>_<tof_left>_<tof_right>_<uuid>.jpg``. A click on the frame's border
gives x = -1 or x = width: such a label, at most 1 px outside, is clamped onto the frame's
last pixel and counted (quirk ``label_clamped``); one further out is
``label_outside_image``. The frames are resized onto the 960x224 line crop with their labels
(quirk ``resized``). Session: the category folder's path (the folder's own name for files
directly in it); stamp from the uuid1.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import (
    DatasetWriter,
    ImageFileError,
    LabelError,
    Problem,
    Task,
    check_label,
    probe_image,
    safe_name,
)
from edgedrive.data.importers.common import (
    ImportReport,
    Item,
    Quirk,
    SessionSpec,
    _drain,
    _image_files,
    _session_of,
    is_macos_metadata,
)
from edgedrive.data.importers.xy import uuid1_stamp
from edgedrive.errors import UserError

# ASCII digits only (\d takes other scripts' digits, which int() reads).
JETRACER_NAME = re.compile(
    r"^(-?[0-9]+)_(-?[0-9]+)_(?:(-?[0-9]+)_(-?[0-9]+)_)?([0-9A-Fa-f-]{8,})\.(jpe?g|png)$"
)
CLAMP_PX = 1  # a label this far outside the frame is clamped onto it, further is an error


def parse_jetracer_name(name: str) -> tuple[int, int, str, tuple[int, int] | None]:
    """(x, y, uuid, (tof_left, tof_right) or None) of a JetRacer file name."""
    m = JETRACER_NAME.match(name)
    if not m:
        raise UserError(f"file name {name!r} does not match <x>_<y>_<uuid>.jpg")
    tof = (int(m.group(3)), int(m.group(4))) if m.group(3) is not None else None
    return int(m.group(1)), int(m.group(2)), m.group(5), tof


def clamp_label(x: int, y: int, w: int, h: int) -> tuple[int, int, bool] | None:
    """(x, y, clamped) with a point up to :data:`CLAMP_PX` outside the ``w`` x ``h`` frame
    moved onto its edge pixels (0..w-1, 0..h-1); None when it is further out."""
    if not (-CLAMP_PX <= x <= w - 1 + CLAMP_PX and -CLAMP_PX <= y <= h - 1 + CLAMP_PX):
        return None
    cx, cy = min(max(x, 0), w - 1), min(max(y, 0), h - 1)
    return cx, cy, (cx, cy) != (x, y)


def iter_jetracer_folder(
    src: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
) -> Iterator[Item | Problem | Quirk]:
    """Yield the frames of a JetRacer road-following folder (see the module docstring)."""
    root = Path(src)
    if not root.is_dir():
        raise UserError(f"{root}: not a folder (JetRacer saves one folder per category)")
    files, unsafe = _image_files(root)
    yield from unsafe
    mac = [p for p in files if is_macos_metadata(p.name)]
    if mac:
        yield Quirk(str(mac[0]), "macos_metadata", len(mac))
    files = [p for p in files if not is_macos_metadata(p.name)]
    if not files and not unsafe:
        yield Problem(str(root), "no_images", "no .jpg/.png files found")
    for p in files:
        try:
            x, y, uid, tof = parse_jetracer_name(p.name)
        except ValueError as err:
            yield Problem(str(p), "bad_name", str(err))
            continue
        try:
            w, h = probe_image(p)
        except ImageFileError as err:
            yield Problem(str(p), err.reason, err.detail)
            continue
        fixed = clamp_label(x, y, w, h)
        if fixed is None:
            yield Problem(
                str(p),
                "label_outside_image",
                f"({x}, {y}) is more than {CLAMP_PX} px outside the {w}x{h} frame",
            )
            continue
        cx, cy, clamped = fixed
        quirks = ["label_clamped"] if clamped else []
        resize = None
        if (w, h) != (CROP_WIDTH, CROP_HEIGHT):
            resize = (CROP_WIDTH, CROP_HEIGHT)
            quirks.append("resized")
        label = {"x": cx * CROP_WIDTH / w, "y": cy * CROP_HEIGHT / h}
        try:
            label = check_label(Task.LINE, label, (CROP_WIDTH, CROP_HEIGHT), source="label")
        except LabelError as err:  # not reached for a clamped point; kept for safety
            yield Problem(str(p), "label_outside_image", str(err))
            continue
        rel_dir = p.parent.relative_to(root).as_posix()
        default = root.resolve().name if rel_dir == "." else rel_dir
        sess = _session_of(session, p, default)
        prov = {
            "bag": None,
            "stamp": uuid1_stamp(uid),
            "world": None,
            "condition": condition,
            "source": p.relative_to(root).as_posix(),
            "uuid": uid,
            "category": p.parent.name if rel_dir != "." else None,
            "label_px": [x, y],  # as the file name gave it, in px of the w x h frame
        }
        if tof is not None:
            prov["tof"] = list(tof)
        yield Item(
            p,
            label,
            sess,
            prov,
            (w, h),
            f"{safe_name(sess)}-{safe_name(uid)}",
            quirks=quirks,
            resize=resize,
        )


def import_jetracer_folder(
    src: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    strict: bool = False,
) -> ImportReport:
    """Import a JetRacer road-following folder into a line-task ``writer``."""
    if writer.task is not Task.LINE:
        raise UserError(
            f"JetRacer folders hold line labels; the writer's task is {writer.task.value}"
        )
    report = ImportReport(str(src), "jetracer")
    items = iter_jetracer_folder(src, session=session, condition=condition)
    return _drain(items, writer, report, strict)
