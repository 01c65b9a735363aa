"""Exporters from an edgedrive dataset to neighbouring formats.

* :func:`export_xy` writes JetBot-style ``xy_XXX_YYY_<uuid>.jpg`` folders (line task). The file
  name holds integer px, so labels are rounded half up (:func:`~edgedrive.data.importers.round_half_up`);
  the report counts the labels that moved and the largest move (<= 0.5 px). Integer labels
  survive a round trip exactly.
* :func:`export_yolo` writes a YOLO folder (boxes task): ``images/<split>/``, ``labels/<split>/``
  with ``class cx cy w h`` normalized to 6 decimals (< 0.001 px at 960 px), and ``data.yaml``
  with the class names, which Ultralytics and the YOLO importer both read.
* :func:`export_donkey` writes a DonkeyCar tub v2 (drive task, steering/throttle labels), as
  DonkeyCar 4.x-5.x writes one: ``manifest.json``, ``catalog_<N>.catalog`` of at most 1000
  records with their ``catalog_<N>.catalog_manifest`` (the byte length of every line, which
  DonkeyCar seeks by) and ``images/<index>_cam_image_array_.jpg``; ``user/angle`` is
  ``-steering`` (Donkey's +1 is full right), so a re-import gives the labels back; the val
  part of a session split by time (``<name>-tail``) is session ``<name>`` again.
* :func:`export_lerobot` writes a LeRobot v3 dataset (drive task): one episode per session,
  ``action`` [steering, throttle], the frames as one MP4 (OpenCV's MPEG-4, lossy), the
  Parquet tables through pyarrow.

Images are copied byte for byte, each checked first: its path must stay inside the dataset
(no symbolic link, :func:`~edgedrive.data.dataset.safe_path`) and its header must declare the
size the index states (no decoding). Exporters never drop a sample silently: a sample they
cannot write is listed in the report with its reason. The folder is written into a temporary
sibling and swapped in at the end (:func:`edgedrive.outputs.replaced_output`): ``overwrite``
replaces only an earlier export, never the source or foreign files, and an export that
writes nothing raises :class:`EmptyExportError` and leaves ``out_dir`` as it was.
"""

from __future__ import annotations

import json
import shutil
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from edgedrive.data.dataset import (
    SPLITS,
    TAIL_SUFFIX,
    Dataset,
    ImageFileError,
    Problem,
    Sample,
    Task,
    read_image_bgr,
    safe_name,
)
from edgedrive.data.importers import round_half_up, xy_name
from edgedrive.errors import UserError
from edgedrive.outputs import replaced_output

# Export-made UUIDs are name-based (uuid5) so the same dataset always exports the same names.
_XY_NAMESPACE = uuid.UUID("6f1c7c59-3d0c-4c56-9a3e-0e5d2b1e7a10")


@dataclass(slots=True)
class ExportReport:
    """What an export wrote; ``rounded``/``max_rounding_px`` are for the xy_ name's integer px."""

    out_dir: str
    fmt: str
    exported: int = 0
    rounded: int = 0
    max_rounding_px: float = 0.0
    per_split: Counter[str] = field(default_factory=Counter)
    problems: list[Problem] = field(default_factory=list)
    per_session: Counter[str] = field(default_factory=Counter)
    catalogs: int = 0  # donkey: catalog files written
    reencoded: int = 0  # donkey: PNG images written as JPEG (a tub's image_array is JPEG)

    def summary(self) -> str:
        lines = [f"{self.fmt} export to {self.out_dir}: {self.exported} samples"]
        if self.fmt == "xy":
            lines.append(
                f"  {self.rounded} labels rounded to integer px (largest move "
                f"{self.max_rounding_px:.3f} px)"
            )
        if self.fmt == "lerobot":
            lines.append(
                f"  {self.catalogs} episodes (one per session): "
                + ", ".join(f"{k} {v}" for k, v in self.per_session.items())
            )
        if self.fmt == "donkey":
            lines.append(
                f"  {self.catalogs} catalogs, sessions: "
                + ", ".join(f"{k} {v}" for k, v in self.per_session.items())
                + (f"; {self.reencoded} PNG images re-encoded as JPEG" if self.reencoded else "")
            )
        lines += [f"  skipped: {p}" for p in self.problems]
        return "\n".join(lines)


def _open(dataset: Dataset | str | Path) -> Dataset:
    return dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)


