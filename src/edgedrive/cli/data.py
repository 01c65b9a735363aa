"""Data verbs: ``bag info|recover`` and ``dataset build|import|export|info|preview|validate``."""

from __future__ import annotations

import argparse
import sys
from contextlib import nullcontext
from pathlib import Path
from typing import TYPE_CHECKING

from edgedrive.cli.common import FRACTION, POSITIVE_INT, group, number, verb
from edgedrive.cli.engine import placement_of
from edgedrive.errors import UserError

if TYPE_CHECKING:
    from edgedrive.data.bag.recovery import RecoveryReport

SECONDS = number(float, 0.0)


def _cmd_bag_info(a: argparse.Namespace) -> int:
    from edgedrive.data.bag import bag_info
    from edgedrive.storage.paths import input_path

    info = bag_info(input_path(a.bag))
    print(f"{a.bag}: {info.get('duration_s', 0):.1f} s")
    for topic, t in sorted(info["topics"].items()):
        print(f"  {topic:24s} {t['count']:7d}  {t['type']}")
    if info["interrupted"]:
        print(f"  INTERRUPTED: {info['interrupted']}; an incomplete session")
    if info["recovered"]:
        print(f"  recovered: {info['recovered']}")
    if info["damaged"]:
        print(f"  DAMAGED: {len(info['damage'])} span(s) fail their checks:")
        for d in info["damage"]:
            print(f"    {d}")
        print(f"  `edgedrive bag recover {a.bag}` writes a copy with every intact chunk")
        return 1
    return 0


def _cmd_bag_recover(a: argparse.Namespace) -> int:
    from edgedrive.data.bag import recover
    from edgedrive.data.bag_messages import BagError
    from edgedrive.storage.paths import input_path, output_folder
    from edgedrive.storage.urls import is_remote

    out = a.out
    if out is None and is_remote(a.bag):  # beside the bag, not beside its cached copy
        out = a.bag.rstrip("/") + "_recovered"
    with output_folder(out) if out is not None else nullcontext(None) as local:
        r = recover(input_path(a.bag), local)
        if r.counts:
            shown = out if is_remote(out) else r.out_dir
            print(f"recovered into {shown} ({r.stop_reason or 'read to the end'})")
        _print_recovery(r)
        if not r.counts:  # inside the block: an output folder or upload is discarded
            raise BagError(f"{a.bag}: nothing could be salvaged; no output written")
    return 0


def _print_recovery(r: RecoveryReport) -> None:
    for topic, n in sorted(r.counts.items()):
        bad = r.undecodable.get(topic, 0)
        print(f"  {topic:24s} {n:7d} messages" + (f", {bad} undecodable" if bad else ""))
    for topic, n in sorted(r.undecodable.items()):
        if topic not in r.counts:
            print(f"  {topic:24s} {0:7d} messages, {n} undecodable")
    if r.damaged:
        lost = "" if r.lost_in_damage is None else f", {r.lost_in_damage} messages lost"
        print(f"  skipped {len(r.damaged)} damaged span(s){lost}:")
        for d in r.damaged:
            print(f"    {d.describe()}")
    if r.discarded_tail_bytes:
        print(f"  discarded {r.discarded_tail_bytes} bytes of an unfinished record at the end")
    for reason, n in sorted(r.lost.items()):
        print(f"  lost {n} messages: {reason.replace('_', ' ')}")
    for topic, n in sorted(r.skipped_non_ros2.items()):
        print(f"  skipped {n} non-ROS 2 messages on {topic}")


