"""Build a dataset from bags: synchronize the camera with the labels, and write samples.

* ``line``: each camera frame paired with the simulator's ground truth (same stamp); the label is
  the ground-truth line point in crop pixels and the image is the contract crop.
* ``drive``: each camera frame paired with the driving command by ApproximateTime (queue 10,
  slop 0.2 s); the label is the Twist (linear_x, angular_z) or the car's steering/throttle.

Every frame is accounted for. Frames are skipped only with a reason that is counted and reported
(line not visible, unmatched by the synchronizer, subsampled with ``every``, left out as the gap
of a time split), and ``strict=True`` turns a skip into an error (except subsampling and the
gap, which are the user's or the split's choice).

Splits are per session (one bag is one session, named by its folder; bags whose folders share
a name are told apart by their parent folders, ``day1_run`` and ``day2_run``, and the report
says so). Sessions named in val (``split_overrides``, ``--val-session``) are the val set and
every other session is train. When no session lands in
val by its name's hash, or every one does (one bag lands wholly in train or in val), the
longest session is split by time
instead: its last ``val_fraction`` becomes a session of its own, ``<name>-tail``, in val, after
a gap of :data:`VAL_GAP_S` left out so that the frames on both sides of the cut are not
near-duplicates. The report says so: such a val is weaker than a separate recording.

Every bag and topic is checked before anything is written: a topic found by its default name
but of the wrong type is an error listing what the bag has, and a build that yields no sample
at all is an error with the reasons, never an empty dataset. A bag marked as interrupted
(``record`` stopped by Ctrl-C or SIGTERM) is built, with a note that its session is incomplete.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from edgedrive.data.bag import bag_info, read_bag
from edgedrive.data.bag_messages import (
    CAR_COMMAND,
    COMPRESSED_IMAGE,
    DEFAULT_TOPICS,
    GROUND_TRUTH,
    IMAGE,
    TWIST,
    TWIST_STAMPED,
)
from edgedrive.data.dataset import (
    TAIL_SUFFIX,
    TIME_SPLIT_GAP_S,
    DatasetWriter,
    LabelError,
    Problem,
    Task,
    split_for_session,
    time_cut,
)
from edgedrive.data.importers import ImportReport
from edgedrive.data.sync import ApproximateTimeSync, sync_messages
from edgedrive.episodes import LOCAL, Placement
from edgedrive.errors import UserError
from edgedrive.perception.preprocess import crop
from edgedrive.progress import progress_bar
from edgedrive.types import CarCommand, Image, Twist

IMAGE_TOPICS = (DEFAULT_TOPICS["image"], DEFAULT_TOPICS["image_jpeg"])
TRUTH_TOPIC = DEFAULT_TOPICS["truth"]
COMMAND_TOPICS = (DEFAULT_TOPICS["cmd_vel"], DEFAULT_TOPICS["car"])
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
COMMAND_TYPES = (TWIST, TWIST_STAMPED, CAR_COMMAND)
VAL_GAP_S = TIME_SPLIT_GAP_S  # s left out between the train and val parts of a time split


@dataclass(frozen=True)
class BuildOptions:
    """How ``dataset build`` turns bags into samples.

    ``every``: keep one paired frame in ``every``. ``val_fraction``: the share of sessions in
    val, picked by name (or of the longest session by time, when none falls there).
    ``split_overrides``: session name -> ``train`` or ``val``. ``queue_size`` / ``slop_s``
    (s): the pairing of frames with commands (line frames pair with their truth exactly).
    ``strict``: a bad sample is an error, not a counted skip. ``image_topic`` /
    ``cmd_topic``: the camera and (drive task) command topics when not the defaults
    (:data:`IMAGE_TOPICS`, :data:`COMMAND_TOPICS`). ``val_gap_s`` (s): left out between the
    train and val parts of a time split.
    """

    every: int = 1
    val_fraction: float = 0.2
    split_overrides: dict[str, str] | None = None
    queue_size: int = 10
    slop_s: float = 0.2
    strict: bool = False
    jpeg_quality: int = 95
    image_topic: str | None = None
    cmd_topic: str | None = None
    val_gap_s: float = VAL_GAP_S


def dataset_writer(
    out: str | Path,
    task: Task,
    options: BuildOptions,
    sources: Sequence[str | Path],
    overwrite: bool = False,
) -> DatasetWriter:
    """The writer of a build (or of one of its parts) with ``options``' splits and quality."""
    return DatasetWriter(
        out,
        task,
        val_fraction=options.val_fraction,
        split_overrides=options.split_overrides or None,
        overwrite=overwrite,
        jpeg_quality=options.jpeg_quality,
        created_by="edgedrive dataset build",
        sources=[str(s) for s in sources],
    )


