"""``edgedrive detect``: run a sign detector over photos, folders, bags and videos.

Inputs (each INPUT is classified by :func:`input_kind`):

* an image file (``.jpg``, ``.jpeg``, ``.png``, ``.bmp``, ``.webp``, ``.tif``, ``.tiff``);
* a folder of images (searched recursively, in sorted order; other files are counted, not read);
* a bag: a rosbag2 folder or an ``.mcap`` file, read with :func:`edgedrive.data.bag.read_bag`
  on its image topic (``sensor_msgs/Image`` or ``CompressedImage``; ``topic`` picks one when
  there are several);
* a video file that OpenCV opens (``.mp4``, ``.avi``, ``.mov``, ``.mkv``, ``.webm``, ``.m4v``).

Outputs under ``out``: the frames with boxes drawn (a PNG per image; for a bag or a video an MP4
by default, or a GIF, or a PNG per frame) and ``detections.json``: per frame its source (file,
or bag topic and log stamp in s, or video frame index and time in s), its size and the boxes
(xyxy in the frame's pixels, class name and id, score). Every frame that could not be decoded
is listed in ``undecoded`` with the reason, never dropped silently.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from edgedrive.errors import UserError
from edgedrive.eval.signs_config import DetectConfig
from edgedrive.signs import SIGN_CLASSES
from edgedrive.types import Detection

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
InputKind = Literal["image", "folder", "bag", "video"]
DETECTIONS_FILE = "detections.json"


@dataclass
class Frame:
    """One frame of an input: pixels (None when it could not be decoded) and where it is from."""

    source: str
    index: int
    bgr: np.ndarray | None = None
    error: str | None = None
    topic: str | None = None
    stamp: float | None = None  # bag log time or video time, s


@dataclass
class DetectReport:
    """What :func:`run_detect` did: frame counts per input and the files written."""

    frames: int = 0
    detections: int = 0
    undecoded: list[dict[str, Any]] = field(default_factory=list)
    other_files: int = 0  # files in input folders that are not images (not read)
    written: list[str] = field(default_factory=list)


def input_kind(path: Path) -> InputKind:
    """What an INPUT is; raises FileNotFoundError or ValueError naming it."""
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or directory")
    if path.is_dir():
        if (path / "metadata.yaml").is_file() or any(path.glob("*.mcap")):
            return "bag"
        return "folder"
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        return "bag"
    if suffix in IMAGE_SUFFIXES:
        return "image"
    if suffix in VIDEO_SUFFIXES:
        return "video"
    raise UserError(
        f"{path}: not an image ({', '.join(IMAGE_SUFFIXES)}), video "
        f"({', '.join(VIDEO_SUFFIXES)}), bag folder or .mcap file"
    )


def folder_images(folder: Path) -> tuple[list[Path], int]:
    """Image files under ``folder`` (recursive, sorted; links skipped) and the count of others."""
    images, others = [], 0
    for p in sorted(folder.rglob("*")):
        if p.is_symlink() or not p.is_file():
            continue
        if p.suffix.lower() in IMAGE_SUFFIXES:
            images.append(p)
        else:
            others += 1
    return images, others


def _read_image(p: Path, index: int) -> Frame:
    from edgedrive.data.dataset import ImageFileError, read_image_bgr

    try:
        return Frame(str(p), index, read_image_bgr(p))
    except (ImageFileError, OSError, ValueError) as err:
        return Frame(str(p), index, error=str(err))


def bag_image_topic(path: Path, topic: str | None) -> tuple[str, int]:
    """The image topic to read from a bag and its message count; ValueError lists the topics."""
    from edgedrive.data.bag import bag_info

    topics = bag_info(path, check=False)["topics"]
    images = {t: v for t, v in topics.items() if v["type"] in IMAGE_TYPES}
    listing = ", ".join(f"{t} ({v['type']})" for t, v in sorted(topics.items())) or "none"
    if topic is not None:
        if topic not in images:
            raise UserError(f"{path}: no image topic {topic!r} (topics: {listing})")
        return topic, int(images[topic]["count"])
    if len(images) != 1:
        what = "no image topic" if not images else "several image topics; pick one with --topic"
        raise UserError(f"{path}: {what} (topics: {listing})")
    ((name, info),) = images.items()
    return name, int(info["count"])


def _bag_frames(path: Path, topic: str, count: int, every: int) -> Iterator[Frame]:
    from edgedrive.data.bag import BagError, read_bag
    from edgedrive.perception.preprocess import to_bgr

    k = -1
    try:
        for m in read_bag(path, [topic]):
            k += 1
            if k % every:
                continue
            try:
                bgr = to_bgr(m.msg.data, m.msg.encoding)
                yield Frame(str(path), k, bgr, topic=topic, stamp=m.stamp)
            except (ValueError, TypeError, AttributeError) as err:
                yield Frame(str(path), k, error=str(err), topic=topic, stamp=m.stamp)
    except BagError as err:
        # The reader cannot go past a message it cannot decode: that one and every later
        # frame of the topic are lost, and each is reported.
        for j in range(k + 1, max(count, k + 2)):
            if j % every == 0:
                yield Frame(str(path), j, error=f"bag reading stopped: {err}", topic=topic)


def _video_frames(path: Path, every: int) -> Iterator[Frame]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        yield Frame(str(path), 0, error="OpenCV could not open the video")
        return
    fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
    expected = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    k = -1
    try:
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            k += 1
            if k % every == 0:
                yield Frame(str(path), k, bgr, stamp=k / fps if fps > 0 else None)
    finally:
        cap.release()
    for j in range(k + 1, expected):  # frames the container lists but OpenCV could not read
        if j % every == 0:
            yield Frame(str(path), j, error=f"video ended after {k + 1} of {expected} frames")


def video_fps(path: Path) -> float | None:
    cap = cv2.VideoCapture(str(path))
    try:
        fps = cap.get(cv2.CAP_PROP_FPS) if cap.isOpened() else 0.0
    finally:
        cap.release()
    return float(fps) if fps and math.isfinite(fps) and 0 < fps <= 240 else None


def draw_boxes(bgr: np.ndarray, dets: Sequence[Detection]) -> np.ndarray:
    """A copy of ``bgr`` with boxes and "class score" captions; lines scale with the frame."""
    img = bgr.copy()
    scale = max(img.shape[:2]) / 640.0
    thick = max(1, int(round(2 * scale)))
    font = max(0.4, 0.5 * scale)
    for d in dets:
        hue = int(180 * (d.class_id % len(SIGN_CLASSES)) / len(SIGN_CLASSES))
        hsv = np.uint8([[[hue, 220, 255]]])
        color = tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0])
        p1 = (int(round(d.x1)), int(round(d.y1)))
        p2 = (int(round(d.x2)), int(round(d.y2)))
        cv2.rectangle(img, p1, p2, color, thick)
        text = f"{d.label or SIGN_CLASSES[d.class_id]} {d.confidence:.2f}"
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font, thick)
        y = p1[1] - 2 if p1[1] - th - base - 2 >= 0 else p1[1] + th + 2
        cv2.rectangle(img, (p1[0], y - th - base), (p1[0] + tw, y + base), color, -1)
        cv2.putText(img, text, (p1[0], y), cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0), thick)
    return img


class _Animation:
    """Frames collected into an MP4 (written as they come) or a GIF (written at the end)."""

    def __init__(self, path: Path, kind: str, fps: float, gif_width: int) -> None:
        self.path, self.kind, self.fps, self.gif_width = path, kind, fps, gif_width
        self.frames: list[np.ndarray] = []
        self.writer: Any = None
        self.size: tuple[int, int] | None = None

    def add(self, img: np.ndarray) -> None:
        if self.kind == "gif":
            h = int(round(img.shape[0] * self.gif_width / img.shape[1]))
            self.frames.append(cv2.resize(img, (self.gif_width, h), interpolation=cv2.INTER_AREA))
            return
        if self.writer is None:
            self.size = (img.shape[1] // 2 * 2, img.shape[0] // 2 * 2)  # even for codecs
            fourcc = cv2.VideoWriter_fourcc(*"mp4v")
            self.writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, self.size)
            if not self.writer.isOpened():
                raise OSError(f"{self.path}: OpenCV could not open an MP4 writer")
        if (img.shape[1], img.shape[0]) != self.size:
            img = cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
        self.writer.write(img)

    def close(self) -> bool:
        """Finish the file; False when no frame came (nothing written)."""
        if self.kind == "gif":
            if not self.frames:
                return False
            from edgedrive.media import write_gif

            write_gif(self.path, self.frames, fps=self.fps, width=self.gif_width)
            return True
        if self.writer is None:
            return False
        self.writer.release()
        return True


def _unique(path: Path, taken: set[Path]) -> Path:
    p, n = path, 2
    while p in taken:
        p = path.with_name(f"{path.stem}_{n}{path.suffix}")
        n += 1
    taken.add(p)
    return p


def _frame_record(f: Frame, dets: Sequence[Detection], drawn: str | None) -> dict[str, Any]:
    assert f.bgr is not None
    rec: dict[str, Any] = {"source": f.source, "frame": f.index}
    if f.topic is not None:
        rec["topic"] = f.topic
    if f.stamp is not None:
        rec["stamp_s"] = round(f.stamp, 6)
    rec["width"], rec["height"] = int(f.bgr.shape[1]), int(f.bgr.shape[0])
    if drawn is not None:
        rec["drawn"] = drawn
    rec["detections"] = [
        {
            "class": d.label or SIGN_CLASSES[d.class_id],
            "class_id": d.class_id,
            "score": round(d.confidence, 4),
            "box_xyxy_px": [round(v, 2) for v in (d.x1, d.y1, d.x2, d.y2)],
        }
        for d in dets
    ]
    return rec


def run_detect(
    detector: Any,
    inputs: Sequence[str | Path],
    out: str | Path,
    cfg: DetectConfig,
    model: str = "",
    progress: bool = True,
) -> DetectReport:
    """Run ``detector`` (``detect(bgr) -> list[Detection]``) over ``inputs``; write into ``out``.

    Every input is checked (kind, bag topic) before the first frame is read.
    """
    from edgedrive.progress import progress_bar

    out = Path(out)
    plan: list[tuple[Path, InputKind, Any]] = []
    report = DetectReport()
    total = 0
    for raw in inputs:
        p = Path(raw)
        kind = input_kind(p)
        if kind == "folder":
            images, others = folder_images(p)
            report.other_files += others
            plan.append((p, kind, images))
            total += len(images)
        elif kind == "bag":
            topic, count = bag_image_topic(p, cfg.topic)
            plan.append((p, kind, (topic, count)))
            total += -(-count // cfg.every)
        else:
            plan.append((p, kind, None))
            total += 1
    out.mkdir(parents=True, exist_ok=True)
    taken: set[Path] = set()
    records: list[dict[str, Any]] = []
    bar = progress_bar(total=total or None, desc="detect", unit="frame", disable=not progress)
    try:
        for p, kind, extra in plan:
            still = kind in ("image", "folder")
            fmt = cfg.format if cfg.format != "auto" else ("png" if still else "mp4")
            anim = None
            if fmt in ("gif", "mp4") and not still:
                fps = cfg.fps or (video_fps(p) if kind == "video" else None) or 10.0
                dest = _unique(out / f"{p.name or 'input'}.{fmt}", taken)
                anim = _Animation(dest, fmt, fps / cfg.every if kind == "video" else fps,
                                  cfg.gif_width)  # fmt: skip
            if kind == "image":
                frames: Iterator[Frame] = iter([_read_image(p, 0)])
            elif kind == "folder":
                frames = (_read_image(f, i) for i, f in enumerate(extra))
            elif kind == "bag":
                frames = _bag_frames(p, extra[0], extra[1], cfg.every)
            else:
                frames = _video_frames(p, cfg.every)
            for f in frames:
                bar.update(1)
                if f.bgr is None:
                    report.undecoded.append(
                        {k: v for k, v in (("source", f.source), ("frame", f.index),
                                           ("topic", f.topic), ("reason", f.error))
                         if v is not None}
                    )  # fmt: skip
                    continue
                dets = detector.detect(f.bgr)
                report.frames += 1
                report.detections += len(dets)
                drawn = None
                if fmt == "png" or (anim is not None):
                    img = draw_boxes(f.bgr, dets)
                    if anim is not None:
                        anim.add(img)
                        drawn = anim.path.name
                    else:
                        drawn = _png_name(out, p, kind, f, taken)
                        _write_png(out / drawn, img)
                        report.written.append(drawn)
                records.append(_frame_record(f, dets, drawn))
            if anim is not None and anim.close():
                report.written.append(anim.path.name)
    finally:
        bar.close()
    doc = {
        "model": model,
        "detector": type(detector).__name__,
        "conf": cfg.conf,
        "inputs": [str(p) for p, _, _ in plan],
        "frames": report.frames,
        "detections": report.detections,
        "undecoded_frames": len(report.undecoded),
        "other_files_skipped": report.other_files,
        "box_convention": "xyxy in the frame's pixels, x right, y down",
        "per_frame": records,
        "undecoded": report.undecoded,
    }
    (out / DETECTIONS_FILE).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    report.written.append(DETECTIONS_FILE)
    return report


def _png_name(out: Path, src: Path, kind: InputKind, f: Frame, taken: set[Path]) -> str:
    if kind == "image":
        name = Path(src.stem + ".png")
    elif kind == "folder":
        name = Path(src.name) / Path(f.source).relative_to(src).with_suffix(".png")
    else:
        name = Path(src.name) / f"frame_{f.index:06d}.png"
    return str(_unique(out / name, taken).relative_to(out))


def _write_png(path: Path, img: np.ndarray) -> None:
    from edgedrive.media import write_png

    write_png(path, img)
