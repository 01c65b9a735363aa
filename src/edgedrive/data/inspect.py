"""Dataset inspection: ``info`` (counts and label histograms), ``preview`` (a contact sheet with
the labels drawn) and ``validate`` (every offending file with its reason).

Each returns data (or raises, naming the file); ``edgedrive dataset info|preview|validate``
(``cli/data.py``) prints them and picks the exit code. ``validate`` works on edgedrive datasets
and directly on ``xy_`` and YOLO folders (it runs the importers' parsers without writing).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from edgedrive.data.dataset import (
    HEADER_FILE,
    IMAGES_DIR,
    SAMPLES_FILE,
    SPLITS,
    Dataset,
    ImageFileError,
    Problem,
    Sample,
    Task,
    check_label,
    default_sign_classes,
    exclusions,
    image_header_size,
    is_dataset_dir,
    parse_header,
    parse_samples,
    probe_image,
    read_image_bgr,
    safe_path,
)
from edgedrive.data.importers import (
    XY_NAME,
    Excluded,
    Item,
    iter_xy_folder,
    iter_yolo_folder,
    read_yolo_classes,
)
from edgedrive.errors import UserError
from edgedrive.progress import progress_bar

# --------------------------------------------------------------------------------------------
# Text histograms
# --------------------------------------------------------------------------------------------


def text_histogram(
    values: Sequence[float],
    bins: int = 12,
    value_range: tuple[float, float] | None = None,
    width: int = 40,
    fmt: str = "{:8.2f}",
) -> list[str]:
    """Lines ``[lo, hi) count ####`` of a histogram of ``values``, bars scaled to ``width``."""
    if len(values) == 0:
        return ["  (no values)"]
    counts, edges = np.histogram(np.asarray(values, dtype=float), bins=bins, range=value_range)
    peak = max(int(counts.max()), 1)
    out = []
    for c, lo, hi in zip(counts, edges[:-1], edges[1:], strict=True):
        bar = "#" * round(width * int(c) / peak)
        out.append(f"  [{fmt.format(lo)}, {fmt.format(hi)}) {int(c):6d} {bar}")
    return out


def count_bars(counts: Iterable[tuple[str, int]], width: int = 40) -> list[str]:
    """Lines ``name count ####`` for named counts (e.g. classes)."""
    items = list(counts)
    if not items:
        return ["  (none)"]
    peak = max((n for _, n in items), default=1) or 1
    pad = max(len(k) for k, _ in items)
    return [f"  {k:<{pad}} {n:6d} {'#' * round(width * n / peak)}" for k, n in items]


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------


@dataclass(slots=True)
class DatasetInfo:
    """Counts and label value lists of a dataset (pixel values in image px)."""

    path: str
    task: str
    classes: list[str]
    image_size: tuple[int, int] | None
    num_samples: int
    per_split: dict[str, int]
    per_session: dict[str, tuple[str, int]]  # session -> (split, samples)
    per_condition: dict[str, int]
    values: dict[str, list[float]] = field(default_factory=dict)
    class_counts: dict[str, int] = field(default_factory=dict)
    boxes_per_image: dict[int, int] = field(default_factory=dict)
    # Images whose header disagrees with the index (or that cannot be read): every label of
    # such a sample would be placed in the wrong pixels.
    problems: list[Problem] = field(default_factory=list)
    # Frames left out by `dataset exclude`, per session, and the exclusions in force.
    excluded: dict[str, int] = field(default_factory=dict)
    exclusions: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "task": self.task,
            "classes": self.classes,
            "image_size": list(self.image_size) if self.image_size else None,
            "num_samples": self.num_samples,
            "per_split": self.per_split,
            "per_session": {
                k: {"split": s, "samples": n} for k, (s, n) in self.per_session.items()
            },
            "per_condition": self.per_condition,
            "class_counts": self.class_counts,
            "boxes_per_image": self.boxes_per_image,
            "problems": [str(p) for p in self.problems],
            "excluded": self.excluded,
            "exclusions": self.exclusions,
        }