@dataclass(frozen=True)
class BagPlan:
    """One bag as checked before the build: its session, topics and time span (s, log time)."""

    path: Path
    session: str
    image_topic: str
    partner: str
    frames: int
    start_s: float
    duration_s: float
    interrupted: str | None = None


def _topic_list(topics: dict[str, dict], types: Sequence[str] | None = None) -> str:
    """``/a (type), /b (type)`` for the topics of a bag, only those of ``types`` if given."""
    shown = [
        f"{name} ({t['type'].replace('/msg/', '/')})"
        for name, t in sorted(topics.items())
        if types is None or t["type"] in types
    ]
    return ", ".join(shown) or "none"


def _pick_topic(
    bag: Path,
    topics: dict[str, dict],
    given: str | None,
    defaults: Sequence[str],
    types: Sequence[str],
    what: str,
    flag: str,
) -> str:
    """The topic to read: ``given`` (checked), else the first of ``defaults`` in the bag.

    A missing topic is an error listing the bag's topics of the right types, and the flag.
    """
    if given is not None:
        if given not in topics:
            raise UserError(
                f"{bag}: no topic {given} ({flag}); the bag's topics: {_topic_list(topics)}"
            )
        if topics[given]["type"] not in types:
            raise UserError(
                f"{bag}: {flag} {given} is a {topics[given]['type']}; a {what} topic is one of "
                f"{', '.join(types)}"
            )
        return given
    present = [t for t in defaults if t in topics]
    found = next((t for t in present if topics[t]["type"] in types), None)
    if found is not None:
        return found
    candidates = _topic_list(topics, types)
    # A default name with another type would read nothing at all: say so, with the types.
    kinds = ", ".join(f"{t} is a {topics[t]['type']}" for t in present)
    wrong = f" ({kinds}; a {what} topic is one of {', '.join(types)})" if present else ""
    raise UserError(
        f"{bag}: no {what} topic: looked for {', '.join(defaults)}{wrong}; the bag's {what} "
        f"topics: {candidates}. Name yours with {flag} TOPIC"
        + ("" if candidates != "none" else f" (all its topics: {_topic_list(topics)})")
    )


