"""LeRobot datasets, format v3 (``meta/info.json``, Parquet tables, MP4 videos): import.

Layout (``codebase_version`` "v3.0")::

    meta/info.json                               fps, features, path templates, totals
    meta/tasks.parquet                           task strings (the index) and task_index
    meta/episodes/chunk-000/file-000.parquet     per episode: length, dataset_from/to_index,
                                                 videos/<key>/chunk_index, file_index,
                                                 from_timestamp, to_timestamp
    data/chunk-000/file-000.parquet              per frame: action, timestamp, frame_index,
                                                 episode_index, index, task_index
    videos/<key>/chunk-000/file-000.mp4          the episodes' frames one after another

A frame's image is frame ``round((from_timestamp + timestamp) * fps)`` of its episode's video
file, decoded with OpenCV when it is written (never held in memory). Session: ``episode_<n>``;
stamp: the frame's ``timestamp`` (s from the episode's start); ``provenance.index``: the
frame's global ``index``. The action becomes the label by its names: ``steering`` and
``throttle`` (edgedrive's own export) as they are; a mobile base's ``x.vel`` (m/s) and
``theta.vel`` (deg/s, LeKiwi's) as ``linear_x`` and ``angular_z`` (rad/s). Other action
entries (an arm's joints) are left out and said so in the report.

Parquet needs ``pyarrow`` (``pip install pyarrow``); without it the import says so.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2

from edgedrive.data.dataset import (
    DatasetWriter,
    ImageFileError,
    LabelError,
    Problem,
    Task,
    check_label,
    safe_path,
)
from edgedrive.data.importers.common import (
    ImportReport,
    Item,
    Quirk,
    SessionSpec,
    _drain,
    _session_of,
    _short,
    read_json_object,
)
from edgedrive.errors import UserError

INFO_PATH = "meta/info.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
CODEBASE_VERSION = "v3.0"
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
_MAX_INFO_BYTES = 16 * 1024 * 1024


def parquet() -> Any:
    """``pyarrow.parquet``, or a UserError saying how to get it."""
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise UserError(
            "LeRobot datasets are Parquet tables: `pip install pyarrow` to read or write them"
        ) from None
    return pq


def read_info(root: str | Path) -> dict[str, Any]:
    """``meta/info.json`` of a v3 dataset, checked for what the import needs."""
    p = safe_path(root, INFO_PATH)
    info = read_json_object(p, _MAX_INFO_BYTES, "a LeRobot dataset", "a LeRobot info.json")
    version = info.get("codebase_version")
    if not (isinstance(version, str) and version.startswith("v3")):
        raise UserError(
            f"{p}: codebase_version: expected v3.x, got {_short(version)} (convert a v2.x "
            "dataset with LeRobot's v2.1-to-v3.0 converter first)"
        )
    fps = info.get("fps")
    if not (isinstance(fps, int | float) and not isinstance(fps, bool) and fps > 0):
        raise UserError(f"{p}: fps: expected a positive number, got {_short(fps)}")
    features = info.get("features")
    if not isinstance(features, dict) or not all(isinstance(v, dict) for v in features.values()):
        raise UserError(f"{p}: features: expected an object of feature objects")
    for key in ("data_path", "video_path"):
        if key in info and not isinstance(info[key], str):
            raise UserError(f"{p}: {key}: expected a path template, got {_short(info[key])}")
    return info


def action_mapping(info: dict[str, Any], where: str) -> tuple[str, list[int], list[str]]:
    """(label kind 'car' or 'twist', the action entries used, the names left out)."""
    feat = info["features"].get("action")
    if not isinstance(feat, dict):
        raise UserError(f"{where}: features: no 'action' feature; a drive label needs one")
    names = feat.get("names")
    if isinstance(names, dict):  # {"motors": [...]} in older exports
        names = next((v for v in names.values() if isinstance(v, list)), None)
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise UserError(
            f"{where}: features.action.names: expected the action's entry names, got "
            f"{_short(names)}; edgedrive reads 'steering'+'throttle' or 'x.vel'+'theta.vel'"
        )
    for kind, wanted in (("car", ("steering", "throttle")), ("twist", ("x.vel", "theta.vel"))):
        if all(w in names for w in wanted):
            used = [names.index(w) for w in wanted]
            return kind, used, [n for i, n in enumerate(names) if i not in used]
    raise UserError(
        f"{where}: features.action.names {names}: expected 'steering' and 'throttle' (a car) "
        "or 'x.vel' and 'theta.vel' (a mobile base, theta in deg/s)"
    )


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _read_table(path: Path) -> dict[str, list[Any]]:
    try:
        return parquet().read_table(path).to_pydict()
    except UserError:
        raise
    except Exception as err:  # pyarrow raises its own ArrowInvalid, OSError, ...
        raise UserError(f"{path}: not a readable Parquet table: {err}") from None


def _tables(root: Path, folder: str) -> list[Path]:
    base = safe_path(root, folder)
    if not base.is_dir():
        return []
    return sorted(p for p in base.glob("chunk-*/file-*.parquet") if not p.is_symlink())


def iter_lerobot(
    src: str | Path,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    image_key: str | None = None,
) -> Iterator[Item | Problem | Quirk]:
    """Yield the frames of a LeRobot v3 dataset (see the module docstring); the image of each
    is a video frame decoded when written (``Item.video_frame``)."""
    root = Path(src)
    info = read_info(root)
    where = str(root / INFO_PATH)
    fps = float(info["fps"])
    videos = [k for k, v in info["features"].items() if v.get("dtype") == "video"]
    if image_key is None:
        if not videos:
            raise UserError(f"{where}: features: no video feature (image features are not read)")
        image_key = videos[0]
    elif image_key not in videos:
        raise UserError(f"{where}: features: no video feature {image_key!r}; there are {videos}")
    kind, used, ignored = action_mapping(info, where)
    if ignored:
        yield Quirk(
            f"{where} (action entries {', '.join(ignored)})", "action_ignored", len(ignored)
        )
    episodes: dict[int, dict[str, Any]] = {}
    for path in _tables(root, "meta/episodes"):
        t = _read_table(path)
        for i, ep in enumerate(t.get("episode_index", [])):
            episodes[int(ep)] = {k: v[i] for k, v in t.items()}
    video_tpl = info.get("video_path", VIDEO_PATH)
    data_files = _tables(root, "data")
    if not data_files:
        yield Problem(str(root / "data"), "missing_file", "no data/chunk-*/file-*.parquet")
        return
    for path in data_files:
        t = _read_table(path)
        missing = [c for c in ("action", "episode_index", "frame_index", "timestamp") if c not in t]
        if missing:
            yield Problem(str(path), "bad_record", f"no column {', '.join(missing)}")
            continue
        for row in range(len(t["episode_index"])):
            ep_index, frame = t["episode_index"][row], t["frame_index"][row]
            ts, action = t["timestamp"][row], t["action"][row]
            if not (_is_int(ep_index) and _is_int(frame) and _is_num(ts) and math.isfinite(ts)):
                what = f"episode_index {ep_index!r}, frame_index {frame!r}, timestamp {ts!r}"
                yield Problem(str(path), "bad_record", f"{what}: expected integers and a time", row)
                continue
            ep = episodes.get(ep_index)
            if ep is None:
                yield Problem(str(path), "bad_record", f"episode {ep_index} has no metadata", row)
                continue
            try:
                video = safe_path(
                    root,
                    video_tpl.format(
                        video_key=image_key,
                        chunk_index=int(ep[f"videos/{image_key}/chunk_index"]),
                        file_index=int(ep[f"videos/{image_key}/file_index"]),
                        episode_chunk=0,
                        episode_index=ep_index,
                    ),
                )
                start = float(ep.get(f"videos/{image_key}/from_timestamp") or 0.0)
            except ImageFileError as err:  # the video's path leaves the dataset or is a link
                yield Problem(err.path, err.reason, err.detail, row)
                continue
            except (KeyError, TypeError, ValueError, IndexError) as err:
                yield Problem(str(path), "bad_record", f"episode {ep_index}: {err}", row)
                continue
            if not (math.isfinite(start) and 0 <= start + ts < 1e7):
                yield Problem(
                    str(path), "bad_record", f"episode {ep_index}: time {start + ts}", row
                )
                continue
            if not video.is_file():
                yield Problem(str(video), "missing_image", f"video of episode {ep_index}", row)
                continue
            try:
                values = [float(action[i]) for i in used]
            except (TypeError, IndexError, ValueError, KeyError):
                yield Problem(str(path), "bad_label", f"action {_short(action)}", row)
                continue
            if kind == "car":
                label = {"steering": values[0], "throttle": values[1]}
            else:
                label = {"linear_x": values[0], "angular_z": math.radians(values[1])}
            try:
                label = check_label(Task.DRIVE, label, source=f"{path.name} row {row}: action")
            except LabelError as err:
                yield Problem(str(path), "bad_label", str(err), row)
                continue
            sess = _session_of(session, video, f"episode_{int(ep_index):06d}")
            index = t["index"][row] if "index" in t else frame
            n = int(round((start + float(ts)) * fps))
            prov = {
                "bag": root.as_posix(),
                "stamp": float(ts),
                "world": None,
                "condition": condition,
                "source": f"{path.relative_to(root).as_posix()}:{row}",
                "index": index if _is_int(index) else frame,
                "episode_index": int(ep_index),
                "frame_index": int(frame),
            }
            size = _video_size(video)
            yield Item(video, label, sess, prov, size, f"ep{int(ep_index)}-{int(frame)}",
                       video_frame=n)  # fmt: skip


_SIZES: dict[str, tuple[int, int]] = {}


def _video_size(path: Path) -> tuple[int, int]:
    key = str(path)
    if key not in _SIZES:
        cap = cv2.VideoCapture(key)
        _SIZES[key] = (
            int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        )
        cap.release()
    return _SIZES[key]


def import_lerobot(
    src: str | Path,
    writer: DatasetWriter,
    *,
    session: SessionSpec = None,
    condition: str | None = None,
    image_key: str | None = None,
    strict: bool = False,
) -> ImportReport:
    """Import a LeRobot v3 dataset into a drive-task ``writer``; see :func:`iter_lerobot`."""
    if writer.task is not Task.DRIVE:
        raise UserError(f"LeRobot datasets hold actions; the writer's task is {writer.task.value}")
    report = ImportReport(str(src), "lerobot")
    items = iter_lerobot(src, session=session, condition=condition, image_key=image_key)
    return _drain(items, writer, report, strict)