def info(path: str | Path, check_images: bool = True) -> DatasetInfo:
    """Summarize a dataset: counts per split, session and condition; label value lists.

    ``check_images`` reads every image's header (not its pixels) and lists those whose size
    is not the index's, or that are missing or unsafe, in ``problems``.
    """
    ds = Dataset.open(path)
    problems: list[Problem] = []
    per_split = {s: 0 for s in SPLITS}
    sess: dict[str, list[Any]] = {}
    cond: Counter[str] = Counter()
    values: dict[str, list[float]] = {}
    classes: Counter[int] = Counter()
    per_image: Counter[int] = Counter()
    for s in ds:
        if check_images:
            try:
                ds.header_size(s)
            except ImageFileError as err:
                problems.append(Problem(err.path, err.reason, err.detail))
        per_split[s.split] += 1
        sess.setdefault(s.session, [s.split, 0])[1] += 1
        cond[str(s.provenance.get("condition") or "-")] += 1
        if ds.task is Task.LINE:
            values.setdefault("x", []).append(s.label["x"])
            values.setdefault("y", []).append(s.label["y"])
        elif ds.task is Task.DRIVE:
            for k in ("steering", "throttle", "linear_x", "angular_z"):
                if k in s.label:
                    values.setdefault(k, []).append(s.label[k])
        else:
            boxes = s.boxes()
            per_image[len(boxes)] += 1
            for c, x1, _y1, x2, _y2 in boxes:
                classes[c] += 1
                values.setdefault("box_width", []).append(x2 - x1)
    names = ds.classes
    return DatasetInfo(
        path=str(ds.root),
        task=ds.task.value,
        classes=names,
        image_size=ds.image_size,
        num_samples=len(ds),
        per_split=per_split,
        per_session={k: (v[0], v[1]) for k, v in sorted(sess.items())},
        per_condition=dict(sorted(cond.items())),
        values=values,
        class_counts={names[i]: classes.get(i, 0) for i in range(len(names))},
        boxes_per_image=dict(sorted(per_image.items())),
        problems=problems,
        excluded=dict(sorted(Counter(smp.session for smp, _ in ds.excluded).items())),
        exclusions=[x.describe() for x in ds.exclusions],
    )


def format_info(inf: DatasetInfo) -> str:
    """The human summary of :func:`info`."""
    size = f"{inf.image_size[0]}x{inf.image_size[1]} px" if inf.image_size else "mixed sizes"
    out = [f"{inf.path}: {inf.task} dataset, {inf.num_samples} samples, {size}"]
    out.append("splits: " + ", ".join(f"{k} {v}" for k, v in inf.per_split.items()))
    out.append(f"sessions ({len(inf.per_session)}):")
    out += [
        f"  {k:<30} {sp:<5} {n:6d}"
        + (f"  ({inf.excluded[k]} excluded)" if inf.excluded.get(k) else "")
        for k, (sp, n) in inf.per_session.items()
    ]
    gone = sorted(set(inf.excluded) - set(inf.per_session))
    out += [f"  {k:<30} {'-':<5} {0:6d}  ({inf.excluded[k]} excluded)" for k in gone]
    if inf.exclusions:
        n = sum(inf.excluded.values())
        out.append(
            f"excluded: {n} frames, not counted above nor used in training "
            "(`edgedrive dataset include` takes one back):"
        )
        out += [f"  {x}" for x in inf.exclusions]
    out.append("conditions:")
    out += count_bars(inf.per_condition.items())
    w, h = inf.image_size or (None, None)
    if inf.task == "line":
        out.append("x (crop px):")
        out += text_histogram(inf.values.get("x", []), 12, (0.0, float(w or 960)))
        out.append("y (crop px):")
        out += text_histogram(inf.values.get("y", []), 8, (0.0, float(h or 224)))
    elif inf.task == "drive":
        for k, v in inf.values.items():
            rng = (-1.0, 1.0) if k in ("steering", "throttle") else None
            out.append(f"{k}:")
            out += text_histogram(v, 10, rng)
    else:
        out.append("boxes per class:")
        out += count_bars(inf.class_counts.items())
        out.append(
            "boxes per image: " + ", ".join(f"{k}: {v}" for k, v in inf.boxes_per_image.items())
        )
        out.append("box width (px):")
        out += text_histogram(inf.values.get("box_width", []), 8)
    if inf.problems:
        reasons = Counter(p.reason for p in inf.problems)
        out.append(
            f"PROBLEMS: {len(inf.problems)} images ("
            + ", ".join(f"{r} {n}" for r, n in sorted(reasons.items()))
            + "); `edgedrive dataset validate` checks everything:"
        )
        out += [f"  {p}" for p in inf.problems[:20]]
        if len(inf.problems) > 20:
            out.append(f"  ... and {len(inf.problems) - 20} more")
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
# preview
# --------------------------------------------------------------------------------------------

