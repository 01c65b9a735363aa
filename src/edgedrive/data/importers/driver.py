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
)
from edgedrive.data.importers.donkey import import_donkey_tub
from edgedrive.data.importers.pickle_index import import_pickle_index
from edgedrive.data.importers.xy import import_xy_folder
from edgedrive.data.importers.yolo import import_yolo_folder, read_yolo_classes

FORMATS: dict[str, Task] = {
    "xy": Task.LINE,
    "yolo": Task.BOXES,
    "donkey": Task.DRIVE,
    "pickle": Task.DRIVE,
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
    """Import one or more sources of format ``fmt`` ('xy', 'yolo', 'donkey', 'pickle') into a new
    dataset at ``out_dir``; returns the merged report. ``options`` go to the format's importer
    (e.g. ``rescale=True`` for xy, ``missing_label='empty'`` for yolo)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown import format {fmt!r}; expected one of: {', '.join(FORMATS)}")
    task = FORMATS[fmt]
    if task is Task.BOXES and classes is None:
        found = read_yolo_classes(sources[0]) if sources else None
        classes = found if found is not None else default_sign_classes()
    importer: Callable[..., ImportReport] = {
        "xy": import_xy_folder,
        "yolo": import_yolo_folder,
        "donkey": import_donkey_tub,
        "pickle": import_pickle_index,
    }[fmt]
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
    ) as writer:
        for src in sources:
            total.merge(
                importer(
                    src, writer, session=session, condition=condition, strict=strict, **options
                )
            )
        if total.imported == 0:
            # Raised inside the writer: nothing is written, and --out stays as it was.
            raise EmptyImportError(total)
    total.splits = writer.split_counts
    return total