class EmptyExportError(UserError):
    """An export wrote no sample; the message is the report, with every skip's reason."""

    def __init__(self, report: ExportReport, selected: int) -> None:
        what = f"all {selected} samples were skipped" if selected else "no samples selected"
        super().__init__(f"nothing exported ({what}); no folder written\n{report.summary()}")
        self.report = report


def _checked_source(ds: Dataset, s: Sample) -> tuple[Path, tuple[int, int]] | Problem:
    """The sample's image path and size once the path is safe and the header's size is the
    index's, else the problem."""
    try:
        return ds.image_path(s), ds.header_size(s)
    except ImageFileError as err:
        return Problem(err.path, err.reason, f"{err.detail} (sample {s.id})")


def _selected(ds: Dataset, split: str | None) -> list[Sample]:
    return ds.samples if split is None else ds.split(split)


def export_xy(
    dataset: Dataset | str | Path,
    out_dir: str | Path,
    *,
    split: str | None = None,
    by_session: bool = True,
    overwrite: bool = False,
) -> ExportReport:
    """Write a line dataset as ``xy_`` files: ``out_dir/<session>/xy_...jpg`` (``by_session``,
    so re-importing keeps the sessions and thus the splits) or flat in ``out_dir``.

    The uuid in the name is the one imported (``provenance.uuid``) or a stable uuid5 of the id.
    """
    ds = _open(dataset)
    if ds.task is not Task.LINE:
        raise UserError(f"xy_ export needs a line dataset; {ds.root} is {ds.task.value}")
    out = Path(out_dir)
    report = ExportReport(str(out), "xy")
    selected = _selected(ds, split)
    with replaced_output(
        out, "edgedrive dataset export xy", sources=[ds.root], overwrite=overwrite
    ) as work:
        written: dict[Path, str] = {}
        for s in selected:
            checked = _checked_source(ds, s)
            if isinstance(checked, Problem):
                report.problems.append(checked)
                continue
            src = checked[0]
            uid = s.provenance.get("uuid") or str(uuid.uuid5(_XY_NAMESPACE, s.id))
            x, y = s.point()
            rel_dir = Path(safe_name(s.session)) if by_session else Path()
            rel = rel_dir / xy_name(x, y, safe_name(str(uid)), src.suffix.lower())
            if rel in written:
                report.problems.append(
                    Problem(
                        str(out / rel),
                        "duplicate_id",
                        f"samples {written[rel]} and {s.id} share a name",
                    )
                )
                continue
            (work / rel_dir).mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, work / rel)
            written[rel] = s.id
            move = max(abs(round_half_up(x) - x), abs(round_half_up(y) - y))
            if move > 0:
                report.rounded += 1
                report.max_rounding_px = max(report.max_rounding_px, move)
            report.exported += 1
            report.per_split[s.split] += 1
        if report.exported == 0:
            raise EmptyExportError(report, len(selected))
    return report


def export_yolo(
    dataset: Dataset | str | Path,
    out_dir: str | Path,
    *,
    split: str | None = None,
    overwrite: bool = False,
) -> ExportReport:
    """Write a boxes dataset as a YOLO folder laid out by split, with ``data.yaml``."""
    ds = _open(dataset)
    if ds.task is not Task.BOXES:
        raise UserError(f"YOLO export needs a boxes dataset; {ds.root} is {ds.task.value}")
    out = Path(out_dir)
    report = ExportReport(str(out), "yolo")
    selected = _selected(ds, split)
    with replaced_output(
        out, "edgedrive dataset export yolo", sources=[ds.root], overwrite=overwrite
    ) as work:
        for s in selected:
            checked = _checked_source(ds, s)
            if isinstance(checked, Problem):
                report.problems.append(checked)
                continue
            src, (w, h) = checked  # the header's size, which is the index's
            name = safe_name(s.id)
            img_rel = Path("images", s.split, name + src.suffix.lower())
            lbl_rel = Path("labels", s.split, name + ".txt")
            if (work / lbl_rel).exists():
                report.problems.append(
                    Problem(str(out / lbl_rel), "duplicate_id", f"sample {s.id}")
                )
                continue
            (work / img_rel).parent.mkdir(parents=True, exist_ok=True)
            (work / lbl_rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, work / img_rel)
            rows = [
                f"{c} {(x1 + x2) / 2 / w:.6f} {(y1 + y2) / 2 / h:.6f} {(x2 - x1) / w:.6f} {(y2 - y1) / h:.6f}"
                for c, x1, y1, x2, y2 in s.boxes()
            ]
            (work / lbl_rel).write_text("".join(r + "\n" for r in rows), encoding="utf-8")
            report.exported += 1
            report.per_split[s.split] += 1
        if report.exported == 0:
            raise EmptyExportError(report, len(selected))
        data = {
            "path": ".",
            **{sp: f"images/{sp}" for sp in SPLITS if report.per_split.get(sp)},
            "nc": len(ds.classes),
            "names": dict(enumerate(ds.classes)),
        }
        (work / "data.yaml").write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return report


