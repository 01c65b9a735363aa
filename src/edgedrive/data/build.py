"""Build a dataset from bags: synchronize the camera with the labels, and write samples.

* ``line``: each camera frame paired with the simulator's ground truth (same stamp); the label is
  the ground-truth line point in crop pixels and the image is the contract crop.
* ``drive``: each camera frame paired with the driving command by ApproximateTime (seed 001: queue
  10, slop 0.2 s); the label is the Twist (linear_x, angular_z) or the car's steering/throttle.

Every frame is accounted for. Frames are skipped only with a reason that is counted and reported
(line not visible, unmatched by the synchronizer, subsampled with ``every``), and ``strict=True``
turns a skip into an error (except subsampling, which the user asked for).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from edgedrive.data.bag import read_bag
from edgedrive.data.bag_messages import DEFAULT_TOPICS
from edgedrive.data.dataset import DatasetWriter, LabelError, Problem, Task
from edgedrive.data.importers import ImportReport
from edgedrive.data.sync import ApproximateTimeSync, sync_messages
from edgedrive.perception.preprocess import crop
from edgedrive.types import CarCommand, Image, Twist

IMAGE_TOPICS = (DEFAULT_TOPICS["image"], DEFAULT_TOPICS["image_jpeg"])
TRUTH_TOPIC = DEFAULT_TOPICS["truth"]
COMMAND_TOPICS = (DEFAULT_TOPICS["cmd_vel"], DEFAULT_TOPICS["car"])


def _topics_in(bag: Path) -> set[str]:
    from edgedrive.data.bag import bag_info

    return set(bag_info(bag)["topics"])


def build_from_bags(
    bags: Sequence[str | Path],
    out: str | Path,
    task: str = "line",
    every: int = 1,
    val_fraction: float = 0.2,
    split_overrides: dict[str, str] | None = None,
    queue_size: int = 10,
    slop_s: float = 0.2,
    strict: bool = False,
    overwrite: bool = False,
    jpeg_quality: int = 95,
) -> ImportReport:
    """Write a dataset of ``task`` from ``bags``; one session per bag (its directory name)."""
    t = Task.parse(task)
    if t is Task.BOXES:
        raise ValueError("the boxes task is built from the simulator's sign truth, not from a bag")
    if every < 1:
        raise ValueError(f"every must be >= 1 (got {every})")
    report = ImportReport(source=", ".join(str(b) for b in bags), fmt="bag")
    writer = DatasetWriter(
        out,
        t,
        val_fraction=val_fraction,
        split_overrides=split_overrides,
        overwrite=overwrite,
        jpeg_quality=jpeg_quality,
        created_by="edgedrive dataset build",
    )
    with writer:
        for bag in bags:
            bag = Path(bag)
            session = bag.name
            present = _topics_in(bag)
            image_topic = next((x for x in IMAGE_TOPICS if x in present), None)
            if image_topic is None:
                raise ValueError(
                    f"{bag}: no camera topic (expected one of {', '.join(IMAGE_TOPICS)})"
                )
            if t is Task.LINE:
                if TRUTH_TOPIC not in present:
                    raise ValueError(
                        f"{bag}: no {TRUTH_TOPIC} topic: the line task needs the simulator's ground "
                        "truth (for robot recordings, label them with the labeling tool)"
                    )
                partner = TRUTH_TOPIC
                # Simulator messages of one step share one stamp: an exact match, tiny slop.
                sync = ApproximateTimeSync([image_topic, partner], queue_size, 1e-6)
            else:
                partner = next((x for x in COMMAND_TOPICS if x in present), None)
                if partner is None:
                    raise ValueError(
                        f"{bag}: no command topic (expected one of {', '.join(COMMAND_TOPICS)})"
                    )
                sync = ApproximateTimeSync([image_topic, partner], queue_size, slop_s)
            for k, pair in enumerate(
                sync_messages(
                    read_bag(bag, [image_topic, partner]), sync.topics, sync=sync, stamp="log"
                )
            ):
                img: Image = pair[image_topic]
                other = pair[partner]
                where = f"{bag}@{pair.stamp:.3f}s"
                if k % every:
                    report.excluded["subsampled"] += 1
                    continue
                prov = {"bag": str(bag), "stamp": pair.stamp}
                try:
                    if t is Task.LINE:
                        prov.update(
                            world=other.get("world") or None,
                            condition=other.get("condition") or None,
                        )
                        if not other["line_visible"] or not math.isfinite(other["line_x_px"]):
                            report.add_problem(
                                Problem(where, "line_not_visible", "no line in the crop"), strict
                            )
                            continue
                        label = {"x": float(other["line_x_px"]), "y": float(other["line_y_px"])}
                        image = crop(img.data)
                    else:
                        if isinstance(other, CarCommand):
                            label = {"steering": other.steering, "throttle": other.throttle}
                        elif isinstance(other, Twist):
                            label = {"linear_x": other.linear_x, "angular_z": other.angular_z}
                        else:
                            raise LabelError(f"unexpected command type {type(other).__name__}")
                        image = img.data
                    writer.add(image, label, session, prov, sample_id=f"{session}-{k:06d}")
                    report.imported += 1
                    report.sessions[session] += 1
                except (LabelError, ValueError) as err:
                    report.add_problem(Problem(where, "bad_label", str(err)), strict)
            # Frames the synchronizer could not pair are skips too, counted by its reason.
            for reason, n in sync.stats()["dropped"].get(image_topic, {}).items():
                if n:
                    p = Problem(
                        str(bag),
                        f"unsynced_{reason}",
                        f"{n} frames of {image_topic} had no partner",
                    )
                    if strict:
                        report.add_problem(p, strict)
                    report.skipped[p.reason] += n
                    report.problems.append(p)
    return report
