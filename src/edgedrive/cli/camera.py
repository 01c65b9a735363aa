"""``edgedrive camera list`` (V4L2 devices and their modes) and ``camera test SOURCE``."""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from edgedrive.cli.common import verb
from edgedrive.errors import UserError


def _cmd_list(a: argparse.Namespace) -> int:
    from dataclasses import asdict

    from edgedrive.hardware.cameras import devices
    from edgedrive.hardware.cameras.capture import gstreamer_support
    from edgedrive.storage.paths import refuse_url

    refuse_url(a.dev, "--dev", "it names a device of this machine", "give /dev/videoN")
    found = devices.list_devices(a.dev)
    if a.json:
        print(json.dumps([asdict(d) for d in found], indent=2))
        return 0
    for line in devices.describe(found):
        print(line)
    print(gstreamer_support()[1])
    return 0


def _positive(kind: type, what: str):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what}: expected a number, got {text!r}") from None
        if value < 0:
            raise argparse.ArgumentTypeError(f"{what}: expected >= 0, got {text!r}")
        return value

    return parse


def measure(source, frames: int, seconds: float) -> dict:
    """Read up to ``frames`` frames or for ``seconds`` s from an opened source: the rate from
    the frames' stamps and from the wall clock, whether the stamps rose, the last frame."""
    from edgedrive.hardware.cameras import BadFrame

    stamps, bad, last = [], 0, None
    t0 = time.monotonic()
    while len(stamps) < frames and time.monotonic() - t0 < seconds:
        try:
            frame = source.read()
        except BadFrame:
            bad += 1
            continue
        if frame is None:
            break
        stamps.append(frame.stamp)
        last = frame
    wall = time.monotonic() - t0
    gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
    return {
        "frames": len(stamps),
        "bad_frames": bad,
        "seconds": round(wall, 3),
        "fps_wall": round((len(stamps) - 1) / wall, 2) if len(stamps) > 1 and wall > 0 else 0.0,
        "fps_stamps": round(1.0 / statistics.median(gaps), 2) if gaps and min(gaps) > 0 else 0.0,
        "stamps_increasing": all(g > 0 for g in gaps),
        "size": f"{last.width}x{last.height}" if last else None,
        "encoding": last.encoding if last else None,
        "_last": last,
    }


def _cmd_test(a: argparse.Namespace) -> int:
    import cv2

    from edgedrive.config import ConfigError
    from edgedrive.hardware.cameras import SourceLost, SourceOptions, open_source
    from edgedrive.storage.paths import refuse_url

    refuse_url(a.save, "--save", "the frame is written here", "save locally, then upload it")

    opts = SourceOptions(
        width=a.width,
        height=a.height,
        fps=a.fps,
        pixel_format=a.pixel_format,
        rate=a.rate,
        passthrough=not a.decode,
        timeout_s=a.timeout,
    )
    try:
        source = open_source(a.source, opts)
    except ConfigError as err:  # a SOURCE argument, not a config file: exit 1, as for a path
        raise UserError(str(err)) from None
    try:
        source.open()
    except SourceLost as err:
        raise UserError(f"camera test: {err}") from None
    try:
        print(f"opened {source.description}")
        for w in getattr(source, "warnings", []):
            print(f"warning: {w}")
        try:
            result = measure(source, a.frames, a.seconds)
        except SourceLost as err:
            raise UserError(f"camera test: {err}") from None
    finally:
        source.close()
    last = result.pop("_last")
    if last is None:
        raise UserError(f"camera test: {a.source} gave no frame in {a.seconds:g} s")
    out = Path(a.save)
    out.parent.mkdir(parents=True, exist_ok=True)
    if last.jpeg is not None and out.suffix.lower() in (".jpg", ".jpeg"):
        out.write_bytes(last.jpeg)  # the camera's own JPEG, as it sent it
    elif not cv2.imwrite(str(out), last.bgr()):
        raise UserError(f"{out}: OpenCV could not write the frame (use .jpg or .png)")
    result["saved"] = str(out)
    for key, value in result.items():
        print(f"{key:18s} {value}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``camera`` and its verbs to the top-level ``sub``."""
    parent = verb(
        sub,
        "camera",
        "cameras on this machine: list V4L2 devices, test a camera source",
        "edgedrive camera list\nedgedrive camera test /dev/video0 --width 640 --height 480\n"
        "edgedrive camera test http://127.0.0.1:8080/?action=stream",
    )
    verbs = parent.add_subparsers(dest="camera_verb", metavar="VERB", required=True)
    parent.edgedrive_verbs = verbs
    s = verb(
        verbs,
        "list",
        "list the V4L2 devices with their pixel formats, sizes and rates",
        "edgedrive camera list\nedgedrive camera list --json",
        description="Read each /dev/video* device's formats, sizes and frame rates from its "
        "driver (V4L2 ioctls), and say whether this OpenCV can open GStreamer pipelines.",
    )
    s.add_argument("--dev", default="/dev", help="folder of the video device nodes")
    s.add_argument("--json", action="store_true", help="print JSON instead of text")
    s.set_defaults(func=_cmd_list)
    s = verb(
        verbs,
        "test",
        "read frames from a camera source: the negotiated mode, measured fps, a saved frame",
        "edgedrive camera test /dev/video0 --pixel-format mjpeg --fps 30\n"
        "edgedrive camera test picamera2 --width 640 --height 480\n"
        "edgedrive camera test runs/frames --rate 10 --save frame.png",
        description="Open SOURCE as the camera node would (/dev/videoN, gst:PIPELINE, "
        "picamera2[:N], http(s):// MJPEG, rtsp://, a video file or an image folder), read "
        "frames, print what the device gave, the rate from the frames' capture stamps and "
        "from the wall clock, and save the last frame (an MJPEG camera's own JPEG bytes when "
        "--save is a .jpg).",
    )
    s.add_argument("source", help="the camera source (as the node's source parameter)")
    s.add_argument("--frames", type=_positive(int, "--frames"), default=60, help="frames to read")
    s.add_argument("--seconds", type=_positive(float, "--seconds"), default=10.0, help="at most")
    s.add_argument("--width", type=_positive(int, "--width"), default=0, help="px (0: its own)")
    s.add_argument("--height", type=_positive(int, "--height"), default=0, help="px (0: its own)")
    s.add_argument("--fps", type=_positive(float, "--fps"), default=0.0, help="Hz (0: its own)")
    s.add_argument(
        "--pixel-format", choices=("auto", "mjpeg", "yuyv"), default="auto", help="V4L2 format"
    )
    s.add_argument(
        "--rate", type=_positive(float, "--rate"), default=0.0, help="replay Hz (0: its own)"
    )
    s.add_argument("--timeout", type=_positive(float, "--timeout"), default=2.0, help="stall, s")
    s.add_argument("--decode", action="store_true", help="decode MJPEG in OpenCV (no passthrough)")
    s.add_argument("--save", default="camera_test.jpg", help="where the last frame goes")
    s.set_defaults(func=_cmd_test)