DONKEY_INPUTS = ["cam/image_array", "user/angle", "user/throttle", "user/mode"]
DONKEY_TYPES = ["image_array", "float", "float", "str"]
DONKEY_CATALOG_LEN = 1000  # records per catalog, DonkeyCar's max_len


def export_donkey(
    dataset: Dataset | str | Path,
    out_dir: str | Path,
    *,
    split: str | None = None,
    overwrite: bool = False,
    angle_sign: float = -1.0,
    jpeg_quality: int = 95,
) -> ExportReport:
    """Write a drive dataset as one DonkeyCar tub v2 in ``out_dir`` (see the module docstring).

    Records are numbered 0.. in the dataset's order; ``_session_id`` is the sample's session
    and ``_timestamp_ms`` its stamp (s) in ms, null when it has none. ``user/angle`` is
    ``angle_sign * steering``. A sample without steering/throttle (a Twist-only label) is
    skipped as ``no_steering``. JPEG images are copied byte for byte; PNG ones re-encoded.
    """
    import cv2

    ds = _open(dataset)
    if ds.task is not Task.DRIVE:
        raise UserError(f"DonkeyCar export needs a drive dataset; {ds.root} is {ds.task.value}")
    out = Path(out_dir)
    report = ExportReport(str(out), "donkey")
    selected = _selected(ds, split)
    now = time.time()
    with replaced_output(
        out, "edgedrive dataset export donkey", sources=[ds.root], overwrite=overwrite
    ) as work:
        (work / "images").mkdir()
        catalogs: list[list[str]] = []
        names = {s.session for s in selected}
        for s in selected:
            steering, throttle = s.label.get("steering"), s.label.get("throttle")
            if steering is None or throttle is None:
                report.problems.append(
                    Problem(s.id, "no_steering", "a Twist-only label; a tub holds angle/throttle")
                )
                continue
            checked = _checked_source(ds, s)
            if isinstance(checked, Problem):
                report.problems.append(checked)
                continue
            src = checked[0]
            index = report.exported
            name = f"{index}_cam_image_array_.jpg"
            if src.suffix.lower() in (".jpg", ".jpeg"):
                shutil.copyfile(src, work / "images" / name)
            else:
                ok, buf = cv2.imencode(
                    ".jpg", read_image_bgr(src), [int(cv2.IMWRITE_JPEG_QUALITY), jpeg_quality]
                )
                if not ok:
                    report.problems.append(Problem(str(src), "corrupt_image", "not encodable"))
                    continue
                (work / "images" / name).write_bytes(buf.tobytes())
                report.reencoded += 1
            stamp = s.provenance.get("stamp")
            rec = {
                "_index": index,
                "_session_id": _donkey_session(s.session, names),
                "_timestamp_ms": int(round(stamp * 1000)) if stamp is not None else None,
                "cam/image_array": name,
                # 0.0 stays 0.0: -0.0 would read back as a negative zero angle.
                "user/angle": angle_sign * float(steering) + 0.0,
                "user/mode": "user",
                "user/throttle": float(throttle),
            }
            if index % DONKEY_CATALOG_LEN == 0:
                catalogs.append([])
            catalogs[-1].append(json.dumps(rec, sort_keys=True) + "\n")
            report.exported += 1
            report.per_split[s.split] += 1
            report.per_session[rec["_session_id"]] += 1
        if report.exported == 0:
            raise EmptyExportError(report, len(selected))
        paths = []
        for n, lines in enumerate(catalogs):
            cat = f"catalog_{n}.catalog"
            (work / cat).write_text("".join(lines), encoding="utf-8")
            meta = {
                "created_at": now,
                "line_lengths": [len(ln.encode("utf-8")) for ln in lines],
                "path": f"{cat}_manifest",
                "start_index": n * DONKEY_CATALOG_LEN,
            }
            (work / f"{cat}_manifest").write_text(json.dumps(meta) + "\n", encoding="utf-8")
            paths.append(cat)
        sessions = list(report.per_session)
        manifest = [
            DONKEY_INPUTS,
            DONKEY_TYPES,
            {},
            {
                "created_at": now,
                "sessions": {
                    "all_full_ids": sessions,
                    "last_id": len(sessions) - 1,
                    "last_full_id": sessions[-1],
                },
            },
            {
                "paths": paths,
                "current_index": report.exported,
                "max_len": DONKEY_CATALOG_LEN,
                "deleted_indexes": [],
            },
        ]
        (work / "manifest.json").write_text(
            "".join(json.dumps(line) + "\n" for line in manifest), encoding="utf-8"
        )
        report.catalogs = len(paths)
    return report