def _cmd_dataset_build(a: argparse.Namespace) -> int:
    from edgedrive.data.build import BuildOptions, build_from_bags
    from edgedrive.storage.paths import expand_patterns, input_folders, output_dataset
    from edgedrive.storage.urls import is_remote

    overrides = {v: "val" for v in a.val_session}
    options = BuildOptions(
        every=a.every,
        val_fraction=a.val_fraction,
        split_overrides=overrides or None,
        strict=a.strict,
        image_topic=a.image_topic,
        cmd_topic=a.cmd_topic,
    )
    kw = dict(task=a.task, options=options, overwrite=a.overwrite)
    if a.engine == "local" and a.jobs == 1:
        # Bags and --out may be s3:// or gs:// URLs: bags fetched, the dataset a committed shard.
        with output_dataset(a.out) as out:
            r = build_from_bags([str(p) for p in input_folders(a.bags)], out, **kw)
    else:
        # One task per bag; with a bucket --out each task's part is a shard of its own.
        sources = expand_patterns(a.bags)  # one URL per bag
        shard_url = a.out if is_remote(a.out) else None
        if shard_url:
            from edgedrive.storage.paths import check_writable

            check_writable(shard_url)
        r = build_from_bags(
            [str(p) for p in input_folders(sources)], a.out, **kw, placement=placement_of(a),
            sources=sources, shard_url=shard_url,
        )  # fmt: skip
    print(r.summary())
    return 0


def _cmd_dataset_info(a: argparse.Namespace) -> int:
    """Prints the summary; exit 1 when an image's header disagrees with the index (PROBLEMS)."""
    from edgedrive.data.inspect import format_info, info
    from edgedrive.storage.paths import input_dataset

    try:
        inf = info(input_dataset(a.path))
    except ValueError as err:  # unreadable, the message names the file (a missing one is an
        # OSError, which the CLI reports itself)
        raise UserError(str(err)) from None
    print(format_info(inf))
    return 1 if inf.problems else 0


def _cmd_dataset_preview(a: argparse.Namespace) -> int:
    from edgedrive.data.inspect import preview

    # OpenCV picks the image format by the file name and fails without one it knows.
    if Path(a.out).suffix.lower() != ".png":
        raise UserError(f"--out {a.out}: the contact sheet is a PNG; give a file name ending .png")
    from edgedrive.storage.files import output_file
    from edgedrive.storage.paths import input_dataset

    src = input_dataset(a.path)
    with output_file(a.out) as out:
        try:
            preview(src, out, a.n, split=a.split)
        except ValueError as err:
            raise UserError(str(err)) from None
    print(f"wrote {a.out}")
    return 0


def _cmd_dataset_validate(a: argparse.Namespace) -> int:
    """Prints the summary with every offending file; exit 0 when valid, else 1."""
    from edgedrive.data.inspect import validate
    from edgedrive.storage.paths import input_dataset

    try:
        report = validate(input_dataset(a.path), a.format, progress=True)
    except ValueError as err:
        raise UserError(str(err)) from None
    print(report.summary())
    return 0 if report.ok else 1


def _cmd_dataset_import(a: argparse.Namespace) -> int:
    from edgedrive.data.importers import ImportSkipError, import_dataset

    options: dict = {}
    if a.rescale:
        if a.format != "xy":
            raise UserError(f"--rescale is for xy folders, not {a.format}")
        options["rescale"] = True
    if a.missing_label is not None:
        if a.format != "yolo":
            raise UserError(f"--missing-label is for YOLO folders, not {a.format}")
        options["missing_label"] = a.missing_label
    from edgedrive.storage.paths import input_path, output_dataset

    sources = [str(input_path(s)) for s in a.sources]
    try:
        # A pickle index is read with an unpickler that refuses every Python object.
        with output_dataset(a.out) as out:  # a URL's dataset: one committed shard
            r = import_dataset(
                a.format,
                sources,
                out,
                val_fraction=a.val_fraction,
                strict=a.strict,
                overwrite=a.overwrite,
                **options,
            )
    except ImportSkipError as err:
        print(f"edgedrive dataset import: --strict: {err}", file=sys.stderr)
        return 1
    print(r.summary())
    return 0


