"""The import driver: one entry point for every source format, writing one new dataset."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from edgedrive.data.dataset import (
    DatasetWriter,
    Task,
    default_sign_classes,
)
from edgedrive.data.importers.common import (
    EmptyImportError,
    ImportReport,
    ItemBuffer,
    write_items,
)
from edgedrive.data.importers.donkey import import_donkey_tub
from edgedrive.data.importers.jetracer import import_jetracer_folder
from edgedrive.data.importers.lerobot import import_lerobot
from edgedrive.data.importers.pickle_index import import_pickle_index
from edgedrive.data.importers.time_split import split_import
from edgedrive.data.importers.xy import import_xy_folder
from edgedrive.data.importers.yolo import import_yolo_folder, read_yolo_classes
from edgedrive.data.importers.yolo_layout import read_yolo_layout
from edgedrive.errors import UserError
from edgedrive.signs import match_class_names

FORMATS: dict[str, Task] = {
    "xy": Task.LINE,
    "jetracer": Task.LINE,
    "yolo": Task.BOXES,
    "donkey": Task.DRIVE,
    "pickle": Task.DRIVE,
    "lerobot": Task.DRIVE,
}


def import_dataset(
    fmt: str,
    sources: Sequence[str | Path],
    out_dir: str | Path,
    *,
    classes: Sequence[str] | None = None,
    val_fraction: float = 0.1,
    test_fraction: float = 0.0,
    salt: str = "edgedrive",
    strict: bool = False,
    overwrite: bool = False,
    jpeg_quality: int = 95,
    condition: str | None = None,
    session: str | None = None,
    **options: Any,
) -> ImportReport:
    """Import one or more sources of format ``fmt`` (:data:`FORMATS`) into a new
    dataset at ``out_dir``; returns the merged report. ``options`` go to the format's importer
    (e.g. ``rescale=True`` for xy, ``missing_label='empty'`` for yolo).

    YOLO: a source whose data.yaml names splits (:mod:`.yolo_layout`) is read split by split,
    each split folder one session kept in its split. Class names are mapped by name onto the
    project's sign classes when any of them is one (another order is renumbered, a name that
    is none is reported and its boxes left out); a folder whose names include no sign class
    keeps its own class list.
    """
    if fmt not in FORMATS:
        raise UserError(f"unknown import format {fmt!r}; expected one of: {', '.join(FORMATS)}")
    task = FORMATS[fmt]
    layouts = {str(s): read_yolo_layout(s) for s in sources} if fmt == "yolo" else {}
    by_name = False
    overrides: dict[str, str] = {}
    if task is Task.BOXES:
        first = layouts.get(str(sources[0])) if sources else None
        found = first.names if first is not None else None
        if found is None and sources:
            found = read_yolo_classes(sources[0])
        if classes is None:
            signs = default_sign_classes()
            by_name = found is not None and any(
                v is not None for v in match_class_names(found, signs).values()
            )
            classes = signs if by_name or found is None else found
        else:
            by_name = found is not None and any(
                v is not None for v in match_class_names(found, classes).values()
            )
        for src, layout in layouts.items():
            if layout is None:
                continue
            if session is not None:
                raise UserError(f"{src}: its data.yaml names the splits; a session cannot be set")
            overrides.update({s.session: s.split for s in layout.splits})
    importer: Callable[..., ImportReport] = {
        "xy": import_xy_folder,
        "jetracer": import_jetracer_folder,
        "yolo": import_yolo_folder,
        "donkey": import_donkey_tub,
        "pickle": import_pickle_index,
        "lerobot": import_lerobot,
    }[fmt]
    if fmt == "yolo":
        options["by_name"] = by_name
    total = ImportReport(", ".join(str(s) for s in sources), fmt)
    read: list[str | Path] = list(sources)
    if fmt == "pickle":  # its images are read from a folder too
        read += [options.get("images_root") or Path(s).parent for s in sources]
    with DatasetWriter(
        out_dir,
        task,
        classes=classes if task is Task.BOXES else None,
        val_fraction=val_fraction,
        test_fraction=test_fraction,
        salt=salt,
        jpeg_quality=jpeg_quality,
        overwrite=overwrite,
        created_by=f"edgedrive dataset import {fmt}",
        sources=read,
        split_overrides=overrides or None,
    ) as writer:
        # Read everything first (paths and labels, no pixels): the splits are decided on the
        # whole import, since one session is cut by time when none falls in val.
        buffer = ItemBuffer(task, writer.classes)
        for src in sources:
            layout = layouts.get(str(src))
            if layout is None:
                total.merge(
                    importer(
                        src, buffer, session=session, condition=condition, strict=strict, **options
                    )
                )
                continue
            total.notes.extend(layout.notes)
            for split in layout.splits:
                rep = importer(
                    split.folder,
                    buffer,
                    session=split.session,
                    condition=condition,
                    strict=strict,
                    names=layout.names,
                    **options,
                )
                total.merge(rep)
        plan = split_import(
            buffer.items,
            total,
            val_fraction=val_fraction,
            test_fraction=test_fraction,
            salt=salt,
            overrides=overrides,
        )
        writer.set_split_overrides(plan.overrides)
        write_items(plan.items, writer, total, strict)
        if total.imported == 0:
            # Raised inside the writer: nothing is written, and --out stays as it was.
            raise EmptyImportError(total)
    total.splits = writer.split_counts
    return total