def _donkey_session(session: str, names: set[str]) -> str:
    """The recording a session came from: the val part of a session split by time
    (``<name>-tail``, made by an import or a build) is its session again, as it was in the
    car's tub, so a re-import splits it the same way."""
    if session.endswith(TAIL_SUFFIX) and session[: -len(TAIL_SUFFIX)] in names:
        return session[: -len(TAIL_SUFFIX)]
    return session


LEROBOT_VIDEO_KEY = "observation.images.front"
LEROBOT_TASK = "drive"


def export_lerobot(
    dataset: Dataset | str | Path,
    out_dir: str | Path,
    *,
    split: str | None = None,
    overwrite: bool = False,
    fps: float | None = None,
    task: str = LEROBOT_TASK,
) -> ExportReport:
    """Write a drive dataset as a LeRobot v3 dataset (one episode per session, in the
    dataset's order): ``action`` = [steering, throttle] (float32), the frames as one MP4 of
    ``observation.images.front`` (MPEG-4 through OpenCV; lossy), ``timestamp`` =
    frame_index / fps. ``fps`` defaults to the median frame interval of the stamps (else 20).
    A Twist-only sample is skipped as ``no_steering``; a frame of another size than the
    first is skipped as ``wrong_size`` (a video has one size)."""
    import cv2
    import pyarrow as pa

    from edgedrive.data.importers.lerobot import (
        CODEBASE_VERSION,
        DATA_PATH,
        DEFAULT_FEATURES,
        VIDEO_PATH,
        parquet,
    )

    pq = parquet()
    ds = _open(dataset)
    if ds.task is not Task.DRIVE:
        raise UserError(f"LeRobot export needs a drive dataset; {ds.root} is {ds.task.value}")
    out = Path(out_dir)
    report = ExportReport(str(out), "lerobot")
    selected = _selected(ds, split)
    fps = fps or _median_fps(selected)
    key = LEROBOT_VIDEO_KEY
    with replaced_output(
        out, "edgedrive dataset export lerobot", sources=[ds.root], overwrite=overwrite
    ) as work:
        video_rel = VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
        (work / video_rel).parent.mkdir(parents=True)
        video = None
        size: tuple[int, int] | None = None
        rows: dict[str, list] = {c: [] for c in ("action", *DEFAULT_FEATURES)}
        episodes: dict[str, list[int]] = {}  # session -> its global frame indexes
        actions: list[tuple[float, float]] = []
        for s in selected:
            steering, throttle = s.label.get("steering"), s.label.get("throttle")
            if steering is None or throttle is None:
                report.problems.append(Problem(s.id, "no_steering", "a Twist-only label"))
                continue
            checked = _checked_source(ds, s)
            if isinstance(checked, Problem):
                report.problems.append(checked)
                continue
            if size is None:
                size = checked[1]
                four_cc = cv2.VideoWriter_fourcc(*"mp4v")
                video = cv2.VideoWriter(str(work / video_rel), four_cc, float(fps), size)
                if not video.isOpened():
                    raise UserError("OpenCV cannot write MP4 (mp4v) here; no LeRobot export")
            if checked[1] != size:
                report.problems.append(
                    Problem(s.id, "wrong_size", f"{checked[1]} px, the video's frames are {size}")
                )
                continue
            video.write(read_image_bgr(checked[0]))
            frames = episodes.setdefault(s.session, [])
            index = report.exported
            rows["action"].append([float(steering), float(throttle)])
            rows["timestamp"].append(len(frames) / fps)
            rows["frame_index"].append(len(frames))
            rows["episode_index"].append(list(episodes).index(s.session))
            rows["index"].append(index)
            rows["task_index"].append(0)
            frames.append(index)
            actions.append((float(steering), float(throttle)))
            report.exported += 1
            report.per_split[s.split] += 1
            report.per_session[s.session] += 1
        if video is not None:
            video.release()
        if report.exported == 0:
            raise EmptyExportError(report, len(selected))
        _write_lerobot_tables(work, pa, pq, rows, episodes, fps, key, task, actions)
        w, h = size
        features = {
            key: {
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h, "video.width": w, "video.codec": "mpeg4",
                    "video.pix_fmt": "yuv420p", "video.is_depth_map": False,
                    "video.fps": fps, "video.channels": 3, "has_audio": False,
                },
            },
            "action": {"dtype": "float32", "shape": [2], "names": ["steering", "throttle"]},
            **DEFAULT_FEATURES,
        }  # fmt: skip
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": "edgedrive",
            "total_episodes": len(episodes),
            "total_frames": report.exported,
            "total_tasks": 1,
            "chunks_size": 1000,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500,
            "fps": fps,
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": features,
        }
        (work / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        report.catalogs = len(episodes)
    return report


def _median_fps(samples: list[Sample]) -> float:
    """Frames per second from the median stamp interval within sessions, else 20."""
    import statistics

    last: dict[str, float] = {}
    gaps = []
    for s in samples:
        t = s.provenance.get("stamp")
        if not isinstance(t, int | float):
            continue
        if s.session in last and t > last[s.session]:
            gaps.append(t - last[s.session])
        last[s.session] = float(t)
    if not gaps:
        return 20.0
    return float(round(1.0 / statistics.median(gaps), 3))


def _write_lerobot_tables(work, pa, pq, rows, episodes, fps, key, task, actions) -> None:
    """data/, meta/episodes/, meta/tasks.parquet and meta/stats.json of a LeRobot export."""
    from edgedrive.data.importers.lerobot import DATA_PATH, EPISODES_PATH, TASKS_PATH

    data = pa.table(
        {
            "action": pa.array(rows["action"], type=pa.list_(pa.float32(), 2)),
            "timestamp": pa.array(rows["timestamp"], type=pa.float32()),
            "frame_index": pa.array(rows["frame_index"], type=pa.int64()),
            "episode_index": pa.array(rows["episode_index"], type=pa.int64()),
            "index": pa.array(rows["index"], type=pa.int64()),
            "task_index": pa.array(rows["task_index"], type=pa.int64()),
        }
    )
    data_rel = work / DATA_PATH.format(chunk_index=0, file_index=0)
    data_rel.parent.mkdir(parents=True)
    pq.write_table(data, data_rel)
    ep_cols: dict[str, list] = {
        "episode_index": [], "tasks": [], "length": [], "data/chunk_index": [],
        "data/file_index": [], "dataset_from_index": [], "dataset_to_index": [],
        f"videos/{key}/chunk_index": [], f"videos/{key}/file_index": [],
        f"videos/{key}/from_timestamp": [], f"videos/{key}/to_timestamp": [],
        "meta/episodes/chunk_index": [], "meta/episodes/file_index": [],
    }  # fmt: skip
    for n, frames in enumerate(episodes.values()):
        first, count = frames[0], len(frames)
        for col, v in (
            ("episode_index", n), ("tasks", [task]), ("length", count),
            ("data/chunk_index", 0), ("data/file_index", 0),
            ("dataset_from_index", first), ("dataset_to_index", first + count),
            (f"videos/{key}/chunk_index", 0), (f"videos/{key}/file_index", 0),
            (f"videos/{key}/from_timestamp", first / fps),
            (f"videos/{key}/to_timestamp", (first + count) / fps),
            ("meta/episodes/chunk_index", 0), ("meta/episodes/file_index", 0),
        ):  # fmt: skip
            ep_cols[col].append(v)
    ep_rel = work / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_rel.parent.mkdir(parents=True)
    pq.write_table(pa.table(ep_cols), ep_rel)
    # LeRobot reads tasks with pandas: the task strings are the frame's index.
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
    }  # fmt: skip
    tasks = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([task])})
    tasks = tasks.replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
    pq.write_table(tasks, work / TASKS_PATH)
    a = np.asarray(actions, dtype=np.float64)
    stats = {
        "action": {
            "min": a.min(0).tolist(), "max": a.max(0).tolist(), "mean": a.mean(0).tolist(),
            "std": a.std(0).tolist(), "count": [len(a)],
        }
    }  # fmt: skip
    (work / "meta" / "stats.json").write_text(json.dumps(stats, indent=4) + "\n")