def plan_bags(
    bags: Sequence[str | Path],
    task: Task,
    image_topic: str | None = None,
    cmd_topic: str | None = None,
) -> list[BagPlan]:
    """Open every bag and resolve its topics, so a bad bag fails before anything is written."""
    if not bags:
        raise UserError("no bags given")
    plans = []
    sessions = _session_names([Path(b) for b in bags])
    for bag, session in zip(map(Path, bags), sessions, strict=True):
        # No CRC pass here: reading the bag checks every chunk, and a damaged one is an error
        # that names `bag recover`.
        info = bag_info(bag, check=False)  # BagError names the path when it is not a bag
        topics = info["topics"]
        img = _pick_topic(
            bag, topics, image_topic, IMAGE_TOPICS, IMAGE_TYPES, "camera", "--image-topic"
        )
        if task is Task.LINE:
            if TRUTH_TOPIC not in topics:
                raise UserError(
                    f"{bag}: no {TRUTH_TOPIC} topic, so no line labels: `--task line` labels "
                    "frames from the simulator's ground truth, and edgedrive has no labelling "
                    "tool for robot frames yet. What works on a robot's bag today: `--task "
                    "drive` (labels from the recorded commands, --cmd-topic); or label the "
                    "frames with the OriginBot write-up's click tool, which writes "
                    "xy_<x>_<y>_<uuid>.jpg "
                    "folders, and `edgedrive dataset import xy FOLDER`"
                )
            if topics[TRUTH_TOPIC]["type"] != GROUND_TRUTH:
                raise UserError(
                    f"{bag}: {TRUTH_TOPIC} is a {topics[TRUTH_TOPIC]['type']}, not a "
                    f"{GROUND_TRUTH}, so it holds no line labels (the bag's topics: "
                    f"{_topic_list(topics)})"
                )
            partner = TRUTH_TOPIC
        else:
            partner = _pick_topic(
                bag, topics, cmd_topic, COMMAND_TOPICS, COMMAND_TYPES, "command", "--cmd-topic"
            )
        plans.append(
            BagPlan(
                bag,
                session,
                img,
                partner,
                int(topics[img]["count"]),
                float(info["start_s"]),
                float(info["duration_s"]),
                info.get("interrupted"),
            )
        )
    return plans


def _session_names(bags: Sequence[Path]) -> list[str]:
    """One session name per bag, unique: the folder name, or with as many parent folders as
    tell apart bags whose folders share a name (``day1_run``, ``day2_run``)."""
    paths = [b.resolve() for b in bags]
    dup = sorted({str(p) for p in paths if paths.count(p) > 1})
    if dup:
        raise UserError(f"bag given twice: {', '.join(dup)}")
    names = [p.name for p in paths]
    depth = 1
    while len(set(names)) < len(names):
        clash = {n for n in names if names.count(n) > 1}
        depth += 1
        for i, p in enumerate(paths):
            if names[i] in clash:
                names[i] = "_".join(p.parts[-depth:]).lstrip("/_") or p.name
        if depth > max(len(p.parts) for p in paths):
            break
    return names


def _time_split(
    plans: list[BagPlan],
    val_fraction: float,
    overrides: dict[str, str],
    gap_s: float,
) -> tuple[BagPlan, float, float, str] | None:
    """(bag, gap start, val start in s, note) of the session to split by time, or None.

    None when some session is in val already (by hash or override), when no val is wanted, or
    when the longest session is too short to split.
    """
    if val_fraction <= 0 or any(v == "val" for v in overrides.values()):
        return None
    splits = {
        p.session: overrides.get(p.session) or split_for_session(p.session, val_fraction)
        for p in plans
    }
    if "val" in splits.values() and "train" in splits.values():
        return None  # a one-bag build whose name hashes to val would have no train: cut it
    fell = "no session fell in val" if "val" not in splits.values() else "every session fell in val"
    longest = max(plans, key=lambda p: (p.duration_s, p.frames))
    if longest.session in overrides:
        return None  # the user placed it; not ours to cut
    end = longest.start_s + longest.duration_s
    cut = time_cut(longest.start_s, end, val_fraction, gap_s)  # the rule imports share
    t_val, gap = cut.val_start, cut.gap
    n = len(plans)
    note = (
        f"{fell} ({n} session{'s' if n > 1 else ''}, val sessions are picked "
        f"by name at --val-fraction {val_fraction:g}), so {longest.session} is split by time: "
        f"its last {val_fraction:.0%} (from {t_val - longest.start_s:.1f} s) is val session "
        f"{longest.session}{TAIL_SUFFIX}, after a {gap:.1f} s gap left out. Both parts are one "
        "recording, so this val flatters the model: record a second session, or put one in "
        "val with --val-session NAME"
    )
    return longest, t_val - gap, t_val, note


