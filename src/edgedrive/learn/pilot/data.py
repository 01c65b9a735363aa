"""Drive datasets for pilot training: samples, the per-session split, and decoded frames.

Samples are read through ``edgedrive.data.dataset.Dataset``, so ranges excluded with
``dataset exclude`` are left out (and counted). The split is the dataset's own ``split``
field, assigned per session when the dataset was built (``data.dataset.split_for_session``),
never per frame: frames of one session are near-duplicates, and a per-frame split would
score the model on frames it has all but seen. Frames are decoded once into the network's
uint8 input with ``perception.pilot.pilot_input_u8``, the runtime's own function.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.errors import UserError
from edgedrive.perception.pilot import PilotSpec, pilot_input_u8

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DriveSample:
    """One labelled frame: image file, normalised steering and throttle, split, and the
    session (prefixed with its dataset's folder name when several are aggregated)."""

    id: str
    image: Path
    steering: float
    throttle: float
    split: str
    session: str
    #: Index of the dataset (in ``DriveData.datasets``) the sample comes from.
    source: int = 0


@dataclass
class DriveData:
    """The samples of one or more drive datasets and what was left out (reason -> count)."""

    samples: list[DriveSample]
    frame_size: tuple[int, int]  # (width, height) px of the datasets' frames
    skipped: Counter = field(default_factory=Counter)
    excluded: int = 0
    datasets: list[str] = field(default_factory=list)

    def split(self, name: str) -> list[DriveSample]:
        return [s for s in self.samples if s.split == name]

    def source_names(self) -> list[str]:
        """A short name per dataset: its folder's name, made unique with its position."""
        names = [Path(d).name or str(d) for d in self.datasets]
        return [n if names.count(n) == 1 else f"{n}#{i}" for i, n in enumerate(names)]

    def summary(self) -> dict[str, Any]:
        """Frames and sessions per split, for metrics.json."""
        out: dict[str, Any] = {}
        for sp in ("train", "val", "test"):
            ss = self.split(sp)
            out[sp] = {"frames": len(ss), "sessions": len({s.session for s in ss})}
        return out


def read_drive_data(data_dirs: list[str | Path]) -> DriveData:
    """Open drive datasets; a wrong task, a sample without steering/throttle labels or frames
    of different aspect ratios raise a UserError naming the dataset."""
    from edgedrive.data.dataset import Dataset, Task

    if not data_dirs:
        raise UserError("no drive dataset given (--data DATASET)")
    samples: list[DriveSample] = []
    skipped: Counter = Counter()
    excluded = 0
    frame_size: tuple[int, int] | None = None
    prefix = len(data_dirs) > 1
    for k, d in enumerate(data_dirs):
        ds = Dataset.open(d)
        if ds.task is not Task.DRIVE:
            raise UserError(f"{ds.root}: task: expected 'drive', got {ds.task.value!r}")
        excluded += len(getattr(ds, "excluded", []))
        size = ds.image_size
        for s in ds:
            if getattr(s, "excluded", False):  # older readers mark instead of filtering
                excluded += 1
                continue
            steering, throttle = s.label.get("steering"), s.label.get("throttle")
            if steering is None or throttle is None:
                raise UserError(
                    f"{ds.root}: sample {s.id} (samples.jsonl line {s.line}) has no "
                    "steering/throttle label (a Twist-only dataset); pilots train on a car's "
                    "normalised steering and throttle"
                )
            if size is None:
                size = ds.expected_size(s)
            samples.append(
                DriveSample(
                    id=s.id,
                    image=ds.image_path(s),
                    steering=float(steering),
                    throttle=float(throttle),
                    split=s.split,
                    session=f"{ds.root.name}/{s.session}" if prefix else s.session,
                    source=k,
                )
            )
        if size is not None:
            if frame_size is None:
                frame_size = (int(size[0]), int(size[1]))
            elif size[0] * frame_size[1] != size[1] * frame_size[0]:
                raise UserError(
                    f"{ds.root}: frames are {size[0]}x{size[1]} px, another aspect ratio than "
                    f"the first dataset's {frame_size[0]}x{frame_size[1]}"
                )
    if frame_size is None:
        raise UserError(f"{', '.join(map(str, data_dirs))}: no frame size in the datasets")
    return DriveData(samples, frame_size, skipped, excluded, [str(d) for d in data_dirs])


def decode_frames(
    samples: list[DriveSample], spec: PilotSpec, *, progress: bool = False
) -> tuple[list[DriveSample], np.ndarray, Counter]:
    """Every readable sample's network input, uint8 (N, H, W, 3); unreadable files counted
    (reason -> count) and left out with a warning, never silently."""
    from edgedrive.data.dataset import ImageFileError, read_image_bgr
    from edgedrive.progress import progress_bar

    kept: list[DriveSample] = []
    images: list[np.ndarray] = []
    skipped: Counter = Counter()
    for s in progress_bar(samples, desc="decode", disable=not progress, leave=False):
        try:
            bgr = read_image_bgr(s.image)
        except ImageFileError as err:
            skipped[f"unreadable image ({err.reason})"] += 1
            log.warning("%s: %s; sample %s skipped", s.image, err, s.id)
            continue
        images.append(pilot_input_u8(bgr, spec, source=str(s.image)))
        kept.append(s)
    shape = (0, spec.input_height, spec.input_width, 3)
    return kept, (np.stack(images) if images else np.empty(shape, np.uint8)), skipped


def targets(samples: list[DriveSample], outputs: tuple[str, ...]) -> np.ndarray:
    """float32 (N, len(outputs)) labels in the graph's column order."""
    cols = [[getattr(s, o) for o in outputs] for s in samples]
    return np.asarray(cols, dtype=np.float32).reshape(-1, len(outputs))