_RED = (0, 0, 255)
_GREEN = (0, 200, 0)
_YELLOW = (0, 220, 255)
_WHITE = (255, 255, 255)


def pick_evenly(samples: Sequence[Sample], n: int) -> list[Sample]:
    """``n`` samples spread evenly over ``samples`` (deterministic; all when fewer)."""
    if n >= len(samples):
        return list(samples)
    idx = np.linspace(0, len(samples) - 1, n).round().astype(int)
    return [samples[i] for i in idx]


def draw_label(image: np.ndarray, sample: Sample, task: Task, classes: Sequence[str]) -> np.ndarray:
    """A copy of ``image`` (BGR) with the sample's label drawn in image px."""
    img = image.copy()
    h, w = img.shape[:2]
    t = max(1, round(w / 320))
    if task is Task.LINE:
        x, y = sample.point()
        cv2.line(img, (w // 2, 0), (w // 2, h), _WHITE, 1)
        cv2.circle(img, (round(x), round(y)), 6 * t, _RED, -1)
    elif task is Task.BOXES:
        for c, x1, y1, x2, y2 in sample.boxes():
            name = classes[c] if c < len(classes) else f"?{c}"
            cv2.rectangle(img, (round(x1), round(y1)), (round(x2), round(y2)), _GREEN, t)
            cv2.putText(
                img,
                name,
                (round(x1), max(12, round(y1) - 4)),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4 * t,
                _GREEN,
                t,
                cv2.LINE_AA,
            )
    else:
        lab = sample.label
        steer = lab.get("steering", lab.get("angular_z", 0.0))
        # Positive steering turns left: the arrow leans left (image x decreases).
        base = (w // 2, h - 4)
        length = h * 0.6
        ang = float(np.clip(steer, -1.0, 1.0)) * np.pi / 3
        tip = (round(base[0] - length * np.sin(ang)), round(base[1] - length * np.cos(ang)))
        cv2.arrowedLine(img, base, tip, _YELLOW, 2 * t, cv2.LINE_AA)
        text = " ".join(f"{k}={v:+.2f}" for k, v in lab.items())
        cv2.putText(
            img, text, (4, 14 * t), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * t, _YELLOW, t, cv2.LINE_AA
        )
    return img


def _folder_samples(
    p: Path, fmt: str
) -> tuple[list[Sample], Task, list[str], dict[str, np.ndarray]]:
    """The samples of an xy_ or YOLO folder as preview draws them: (samples, task, classes,
    pixels of the images that had to be resized). Files that validate would report are left
    out; an xy_ folder of another size than the crop (JetBot's 224x224) is shown rescaled."""
    if fmt == "xy":
        task, classes = Task.LINE, []
        items = iter_xy_folder(p, rescale=True)
    else:
        task = Task.BOXES
        classes = read_yolo_classes(p) or default_sign_classes()
        items = iter_yolo_folder(p, classes, missing_label="empty")
    samples, pixels = [], {}
    for it in items:
        if not isinstance(it, Item):
            continue
        sid = it.sample_id or it.path.stem
        w, h = it.size if it.image is None else (it.image.shape[1], it.image.shape[0])
        samples.append(Sample(sid, str(it.path), it.session, "-", it.label, it.provenance, w, h))
        if it.image is not None:
            pixels[sid] = it.image
    return samples, task, classes, pixels


def preview(
    path: str | Path,
    out_png: str | Path,
    n: int = 16,
    *,
    split: str | None = None,
    cols: int = 4,
    thumb_width: int = 320,
) -> Path:
    """Write a contact sheet PNG of ``n`` evenly spread samples with labels drawn; returns it.

    ``path`` is an edgedrive dataset, an xy_ folder or a YOLO folder (what ``validate``
    accepts). Each tile is captioned with id, split and session. A sample whose image cannot
    be read gets a red tile saying so (it is shown, not dropped).
    """
    p = Path(path)
    fmt = detect_format(p)
    if fmt == "edgedrive":
        ds = Dataset.open(p)
        pool = ds.samples if split is None else ds.split(split)
        task, classes, size = ds.task, ds.classes, ds.image_size
        pixels: dict[str, np.ndarray] = {}

        def load(s: Sample) -> np.ndarray:
            return ds.load_image(s)
    else:
        if split is not None:
            raise UserError(f"{p}: --split is for edgedrive datasets; a {fmt} folder has none")
        pool, task, classes, pixels = _folder_samples(p, fmt)
        size = None

        def load(s: Sample) -> np.ndarray:
            return pixels[s.id] if s.id in pixels else read_image_bgr(s.image)

    chosen = pick_evenly(pool, n)
    if not chosen:
        raise UserError(f"{p}: no samples to preview" + (f" in split {split!r}" if split else ""))
    return contact_sheet(chosen, load, task, classes, size, out_png, cols, thumb_width)


def contact_sheet(
    chosen: Sequence[Sample],
    load,
    task: Task,
    classes: Sequence[str],
    size: tuple[int, int] | None,
    out_png: str | Path,
    cols: int = 4,
    thumb_width: int = 320,
) -> Path:
    """Write ``chosen`` as a PNG grid of labelled tiles, captioned with id, split and session;
    ``load(sample)`` gives the BGR image. A sample whose image cannot be read gets a red tile
    saying so (it is shown, not dropped)."""
    size = size or (chosen[0].width or 320, chosen[0].height or 240)
    tw = thumb_width
    th = max(1, round(tw * size[1] / size[0]))
    cap = 16
    tiles = []
    for s in chosen:
        try:
            img = draw_label(load(s), s, task, classes)
            tile = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
        except ImageFileError as err:
            tile = np.full((th, tw, 3), (0, 0, 160), np.uint8)
            cv2.putText(tile, err.reason, (4, th // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _WHITE, 1)
        strip = np.zeros((cap, tw, 3), np.uint8)
        cv2.putText(
            strip,
            f"{s.id} [{s.split}] {s.session}"[:48],
            (3, 12),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.38,
            _WHITE,
            1,
            cv2.LINE_AA,
        )
        tiles.append(np.vstack([tile, strip]))
    cols = max(1, min(cols, len(tiles)))
    blank = np.zeros_like(tiles[0])
    while len(tiles) % cols:
        tiles.append(blank)
    rows = [np.hstack(tiles[i : i + cols]) for i in range(0, len(tiles), cols)]
    sheet = np.vstack(rows)
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), sheet):
        raise OSError(f"{out}: OpenCV could not write the PNG")
    return out


# --------------------------------------------------------------------------------------------
# validate
# --------------------------------------------------------------------------------------------


@dataclass(slots=True)
class ValidationReport:
    """Every problem found, by file; ``ok`` is False when there is any problem."""

    path: str
    fmt: str
    checked: int = 0
    problems: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)
    excluded: Counter[str] = field(default_factory=Counter)

    @property
    def ok(self) -> bool:
        return not self.problems

    def by_reason(self) -> dict[str, int]:
        return dict(sorted(Counter(p.reason for p in self.problems).items()))

    def summary(self) -> str:
        head = (
            f"{self.path} ({self.fmt}): {self.checked} samples checked, "
            f"{len(self.problems)} problems"
            + (f", {len(self.warnings)} warnings" if self.warnings else "")
        )
        lines = [head]
        lines += [f"  {r}: {n}" for r, n in self.by_reason().items()]
        lines += [f"  excluded {r}: {n}" for r, n in sorted(self.excluded.items())]
        lines += [f"ERROR {p}" for p in self.problems]
        lines += [f"warning {p}" for p in self.warnings]
        lines.append("OK" if self.ok else "FAILED")
        return "\n".join(lines)


def detect_format(path: str | Path) -> str:
    """'edgedrive', 'yolo' or 'xy' for a directory; raises ``ValueError`` if none fits."""
    p = Path(path)
    if not p.is_dir():
        raise UserError(f"{p}: not a directory")
    if is_dataset_dir(p) or (p / SAMPLES_FILE).is_file():
        return "edgedrive"
    if (p / "labels").is_dir() or read_yolo_classes(p) is not None:
        return "yolo"
    if any(XY_NAME.match(f.name) for f in p.rglob("xy_*")):
        return "xy"
    raise UserError(
        f"{p}: not an edgedrive dataset ({HEADER_FILE}), a YOLO folder (labels/) or an xy_ folder"
    )


def _validate_edgedrive(
    root: Path, report: ValidationReport, decode: bool, progress: bool = False
) -> None:
    header = parse_header(root / HEADER_FILE, report.problems)
    if header is None:
        return
    samples = parse_samples(root, header, report.problems)
    exclusions.read_log(root, report.problems)
    report.checked = len(samples)
    task = Task.parse(header.task)
    fixed = tuple(header.image_size) if header.image_size else None
    indexed: set[Path] = set()
    bar = progress_bar(samples, desc="dataset validate", unit="image", disable=not progress)
    for s in bar:
        where = str(root / SAMPLES_FILE)
        try:
            img = safe_path(root, s.image)  # no link, nothing outside the dataset
            indexed.add(img.resolve())
            # The header alone gives the size; decoding also finds corrupt and truncated data.
            size = probe_image(img) if decode else image_header_size(img)
        except ImageFileError as err:
            report.problems.append(
                Problem(err.path, err.reason, f"{err.detail} (sample {s.id}, line {s.line})")
            )
            continue
        stated = (s.width, s.height) if s.width and s.height else fixed
        if stated is not None and size != stated:
            report.problems.append(
                Problem(
                    str(img),
                    "wrong_size",
                    f"image is {size[0]}x{size[1]} but the index says {stated[0]}x{stated[1]} (sample {s.id})",
                )
            )
            continue
        try:
            check_label(
                task, s.label, size, len(header.classes) or None, source=f"id {s.id}: label"
            )
        except ValueError as err:
            reason = "unknown_class" if "unknown class" in str(err) else "label_outside_image"
            report.problems.append(Problem(where, reason, str(err), s.line))
    img_dir = root / IMAGES_DIR
    if img_dir.is_dir():
        for f in sorted(img_dir.rglob("*")):
            if f.is_file() and f.resolve() not in indexed:
                report.warnings.append(Problem(str(f), "unindexed_image", "not in samples.jsonl"))


def _collect(items: Iterable[Item | Problem | Excluded], report: ValidationReport) -> list[Item]:
    good: list[Item] = []
    for it in items:
        if isinstance(it, Problem):
            report.problems.append(it)
        elif isinstance(it, Excluded):
            report.excluded[it.reason] += 1
        else:
            good.append(it)
    return good


def validate(
    path: str | Path,
    fmt: str = "auto",
    *,
    classes: Sequence[str] | None = None,
    decode: bool = True,
    progress: bool = False,
) -> ValidationReport:
    """Check a dataset and list every offending file with its reason.

    ``fmt`` is 'auto', 'edgedrive', 'xy' or 'yolo'. Finds: corrupt/truncated images (each image
    is fully decoded unless ``decode=False``; then its header is read), images declaring too
    many pixels, symbolic links and paths leaving the folder (``symlink``, ``outside_root``),
    images whose size is not the index's, missing files, xy_ names that do not parse, labels
    outside the image, duplicate ids, unknown classes, a bad dataset.json format/version and
    malformed samples.jsonl lines (by line number), and sessions split across splits.
    ``progress`` shows a bar on stderr (images checked).
    """
    p = Path(path)
    fmt = detect_format(p) if fmt == "auto" else fmt
    report = ValidationReport(str(p), fmt)

    def bar(items: Iterable[Any]) -> Iterable[Any]:
        return progress_bar(items, desc="dataset validate", unit="file", disable=not progress)

    if fmt == "edgedrive":
        _validate_edgedrive(p, report, decode, progress)
    elif fmt == "xy":
        good = _collect(bar(iter_xy_folder(p)), report)
        uids: dict[str, Item] = {}
        for it in good:
            uid = it.provenance["uuid"]
            if uid in uids:
                report.problems.append(
                    Problem(
                        str(it.path), "duplicate_id", f"uuid {uid} also in {uids[uid].path.name}"
                    )
                )
            uids.setdefault(uid, it)
        report.checked = len(good)
    elif fmt == "yolo":
        names = (
            list(classes)
            if classes is not None
            else (read_yolo_classes(p) or default_sign_classes())
        )
        good = _collect(bar(iter_yolo_folder(p, names)), report)
        report.checked = len(good)
    else:
        raise UserError(f"unknown format {fmt!r}; expected auto, edgedrive, xy or yolo")
    return report