def _others_to_train(
    plans: list[BagPlan], val_fraction: float, overrides: dict[str, str], report: ImportReport
) -> None:
    """Sessions named in val (``--val-session``) are the val set: every other session is
    fixed in train (added to ``overrides``). Left to their names' hash, some could land in val
    as well, and with few bags train came out empty (two bags, ``--val-session`` naming one,
    the other hashing to val: both in val). The report names the sessions so moved."""
    if not any(v == "val" for v in overrides.values()):
        return
    rest = [p.session for p in plans if p.session not in overrides]
    moved = [s for s in rest if split_for_session(s, val_fraction) != "train"]
    overrides.update({s: "train" for s in rest})
    if moved:
        report.notes.append(
            f"--val-session names the val sessions, so {', '.join(moved)} (in val by "
            f"name at --val-fraction {val_fraction:g}) {'is' if len(moved) == 1 else 'are'} "
            "in train"
        )


def build_from_bags(
    bags: Sequence[str | Path],
    out: str | Path,
    task: str = "line",
    options: BuildOptions = BuildOptions(),
    *,
    overwrite: bool = False,
    progress: bool = True,
    placement: Placement = LOCAL,
    sources: Sequence[str] | None = None,
    shard_url: str | None = None,
) -> ImportReport:
    """Write a dataset of ``task`` from ``bags``; one session per bag (its directory name).

    ``options``: how frames are paired, kept and split (:class:`BuildOptions`).

    By default the bags are read one after the other into one writer. Placed elsewhere
    (``placement``: ``jobs`` > 1 or ``engine="ray"``), each bag is one task (:func:`edgedrive.episodes.iter_episodes`) that writes
    a part of its own, and the parts are merged into ``out`` in the bags' order, image files
    copied byte for byte: the same dataset as the serial build. With ``shard_url`` (a bucket
    dataset URL) each task uploads its part as a shard instead, and the shards are committed
    only once every task has succeeded. ``sources`` are the bag arguments as given (URLs
    included), one per bag, so that a task on another machine fetches its own bag.
    """
    t = Task.parse(task)
    if t is Task.BOXES:
        raise UserError("the boxes task is built from the simulator's sign truth, not from a bag")
    o = options
    if o.every < 1:
        raise UserError(f"--every must be >= 1 (got {o.every})")
    plans = plan_bags(bags, t, o.image_topic, o.cmd_topic)
    overrides = dict(o.split_overrides or {})
    unknown = sorted(set(overrides) - {p.session for p in plans})
    if unknown:
        raise UserError(
            f"--val-session {', '.join(unknown)}: no such session; the sessions are the bags' "
            f"folder names: {', '.join(p.session for p in plans)}"
        )
    report = ImportReport(source=", ".join(str(b) for b in bags), fmt="bag")
    renamed = [p for p in plans if p.session != p.path.name]
    if renamed:
        report.notes.append(
            "bags in folders of the same name are told apart by their parent folders: "
            + ", ".join(f"{p.path} is session {p.session}" for p in renamed)
            + " (use these names with --val-session)"
        )
    for p in plans:
        if p.interrupted:
            report.notes.append(
                f"{p.path} was interrupted ({p.interrupted}): session {p.session} is incomplete"
            )
    _others_to_train(plans, o.val_fraction, overrides, report)
    cut = _time_split(plans, o.val_fraction, overrides, o.val_gap_s)
    if cut is not None:
        overrides[cut[0].session] = "train"
        overrides[cut[0].session + TAIL_SUFFIX] = "val"
        report.notes.append(cut[3])
    o = replace(o, split_overrides=overrides)  # the user's and those the plan added
    if not placement.in_process or shard_url is not None:
        from edgedrive.data.build_parts import PartOptions, build_in_parts

        opts = PartOptions(task=t.value, options=o, cut=cut)
        return build_in_parts(
            plans, list(sources) if sources is not None else [str(b) for b in bags], opts,
            report, out, overwrite=overwrite, shard_url=shard_url, placement=placement,
            progress=progress,
        )  # fmt: skip
    writer = dataset_writer(out, t, o, bags, overwrite=overwrite)
    bar = progress_bar(
        total=sum(p.frames for p in plans), desc="dataset build", unit="frame", disable=not progress
    )
    with writer:
        for plan in plans:
            build_one(plan, t, writer, report, o, cut, bar)
        if report.imported == 0:
            # Raised inside the writer's block, so no empty dataset is left at --out.
            bar.close()
            raise UserError(nothing_usable(plans, report))
    bar.close()
    report.splits = writer.split_counts
    return report


