"""``label``: the labelling and review app in the browser (needs the web extra)."""

from __future__ import annotations

import argparse
import sys

from edgedrive.cli import common as c

PORT = c.number(int, 1, 65535)
FRACTION = c.number(float, 0.0, 1.0)


def _split_overrides(a: argparse.Namespace) -> dict[str, str]:
    out = {s: "val" for s in a.val_session}
    out.update({s: "train" for s in a.train_session})
    return out


def build_session(a: argparse.Namespace):
    """The source, store and app of a ``label`` command line (also used by the tests)."""
    from edgedrive.errors import UserError
    from edgedrive.label import prelabels as pl
    from edgedrive.label.server import LabelApp
    from edgedrive.label.sources import open_source
    from edgedrive.label.store import LabelStore
    from edgedrive.signs import SIGN_CLASSES
    from edgedrive.storage.paths import input_file, input_path, refuse_url

    refuse_url(
        a.out,
        "--out",
        "each label is saved into it as it is made",
        "label into a local folder, then upload it with `edgedrive storage push DIR URL`",
    )
    grab = None
    if a.ros:
        if a.source:
            raise UserError("give a SOURCE or --ros TOPIC, not both")
        from edgedrive.label.ros_source import RosTopicSource

        source = RosTopicSource(a.ros, domain_id=a.ros_domain)
        grab = source.grab
    elif not a.source:
        raise UserError("give a SOURCE (an image folder, a dataset or a bag) or --ros TOPIC")
    else:
        source = open_source(str(input_path(a.source)))  # a URL's copy, hash-checked
    task = a.task or ("boxes" if a.mode == "box" else "line")
    if a.mode == "point" and task != "line":
        raise UserError("--mode point labels line points (--task line)")
    if a.mode == "box" and task != "boxes":
        raise UserError("--mode box labels boxes (--task boxes)")
    store = LabelStore(
        a.out,
        task,
        classes=list(SIGN_CLASSES) if task == "boxes" else None,
        sources=[a.source] if a.source else [],
        val_fraction=a.val_fraction,
        split_overrides=_split_overrides(a),
    )
    order = None
    if a.mode == "review":
        n = pl.truth_prelabels(source, task)
        if a.model:
            model = str(input_file(a.model))
            fn = (
                pl.line_model_prelabeler(model)
                if task == "line"
                else pl.sign_model_prelabeler(model, keep=a.keep)
            )
            print(f"pre-labelling {len(source.items)} frames with {a.model} ...", flush=True)
            n = pl.run_prelabeler(source, fn)
        print(f"pre-labels: {n} of {len(source.items)} frames")
        order = pl.review_order(source.items)
    app = LabelApp(
        source,
        store,
        a.mode,
        classes=list(store.classes),
        grab=grab,
        order=order or [],
    )
    return app


