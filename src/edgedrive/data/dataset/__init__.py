"""The edgedrive dataset format (version 1): records, writer, reader and session-level splits.

One directory holds one dataset of one task (``line``, ``drive`` or ``boxes``)::

    <dataset>/dataset.json                 header (format, version, task, classes, image size, ...)
    <dataset>/samples.jsonl                one JSON object per line, one line per sample
    <dataset>/images/<session>/<id>.jpg

The full specification is ``docs/dataset-format.md``. Modules: ``schema`` (names, tasks, labels,
the index line and header), ``splits`` (per-session split by a salted hash), ``paths`` (path
safety), ``images`` (image files and the pixel limit), ``writer`` (:class:`DatasetWriter`),
``reader`` (:class:`Dataset`) and ``exclusions`` (reversible excluded time ranges). Everything
public is importable from this package. Pixel coordinates are image pixels, x right, y down.
This is robot-side code: it does not import torch.
"""

from edgedrive.data.dataset.images import (
    MAX_IMAGE_PIXELS,
    image_header_size,
    probe_image,
    read_image_bgr,
)
from edgedrive.data.dataset.paths import UnsafePathError, safe_name, safe_path
from edgedrive.data.dataset.reader import (
    Dataset,
    Sample,
    is_dataset_dir,
    parse_header,
    parse_samples,
)
from edgedrive.data.dataset.schema import (
    DEFAULT_JPEG_QUALITY,
    DEFAULT_SALT,
    EXCLUSIONS_FILE,
    FORMAT_NAME,
    FORMAT_VERSION,
    HEADER_FILE,
    IMAGE_EXTENSIONS,
    IMAGE_PATH_TEMPLATE,
    IMAGES_DIR,
    LINE_IMAGE_SIZE,
    SAMPLES_FILE,
    SPLITS,
    BoxesLabel,
    BoxLabel,
    DatasetError,
    DriveLabel,
    DuplicateIdError,
    Header,
    ImageFileError,
    JSONNestingError,
    LabelError,
    LineLabel,
    Problem,
    Provenance,
    SampleRecord,
    Task,
    check_label,
    default_sign_classes,
    line_target,
    load_json,
)
from edgedrive.data.dataset.splits import (
    TAIL_SUFFIX,
    TIME_SPLIT_GAP_S,
    TimeCut,
    session_unit,
    split_for_session,
    time_cut,
    time_split_parts,
)
from edgedrive.data.dataset.writer import DatasetWriter, dataset_listing

__all__ = [
    "DEFAULT_JPEG_QUALITY",
    "DEFAULT_SALT",
    "EXCLUSIONS_FILE",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "HEADER_FILE",
    "IMAGES_DIR",
    "IMAGE_EXTENSIONS",
    "IMAGE_PATH_TEMPLATE",
    "LINE_IMAGE_SIZE",
    "MAX_IMAGE_PIXELS",
    "SAMPLES_FILE",
    "SPLITS",
    "TAIL_SUFFIX",
    "TIME_SPLIT_GAP_S",
    "BoxLabel",
    "BoxesLabel",
    "Dataset",
    "DatasetError",
    "DatasetWriter",
    "DriveLabel",
    "DuplicateIdError",
    "Header",
    "ImageFileError",
    "JSONNestingError",
    "LabelError",
    "LineLabel",
    "Problem",
    "Provenance",
    "Sample",
    "SampleRecord",
    "Task",
    "TimeCut",
    "UnsafePathError",
    "check_label",
    "dataset_listing",
    "default_sign_classes",
    "image_header_size",
    "is_dataset_dir",
    "line_target",
    "load_json",
    "parse_header",
    "parse_samples",
    "probe_image",
    "read_image_bgr",
    "safe_name",
    "safe_path",
    "session_unit",
    "split_for_session",
    "time_cut",
    "time_split_parts",
]