def nothing_usable(plans: Sequence[BagPlan], report: ImportReport) -> str:
    """Why a build yielded no sample: the topics read and the skips by reason."""
    used = ", ".join(f"{p.path}: {p.image_topic} with {p.partner}" for p in plans)
    skips = ", ".join(f"{n} {r}" for r, n in sorted(report.skipped.items())) or "none"
    excluded = ", ".join(f"{n} {r}" for r, n in sorted(report.excluded.items()))
    return f"no sample could be built from {len(plans)} bag(s) (read {used}); skipped: {skips}" + (
        f"; excluded: {excluded}" if excluded else ""
    )


def build_one(
    plan: BagPlan,
    t: Task,
    writer: DatasetWriter,
    report: ImportReport,
    options: BuildOptions,
    cut: tuple[BagPlan, float, float, str] | None,
    bar,
) -> None:
    """Pair and write the frames of one bag (``cut``: the time split, see ``_time_split``)."""
    bag, image_topic, partner = plan.path, plan.image_topic, plan.partner
    every, strict = options.every, options.strict
    # Simulator messages of one step share one stamp: an exact match, tiny slop.
    slop = 1e-6 if t is Task.LINE else options.slop_s
    sync = ApproximateTimeSync([image_topic, partner], options.queue_size, slop)
    # By session, not identity: a plan sent to a worker process is a copy.
    split_here = cut is not None and cut[0].session == plan.session
    paired = 0
    read = [0]  # camera frames read from the file

    def counted():
        for m in read_bag(bag, [image_topic, partner]):
            if m.topic == image_topic:
                read[0] += 1
            yield m

    # A line frame and its truth share one header stamp, in a simulator recording (where it is
    # the log time too) and in a live one from the bridge (logged on arrival, apart).
    stamp = "header" if t is Task.LINE else "log"
    for k, pair in enumerate(sync_messages(counted(), sync.topics, sync=sync, stamp=stamp)):
        bar.update(1)
        paired += 1
        img: Image = pair[image_topic]
        other = pair[partner]
        where = f"{bag}@{pair.stamp:.3f}s"
        if k % every:
            report.excluded["subsampled"] += 1
            continue
        session = plan.session
        if split_here:
            if cut[1] <= pair.stamp < cut[2]:
                report.excluded["val_gap"] += 1
                continue
            if pair.stamp >= cut[2]:
                session = plan.session + TAIL_SUFFIX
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
            # Unique per bag: plan.session is (see _session_names), so no sample id clashes.
            writer.add(image, label, session, prov, sample_id=f"{plan.session}-{k:06d}")
            report.imported += 1
            report.sessions[session] += 1
        except (LabelError, ValueError) as err:
            report.add_problem(Problem(where, "bad_label", str(err)), strict)
    # The bar counts camera frames: add those the synchronizer could not pair.
    bar.update(max(plan.frames - paired, 0))
    if read[0] < plan.frames:
        # Listed in metadata.yaml but not read back (a type that disagrees with the file's).
        n = plan.frames - read[0]
        p = Problem(
            str(bag),
            "unread",
            f"{n} of {plan.frames} frames of {image_topic} listed in metadata.yaml were not "
            "read from the bag's files",
        )
        if strict:
            report.add_problem(p, strict)
        report.skipped[p.reason] += n
        report.problems.append(p)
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