def _cmd_dataset_exclude(a: argparse.Namespace) -> int:
    from edgedrive.data.dataset import Dataset, exclusions
    from edgedrive.data.inspect import contact_sheet, pick_evenly
    from edgedrive.storage.files import output_file
    from edgedrive.storage.paths import input_dataset

    if not (a.list or a.dry_run):
        _refuse_in_place(a.path)
    ds = Dataset.open(input_dataset(a.path))
    if a.list:
        if not ds.exclusions:
            print(f"{ds.root}: no exclusions in force")
        per = {}
        for _, xid in ds.excluded:
            per[xid] = per.get(xid, 0) + 1
        for x in ds.exclusions:
            print(f"{x.describe()}: {per.get(x.id, 0)} frames, excluded {x.at}")
        return 0
    if a.session is None or a.reason is None:
        raise UserError("--session and --reason are needed (or --list)")
    rec, fresh = exclusions.exclude(
        ds.root, ds.all_samples, a.session, a.from_s, a.to_s, a.reason, dry_run=a.dry_run
    )
    starts = exclusions.session_times(ds.all_samples)
    times = [t for smp in fresh if (t := exclusions.frame_time(smp, starts)) is not None]
    what = f"{len(fresh)} frames" + (
        f" ({fresh[0].id} .. {fresh[-1].id})" if fresh else " (all already excluded)"
    )
    verb = "would exclude" if a.dry_run else "excluded"
    print(f"{verb} {what} of session {a.session} as {rec.describe()}")
    if times:
        print(f"  frames at {min(times):.2f} .. {max(times):.2f} s from the session's start")
    if a.preview and fresh:
        with output_file(a.preview) as png:
            contact_sheet(
                pick_evenly(fresh, 16), ds.load_image, ds.task, ds.classes, ds.image_size, png
            )
        print(f"  the frames it covers: {a.preview}")
    if not a.dry_run:
        print(f"  reversible: edgedrive dataset include {a.path} {rec.id}")
    return 0


def _cmd_dataset_include(a: argparse.Namespace) -> int:
    from edgedrive.data.dataset import Dataset, exclusions

    _refuse_in_place(a.path)
    root = Dataset.open(a.path).root  # checks it is a dataset
    rec = exclusions.include(root, a.exclusion, reason=a.reason)
    back = len(Dataset.open(root).samples)
    print(f"{a.exclusion} reversed ({rec.id}); {back} frames in use now")
    return 0


def _refuse_in_place(path: str) -> None:
    from edgedrive.storage.paths import refuse_url

    refuse_url(
        path,
        "the dataset",
        "exclusions are written into the dataset folder, and a bucket's committed shards are "
        "never changed",
        "change the local dataset it was built from, then upload it with `edgedrive storage "
        "push DIR URL` (--list and --dry-run read a URL)",
    )


