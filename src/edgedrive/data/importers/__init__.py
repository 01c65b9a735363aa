"""Importers from neighbouring on-disk formats into an edgedrive dataset.

* ``xy`` folders (JetBot road following): ``xy_XXX_YYY_<uuid>.jpg``, the label in crop px of
  the 960x224 crop in the file name (:mod:`.xy`).
* YOLO folders as Ultralytics, Roboflow and makesense.ai export them: ``data.yaml`` with its
  splits and ``names``, or ``images/`` + ``labels/*.txt`` of ``class cx cy w h`` normalized to
  [0, 1] (:mod:`.yolo`).
* JetRacer road following: ``<x>_<y>_<uuid>.jpg`` in category folders, labels in px of the
  224x224 frame, resized onto the crop; a label 1 px outside is clamped (:mod:`.jetracer`).
* DonkeyCar tubs as real cars leave them, v2 (``manifest.json`` + ``catalog_*.catalog`` JSON
  lines + ``images/``, :mod:`.donkey`) and v1 (``meta.json`` + ``record_<N>.json``,
  :mod:`.donkey_v1`), one tub or a folder of tubs; ``deleted_indexes`` are honoured and
  counted, and every fault of a real tub is counted by kind (a *quirk* when no frame is lost).
* LeRobot datasets, format v3: ``meta/info.json``, Parquet tables and MP4 videos, decoded
  with OpenCV when written (:mod:`.lerobot`; needs pyarrow).
* A pickle index ``{"images": [...], "control_commands": [[throttle, steer], ...]}``, read with
  an unpickler that refuses every Python object (:mod:`.pickle_index`).

:mod:`.common` holds what they share (the report, the items, writing them); :mod:`.driver`
the one entry point, :func:`import_dataset`, which reads every source before writing so that
one session can be split by time when none falls in val (:mod:`.time_split`). Images are copied byte for byte (never
re-encoded) unless they must be resized. Nothing outside a source is read: every path a source
names goes through :func:`~edgedrive.data.dataset.safe_path` (``outside_root``), symbolic links
are counted as ``symlink`` and not followed, and an image whose header declares more than
:data:`~edgedrive.data.dataset.MAX_IMAGE_PIXELS` is ``image_too_large``.
:func:`import_dataset` raises :class:`EmptyImportError` (writing nothing) when no sample is
usable.
"""

from edgedrive.data.importers.common import (
    QUIRK_TEXT,
    EmptyImportError,
    Excluded,
    ImportReport,
    ImportSkipError,
    Item,
    ItemBuffer,
    Quirk,
    SessionSpec,
)
from edgedrive.data.importers.donkey import (
    TubManifest,
    find_tubs,
    import_donkey_tub,
    iter_donkey_folder,
    iter_donkey_tub,
    read_tub_manifest,
)
from edgedrive.data.importers.donkey_v1 import iter_donkey_v1, read_tub_meta
from edgedrive.data.importers.driver import FORMATS, import_dataset
from edgedrive.data.importers.jetracer import (
    JETRACER_NAME,
    import_jetracer_folder,
    iter_jetracer_folder,
    parse_jetracer_name,
)
from edgedrive.data.importers.lerobot import import_lerobot, iter_lerobot
from edgedrive.data.importers.pickle_index import (
    MAX_PICKLE_BYTES,
    UnsafePickleError,
    import_pickle_index,
    iter_pickle_index,
    load_data_pickle,
)
from edgedrive.data.importers.time_split import split_import
from edgedrive.data.importers.xy import (
    XY_NAME,
    import_xy_folder,
    iter_xy_folder,
    parse_xy_name,
    round_half_up,
    uuid1_stamp,
    xy_name,
)
from edgedrive.data.importers.yolo import (
    YOLO_CLASS_FILES,
    import_yolo_folder,
    iter_yolo_folder,
    parse_yolo_lines,
    read_yolo_classes,
)

__all__ = [
    "FORMATS",
    "JETRACER_NAME",
    "QUIRK_TEXT",
    "MAX_PICKLE_BYTES",
    "XY_NAME",
    "YOLO_CLASS_FILES",
    "EmptyImportError",
    "Excluded",
    "ImportReport",
    "ImportSkipError",
    "Item",
    "ItemBuffer",
    "Quirk",
    "SessionSpec",
    "TubManifest",
    "UnsafePickleError",
    "import_dataset",
    "find_tubs",
    "import_donkey_tub",
    "import_jetracer_folder",
    "import_lerobot",
    "import_pickle_index",
    "import_xy_folder",
    "import_yolo_folder",
    "iter_donkey_folder",
    "iter_donkey_tub",
    "iter_donkey_v1",
    "iter_jetracer_folder",
    "iter_lerobot",
    "iter_pickle_index",
    "iter_xy_folder",
    "iter_yolo_folder",
    "load_data_pickle",
    "parse_jetracer_name",
    "parse_xy_name",
    "parse_yolo_lines",
    "read_tub_manifest",
    "read_tub_meta",
    "read_yolo_classes",
    "round_half_up",
    "split_import",
    "uuid1_stamp",
    "xy_name",
]