def _cmd_label(a: argparse.Namespace) -> int:
    from edgedrive.label.server import build_app

    app = build_session(a)
    src = app.source
    print(f"{src.describe()}: {len(src.items)} frames; mode {a.mode}, task {app.task}")
    for p in src.problems:
        print(f"  skipped {p.file}: {p.reason}: {p.detail}")
    if src.ignored:
        kinds = ", ".join(f"{n} {ext}" for ext, n in sorted(src.ignored.items()))
        print(f"  not images, ignored: {kinds}")
    if app.store.torn_tail is not None:
        print(f"  {app.store.root}/labels.jsonl: a save cut short by a crash was dropped")
    counts = app.counts()
    done = sum(v for k, v in counts.items() if k != "unlabelled")
    if done:
        print(f"continuing {a.out}: {counts}")
    from edgedrive.web.server import LOOPBACK, LOOPBACK_HOSTS, network_warning, uvicorn_server

    host = a.host or LOOPBACK
    warning = network_warning(
        host,
        a.port,
        what="the label server",
        risk="anyone who can reach it can read the frames and write labels",
    )
    if warning:
        print(warning, file=sys.stderr)
    allowed = [*LOOPBACK_HOSTS, host, *a.allow_host]
    # The address bound, as the README gives it (127.0.0.1), not a name that may resolve to ::1.
    shown = f"[{host}]" if ":" in host else host
    print(f"open http://{shown}:{a.port}/  (Ctrl-C ends)")
    try:
        uvicorn_server(build_app(app, allowed), host, a.port).run()
    finally:
        app.store.close()
        if hasattr(app.source, "close"):
            app.source.close()
    print(f"labels in {a.out}: {app.counts()}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``label``."""
    s = c.verb(
        sub,
        "label",
        "label frames in the browser: line points (OriginBot), sign boxes (TurtleBot 4), review",
        "edgedrive label runs/frames --out runs/labelled --mode point\n"
        "edgedrive label runs/signs_photos --out runs/signs_ds --mode box\n"
        "edgedrive label runs/ds --out runs/reviewed --mode review "
        "--model runs/line/model.onnx\n"
        "edgedrive label --ros /image_raw --out runs/live_ds",
        description="Serve a labelling page on 127.0.0.1 for the frames of SOURCE (an image "
        "folder, an edgedrive dataset or a rosbag2 recording) or of a live ROS 2 topic. "
        "Each label is saved (synced to disk) before the next image shows, into --out, which "
        "is a dataset that `train line` / `train signs` read as it is; rerunning with the "
        "same --out continues. Keys: click, Enter saves and advances, a/d or arrows "
        "previous/next, z undo, Delete no line (point) or delete box (box), s skip, 1-9 0 "
        "class, Ctrl+D copy the previous boxes, Space verified. docs/labelling.md has more.",
    )
    s.add_argument(
        "source",
        nargs="?",
        default=None,
        help="image folder, dataset folder or bag (default: none; give --ros instead)",
    )
    s.add_argument("--out", required=True, help="the dataset folder the labels go to")
    s.add_argument(
        "--mode",
        choices=("point", "box", "review"),
        default="point",
        help="point: the line's centre; box: sign boxes; review: check pre-labels",
    )
    s.add_argument(
        "--task",
        choices=("line", "boxes"),
        default=None,
        help="the task (default: line; boxes for --mode box)",
    )
    s.add_argument(
        "--model",
        default=None,
        help="review: a line ONNX model or a sign detector ONNX for the pre-labels "
        "(default: none: the labels the source carries: a dataset's, a simulator bag's "
        "ground truth, xy_ file names)",
    )
    s.add_argument(
        "--keep",
        type=FRACTION,
        default=0.5,
        help="review with a sign detector: boxes at or above this confidence",
    )
    s.add_argument("--port", type=PORT, default=8765, help="TCP port")
    s.add_argument(
        "--host",
        default=None,
        help="address to bind (default: 127.0.0.1, this machine only; any other prints a warning)",
    )
    s.add_argument(
        "--allow-host",
        action="append",
        default=[],
        help="another Host header name to accept, e.g. behind a tunnel (default: none; repeatable)",
    )
    s.add_argument(
        "--ros",
        default=None,
        metavar="TOPIC",
        help="label a live topic (Image or CompressedImage): Enter or g grabs the "
        "current frame (default: none)",
    )
    s.add_argument(
        "--ros-domain",
        type=c.number(int, 0, 232),
        default=None,
        help="ROS_DOMAIN_ID for --ros (default: the environment's, else 0)",
    )
    s.add_argument(
        "--val-fraction",
        type=FRACTION,
        default=0.1,
        help="fraction of sessions (not frames) hashed into val",
    )
    s.add_argument(
        "--val-session",
        action="append",
        default=[],
        help="put this session in val (default: none; repeatable)",
    )
    s.add_argument(
        "--train-session",
        action="append",
        default=[],
        help="put this session in train (default: none; repeatable)",
    )
    s.set_defaults(func=_cmd_label)