def _cmd_dataset_export(a: argparse.Namespace) -> int:
    from edgedrive.data.exporters import export_donkey, export_lerobot, export_xy, export_yolo
    from edgedrive.storage.paths import input_dataset, output_folder

    fn = {"xy": export_xy, "yolo": export_yolo, "donkey": export_donkey, "lerobot": export_lerobot}[
        a.format
    ]
    src = input_dataset(a.path)
    with output_folder(a.out) as out:
        r = fn(src, out, split=a.split, overwrite=a.overwrite)
    print(r.summary())
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    # -- bag ---------------------------------------------------------------------------------
    bag = group(sub, "bag")
    s = verb(
        bag,
        "info",
        "topics, types and message counts; whether the bag is damaged or was interrupted",
        "edgedrive bag info runs/bags/oval1",
        description="Topics, types and message counts of a bag. Every chunk's CRC is checked "
        "(the whole file is read): exit 1 when any is damaged, with `edgedrive bag recover` to "
        "salvage the rest. A recording stopped by Ctrl-C or SIGTERM is shown as interrupted.",
    )
    s.add_argument("bag", help="a bag folder (metadata.yaml + MCAP) or an .mcap file")
    s.set_defaults(func=_cmd_bag_info)
    s = verb(
        bag,
        "recover",
        "recover a recording killed mid-write or damaged: every intact chunk is kept",
        "edgedrive bag recover runs/bags/crashed --out runs/bags/crashed_ok",
        description="Copy every message of every intact chunk (its CRC checked) into a new, "
        "complete bag. A damaged chunk is skipped and counted with its time span, and reading "
        "resumes at the next intact chunk; the unfinished end of a killed recording is "
        "discarded. Exit 1 when nothing could be salvaged.",
    )
    s.add_argument("bag", help="the bag folder or .mcap file to read")
    s.add_argument("--out", default=None, help="output bag (default: <bag>_recovered)")
    s.set_defaults(func=_cmd_bag_recover)

    # -- dataset -----------------------------------------------------------------------------
    ds = group(sub, "dataset")
    s = verb(
        ds,
        "build",
        "build a dataset from bags (line: auto-labelled from the simulator's ground truth)",
        "edgedrive dataset build runs/bags/* --out runs/ds --every 2 --val-session oval2\n"
        "edgedrive dataset build runs/bags/tb4 --task drive --image-topic "
        "/oakd/rgb/preview/image_raw --out runs/drive\n"
        "edgedrive dataset build 's3://fleet/bags/*' --engine ray --out s3://fleet/ds",
        description="Build a dataset from bags, one session per bag (its folder name). line: "
        "each camera frame labelled from /sim/ground_truth; drive: each frame paired with the "
        "command (ApproximateTime, queue 10, slop 0.2 s). Sessions go to val by a hash of their "
        "name (or --val-session); when none does, the longest session is split by time, its "
        "last --val-fraction in val after a 2 s gap, and the summary says so.",
    )
    s.add_argument("bags", nargs="+", help="bag folders (or .mcap files), one session each")
    s.add_argument(
        "--task",
        default="line",
        choices=["line", "drive"],
        help="line: the line point from the ground truth; drive: the recorded command",
    )
    s.add_argument("--out", required=True, help="dataset folder to write")
    s.add_argument(
        "--every", type=POSITIVE_INT, default=1, help="keep every Nth synchronized frame"
    )
    s.add_argument(
        "--val-fraction",
        type=FRACTION,
        default=0.2,
        help="share of sessions (0-1) put in val by name; the time split's share of its session",
    )
    s.add_argument(
        "--val-session",
        action="append",
        default=[],
        metavar="NAME",
        help="put this session (a bag's folder name) in val; repeat for more (default: by hash)",
    )
    s.add_argument("--strict", action="store_true", help="a skipped frame is an error")
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the dataset already in --out (only files a dataset build or import wrote; "
        "refused if --out holds anything else)",
    )
    s.add_argument(
        "--image-topic",
        default=None,
        help="camera topic, sensor_msgs/Image or CompressedImage (default: /image_raw or "
        "/image_raw/compressed)",
    )
    s.add_argument(
        "--cmd-topic",
        default=None,
        help="drive task: command topic, Twist, TwistStamped or CarCommand (default: /cmd_vel "
        "or /cmd_car)",
    )
    s.add_argument(
        "--jobs",
        type=POSITIVE_INT,
        default=1,
        help="bags built at once, one task each, merged in order (default 1: one after another)",
    )
    from edgedrive.cli.engine import add_engine_flags

    add_engine_flags(s, "bags")
    s.set_defaults(func=_cmd_dataset_build)
    s = verb(
        ds,
        "import",
        "import xy_/JetRacer/YOLO folders, Donkey tubs (v1, v2), LeRobot v3 or a pickle index",
        "edgedrive dataset import xy ~/jetbot/dataset_xy --rescale --out runs/jetbot\n"
        "edgedrive dataset import jetracer ~/jetracer/road_following --out runs/jetracer\n"
        "edgedrive dataset import donkey ~/mycar/data --out runs/donkey\n"
        "edgedrive dataset import yolo ~/Downloads/signs.v2i.yolov8 --out runs/signs\n"
        "edgedrive dataset import yolo ~/signs_yolo --missing-label empty --out runs/signs",
        description="Import a folder of another format into a new dataset. YOLO: give the folder "
        "that holds data.yaml (an Ultralytics or Roboflow export): its train, val and test "
        "paths are resolved as Ultralytics does (relative to path: or the yaml's folder; "
        "Roboflow's ../train/images is ROOT/train/images) and each split folder is kept in its "
        "split. A folder with only images/ and labels/ is split by session hash. Class names "
        "are matched by name to the 10 sign classes (another order is renumbered; a name that "
        "is none is reported, its boxes left out and counted; a folder with no sign class "
        "keeps its own classes). A polygon (segmentation) line becomes its bounding box, "
        "counted. donkey: a tub v2 or v1 or a folder holding tubs (any name); every fault of a "
        "real tub is counted by kind (catalogs the manifest forgot are read, images without a "
        "record and records without an image are counted). jetracer: <x>_<y>_<uuid>.jpg in "
        "category folders, resized onto the 960x224 crop; a label 1 px outside is clamped "
        "and counted. When no session falls in val (one recording), the longest session is "
        "split by time: its last --val-fraction in val after a 2 s gap, and the summary says "
        "so. Nothing outside the folder is read. An import of 0 samples writes nothing and "
        "exits 1, saying why. docs/importers.md has the details.",
    )
    s.add_argument(
        "format",
        choices=["xy", "jetracer", "yolo", "donkey", "pickle", "lerobot"],
        help="xy: xy_XXX_YYY_<uuid>.jpg folders; jetracer: <x>_<y>_<uuid>.jpg in category "
        "folders; yolo: images/ + labels/; donkey: tub v2 or v1; pickle: the Donkey write-up's "
        "index; lerobot: a LeRobot v3 dataset (meta/info.json, Parquet, MP4)",
    )
    s.add_argument("sources", nargs="+", help="folders (or the pickle file) to import")
    s.add_argument("--out", required=True, help="dataset folder to write")
    s.add_argument(
        "--val-fraction",
        type=FRACTION,
        default=0.1,
        help="share of sessions (0-1) put in val; the time split's share of its session",
    )
    s.add_argument("--strict", action="store_true", help="a skipped file is an error")
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the dataset already in --out (only files a dataset build or import wrote; "
        "refused if --out holds anything else)",
    )
    s.add_argument(
        "--rescale",
        action="store_true",
        help="xy: resize images of another size (JetBot's 224x224) to the 960x224 crop, "
        "scaling the labels",
    )
    s.add_argument(
        "--missing-label",
        choices=["skip", "empty"],
        default=None,
        help="yolo: an image without a label file is skipped, or imported as an image with no "
        "boxes (default: skip)",
    )
    s.set_defaults(func=_cmd_dataset_import)
    s = verb(
        ds,
        "export",
        "export to xy_ folders, YOLO format or a DonkeyCar tub v2",
        "edgedrive dataset export xy runs/ds --split val --out runs/ds_xy\n"
        "edgedrive dataset export donkey runs/drive --out ~/mycar/data/edgedrive_tub",
        description="Export a dataset. xy (line task): xy_XXX_YYY_<uuid>.jpg per session, "
        "labels rounded half up to integer px. yolo (boxes task): images/ + labels/ + "
        "data.yaml. donkey (drive task): one DonkeyCar tub v2 (manifest.json, catalogs of "
        "1000 records, images/), user/angle = -steering, for DonkeyCar's own training. "
        "lerobot (drive task): a LeRobot v3 dataset, one episode per session, action "
        "[steering, throttle], the frames as one MP4 (needs pyarrow).",
    )
    s.add_argument(
        "format",
        choices=["xy", "yolo", "donkey", "lerobot"],
        help="xy (line task), yolo (boxes task), donkey or lerobot (drive task)",
    )
    s.add_argument("path", help="an edgedrive dataset folder")
    s.add_argument("--out", required=True, help="folder to write")
    s.add_argument("--split", default=None, help="train, val or test only (default: every split)")
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier export in --out (never the source or other files)",
    )
    s.set_defaults(func=_cmd_dataset_export)
    s = verb(
        ds,
        "exclude",
        "leave a time range of a session out of training and statistics (reversible)",
        "edgedrive dataset exclude runs/ds --session day1 --from 12 --to 20.5 "
        '--reason "hit the wall" --dry-run --preview runs/x.png\n'
        "edgedrive dataset exclude runs/ds --list",
        description="Mark frames of one session as excluded: nothing is deleted, the range is "
        "written to the dataset's exclusions.jsonl with the reason and time, and training, "
        "`dataset info` and the exporters leave those frames out. Times are seconds from the "
        "session's first frame, both ends included; without --from/--to the whole session. "
        "`edgedrive dataset include` takes an exclusion back.",
    )
    s.add_argument("path", help="an edgedrive dataset folder")
    s.add_argument(
        "--session",
        default=None,
        help="the session (see `dataset info`) (default: none; needed unless --list)",
    )
    s.add_argument(
        "--from",
        dest="from_s",
        type=SECONDS,
        default=None,
        help="start, s from the session's first frame (default: 0)",
    )
    s.add_argument(
        "--to", dest="to_s", type=SECONDS, default=None, help="end, s (default: the session's end)"
    )
    s.add_argument(
        "--reason",
        default=None,
        help="why, kept with the exclusion (default: none; needed unless --list)",
    )
    s.add_argument("--dry-run", action="store_true", help="show what it covers; write nothing")
    s.add_argument(
        "--preview",
        default=None,
        metavar="PNG",
        help="write a contact sheet of the frames it covers (default: none)",
    )
    s.add_argument("--list", action="store_true", help="list the exclusions in force")
    s.set_defaults(func=_cmd_dataset_exclude)
    s = verb(
        ds,
        "include",
        "take back an exclusion made with `dataset exclude`",
        "edgedrive dataset include runs/ds x1",
    )
    s.add_argument("path", help="an edgedrive dataset folder")
    s.add_argument("exclusion", help="the exclusion's id (x1, x2, ...; `dataset exclude --list`)")
    s.add_argument("--reason", default="reversed", help="why (kept in the log)")
    s.set_defaults(func=_cmd_dataset_include)
    s = verb(
        ds,
        "info",
        "counts per split, task, condition and session; label histograms",
        "edgedrive dataset info runs/ds",
    )
    s.add_argument("path", help="an edgedrive dataset folder")
    s.set_defaults(func=_cmd_dataset_info)
    s = verb(
        ds,
        "preview",
        "a contact-sheet PNG with the labels drawn",
        "edgedrive dataset preview runs/ds --out runs/ds.png -n 24",
    )
    s.add_argument("path", help="an edgedrive dataset, an xy_ folder or a YOLO folder")
    s.add_argument("--out", default="preview.png", help="PNG file to write")
    s.add_argument("-n", type=POSITIVE_INT, default=16, help="samples to show, spread evenly")
    s.add_argument("--split", default=None, help="train, val or test only (default: every split)")
    s.set_defaults(func=_cmd_dataset_preview)
    s = verb(
        ds,
        "validate",
        "check every image and label; non-zero exit on any problem",
        "edgedrive dataset validate runs/ds",
    )
    s.add_argument("path", help="an edgedrive dataset, an xy_ folder or a YOLO folder")
    s.add_argument(
        "--format",
        default="auto",
        choices=["auto", "edgedrive", "xy", "yolo"],
        help="the folder's format; auto tells them apart",
    )
    s.set_defaults(func=_cmd_dataset_validate)
