"""``edgedrive calibrate car|diff FILE``: find a robot's motor pulses by trial, write the YAML;
``edgedrive calibrate camera|mount``: a camera's intrinsics, distortion and mount from a board.

As ``donkey calibrate``: pick a channel, try a pulse width, watch the wheels, keep the value.
Pulses are PCA9685 ticks (0-4095 of the PWM period), shown in microseconds beside them.
``--set FIELD=VALUE`` writes the file without a board; ``--neutral`` writes the file's neutral
to the board and exits (what a launcher does when a driver died); ``--show`` prints it.
``camera`` and ``mount`` are thin: the work is in :mod:`edgedrive.calibration`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from edgedrive.cli.common import verb
from edgedrive.config import ConfigError
from edgedrive.errors import UserError

CAR_FIELDS = {
    "left": "steering",
    "center": "steering",
    "right": "steering",
    "forward": "throttle",
    "stopped": "throttle",
    "reverse": "throttle",
}

CAR_HELP = """commands (ticks 0-4095; lift the wheels off the ground first):
  steering TICKS | s TICKS   try a pulse on the steering channel
  throttle TICKS | t TICKS   try a pulse on the ESC's channel
  left|center|right [TICKS]  keep TICKS (default: the last tried on steering) as that pulse
  forward|stopped|reverse [TICKS]  the same for the throttle
  set FIELD=VALUE            any field, e.g. set steering.channel=1, set esc.arm_s=2
  show | save | help
  quit (q)                   neutral and exit; refused with unsaved changes (quit! discards)"""

DIFF_HELP = """commands (duty -1..1; lift the wheels off the ground first):
  left DUTY | right DUTY     run that motor (> 0 should drive the robot forward)
  stop                       both motors coast
  set FIELD=VALUE            e.g. set right.invert=true, set left.trim=0.95, set wheel_base_m=0.12
  show | save | help
  quit (q)                   stop and exit; refused with unsaved changes (quit! discards)"""


def _load_or_default(path: Path, kind: str) -> Any:
    from edgedrive.hardware.motors.calibration import default_calibration, load_calibration

    if not path.exists():
        return default_calibration(kind)
    cal = load_calibration(path)
    if cal.kind != kind:
        raise ConfigError(f"{path}: a {cal.kind} calibration, not {kind}")
    return cal


def _show(cal: Any, out: TextIO) -> None:
    from edgedrive.hardware.motors.calibration import describe_pulses, dump_calibration

    if cal.kind == "car":
        for line in describe_pulses(cal):
            print(f"  {line}", file=out)
    else:
        print(dump_calibration(cal), end="", file=out)


class Session:
    """One interactive calibration: the file being edited, the board, the commands."""

    def __init__(self, path: Path, cal: Any, board: Any, out: TextIO) -> None:
        self.path, self.cal, self.board, self.out = path, cal, board, out
        self.saved = path.exists()
        self.tried: dict[str, int] = {}

    def say(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def neutral(self) -> None:
        if self.cal.kind == "car":
            self.board.set_ticks(self.cal.throttle.channel, self.cal.throttle.stopped)
            self.board.set_ticks(self.cal.steering.channel, self.cal.steering.center)
        else:
            for motor in (self.cal.left, self.cal.right):
                for ch in motor.channels:
                    self.board.set_ticks(ch, 0)

    def set(self, items: list[str]) -> None:
        from edgedrive.hardware.motors.calibration import with_values

        old = self.cal
        self.cal = with_values(self.cal, items, "set")
        if self.cal != old:
            self.saved = False
        if self.cal.board.frequency_hz != old.board.frequency_hz:
            self.board.configure(self.cal.board.frequency_hz)

    def save(self) -> None:
        from edgedrive.hardware.motors.calibration import save_calibration

        save_calibration(self.cal, self.path)
        self.saved = True
        self.say(f"saved {self.path}")

    def try_pulse(self, part: str, ticks: int) -> None:
        from edgedrive.hardware.motors.pca9685 import ticks_to_us

        channel = getattr(self.cal, part).channel
        self.board.set_ticks(channel, ticks)
        self.tried[part] = ticks
        us = ticks_to_us(ticks, self.cal.board.frequency_hz)
        self.say(f"{part} (channel {channel}): {ticks} ticks = {us:.0f} us")

    def try_duty(self, side: str, duty: float) -> None:
        from edgedrive.hardware.motors.diff import DiffDriver

        if not -1.0 <= duty <= 1.0:
            raise UserError(f"duty must be in [-1, 1], got {duty}")
        DiffDriver(self.cal, self.board)._motor(getattr(self.cal, side), duty)
        self.say(f"{side} motor {getattr(self.cal, side).motor}: duty {duty:+.2f}")

    def handle(self, line: str) -> bool:
        """One command; False to end the session."""
        words = line.split()
        if not words:
            return True
        cmd, args = words[0].lower(), words[1:]
        if cmd in ("quit", "q", "exit"):
            if not self.saved:
                self.say("unsaved changes: `save`, or `quit!` to discard them")
                return True
            return False
        if cmd == "quit!":
            return False
        if cmd == "help":
            self.say(CAR_HELP if self.cal.kind == "car" else DIFF_HELP)
        elif cmd == "show":
            _show(self.cal, self.out)
        elif cmd == "save":
            self.save()
        elif cmd == "set":
            self.set(args)
            _show(self.cal, self.out)
        elif self.cal.kind == "car":
            self._car(cmd, args)
        else:
            self._diff(cmd, args)
        return True

    def _car(self, cmd: str, args: list[str]) -> None:
        part = {"s": "steering", "t": "throttle"}.get(cmd, cmd)
        if part in ("steering", "throttle"):
            if len(args) != 1:
                raise UserError(f"{part} TICKS: give one pulse width in ticks")
            self.try_pulse(part, _ticks(args[0]))
        elif cmd in CAR_FIELDS:
            part = CAR_FIELDS[cmd]
            if args:
                ticks = _ticks(args[0])
            elif part in self.tried:
                ticks = self.tried[part]
            else:
                raise UserError(f"{cmd}: try a pulse first (`{part} TICKS`) or give TICKS")
            self.set([f"{part}.{cmd}={ticks}"])
            self.say(f"{part}.{cmd} = {ticks} (not saved yet)")
        else:
            raise UserError(f"unknown command {cmd!r}; `help` lists them")

    def _diff(self, cmd: str, args: list[str]) -> None:
        if cmd in ("left", "right"):
            if len(args) != 1:
                raise UserError(f"{cmd} DUTY: give one duty in [-1, 1]")
            try:
                duty = float(args[0])
            except ValueError:
                raise UserError(f"{cmd}: duty must be a number, got {args[0]!r}") from None
            self.try_duty(cmd, duty)
        elif cmd == "stop":
            self.neutral()
            self.say("both motors coasting")
        else:
            raise UserError(f"unknown command {cmd!r}; `help` lists them")


def _ticks(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise UserError(f"a pulse width is an integer number of ticks, got {text!r}") from None
    if not 0 <= value <= 4095:
        raise UserError(f"a pulse width is 0-4095 ticks, got {value}")
    return value


def interactive(
    path: Path,
    cal: Any,
    board: Any,
    read: Callable[[str], str] = input,
    out: TextIO = sys.stdout,
) -> int:
    """The command loop; neutral on the way out, whatever ends it. 0, or 1 when unsaved."""
    session = Session(path, cal, board, out)
    board.configure(cal.board.frequency_hz)
    session.neutral()
    session.say(
        f"{board.name}: neutral written. Wheels off the ground! An ESC arms on neutral: wait "
        "for its beeps. `help` lists the commands."
    )
    _show(cal, out)
    try:
        while True:
            try:
                line = read("calibrate> ")
            except EOFError:
                break
            try:
                if not session.handle(line):
                    break
            except UserError as err:  # ConfigError too: a bad value, the session goes on
                session.say(f"error: {err}")
    except KeyboardInterrupt:
        session.say("")
    finally:
        session.neutral()
        board.close()
    if not session.saved:
        session.say(f"not saved: {path} unchanged")
        return 1
    return 0


def _cmd(kind: str) -> Callable[[argparse.Namespace], int]:
    def run(a: argparse.Namespace) -> int:
        from edgedrive.hardware.motors.calibration import save_calibration, with_values
        from edgedrive.hardware.motors.neutral import write_neutral
        from edgedrive.hardware.motors.node_support import bus_param
        from edgedrive.storage.paths import refuse_url

        refuse_url(
            a.file,
            "FILE",
            "the calibration is read and written beside the robot's driver",
            "calibrate into a local file, then `edgedrive storage push` its folder",
        )
        path = Path(a.file)
        bus = bus_param(a.bus) if a.bus else None
        if a.neutral:
            if not path.exists():
                raise ConfigError(f"{path}: file not found (--neutral needs the calibration)")
            print(write_neutral(path, bus))
            return 0
        cal = _load_or_default(path, kind)
        if a.set:
            cal = with_values(cal, a.set)
            save_calibration(cal, path)
            print(f"wrote {path}")
            _show(cal, sys.stdout)
            return 0
        if a.show:
            _show(cal, sys.stdout)
            return 0
        from edgedrive.hardware.motors.pca9685 import PCA9685, open_bus

        spec = cal.board.bus if bus is None else bus
        board = PCA9685(open_bus(spec, cal.board.address), cal.board.address)
        board.name = f"PCA9685 at {cal.board.address:#04x} on bus {spec}"
        return interactive(path, cal, board)

    return run


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``calibrate`` and its subcommands to the top-level ``sub``."""
    parser = sub.choices.get("calibrate")
    if parser is None:
        parser = verb(
            sub,
            "calibrate",
            "calibrate robot hardware: motor pulses (car, diff), a camera (camera, mount)",
            "edgedrive calibrate car car.yaml\nedgedrive calibrate car car.yaml --neutral\n"
            "edgedrive calibrate camera photos/ --board checkerboard --squares 9x6 "
            "--square 0.025 --base originbot_x3 --out my_camera.yaml",
        )
        parser.edgedrive_verbs = parser.add_subparsers(
            dest="calibrate_verb", metavar="WHAT", required=True
        )
    verbs = parser.edgedrive_verbs
    for kind, what, example in (
        (
            "car",
            "a Donkey car's steering servo and ESC on a PCA9685",
            "edgedrive calibrate car car.yaml\n"
            "edgedrive calibrate car car.yaml --set steering.left=460 --set throttle.stopped=370\n"
            "edgedrive calibrate car car.yaml --neutral",
        ),
        (
            "diff",
            "a JetBot's motor HAT (PCA9685 + TB6612): motors, directions, trims",
            "edgedrive calibrate diff jetbot.yaml\n"
            "edgedrive calibrate diff jetbot.yaml --set right.invert=true --set left.trim=0.95",
        ),
    ):
        s = verb(
            verbs,
            kind,
            f"{what}: try pulses, keep them, write the YAML the driver reads",
            example,
            description=f"Calibrate {what}. Without flags: an interactive session on the board "
            "(wheels off the ground; `help` lists its commands), neutral written at the start "
            "and on every way out. The file is created from DonkeyCar's or the JetBot's "
            "defaults when it does not exist. See docs/hardware.md.",
        )
        s.add_argument("file", help="the calibration YAML (read if it exists, written on save)")
        s.add_argument(
            "--set",
            action="append",
            metavar="FIELD=VALUE",
            help="set a field and write the file, no board needed (repeatable), e.g. "
            "steering.left=460 (default: none; without it and --neutral/--show, a session)",
        )
        s.add_argument(
            "--neutral",
            action="store_true",
            help="write the file's neutral to the board and exit (a dead driver's board)",
        )
        s.add_argument("--show", action="store_true", help="print the pulses and exit")
        s.add_argument(
            "--bus", help="the I2C bus (a number, or sim:PATH) (default: the file's board.bus)"
        )
        s.set_defaults(func=_cmd(kind))
    _register_camera(verbs)
    _register_mount(verbs)
    _register_board(verbs)


# -- camera and mount ---------------------------------------------------------------------

MODEL_NAMES = {
    "pinhole": "plumb_bob",
    "rational": "rational_polynomial",
    "fisheye": "equidistant",
}


def _board_args(s: argparse.ArgumentParser) -> None:
    from edgedrive.calibration.boards import DICTIONARIES

    s.add_argument(
        "--board",
        choices=("checkerboard", "charuco"),
        default="checkerboard",
        help="the board's kind (default: checkerboard)",
    )
    s.add_argument(
        "--squares",
        required=True,
        metavar="COLSxROWS",
        help="squares across and down as printed, e.g. 9x6 (a 9x6 checkerboard has 8x5 "
        "inner corners)",
    )
    s.add_argument("--square", type=float, required=True, metavar="M", help="a square's side, in m")
    s.add_argument(
        "--marker", type=float, default=0.0, metavar="M", help="ChArUco: a marker's side, in m"
    )
    s.add_argument(
        "--dictionary",
        choices=DICTIONARIES,
        default="4x4_50",
        help="ChArUco: the ArUco dictionary (default: 4x4_50)",
    )


def _board(a: argparse.Namespace) -> Any:
    from edgedrive.calibration.boards import Board, parse_squares

    cols, rows = parse_squares(a.squares)
    return Board(a.board, cols, rows, a.square, a.marker, a.dictionary)


def _refuse_outputs(a: argparse.Namespace, flags: tuple[str, ...]) -> None:
    from edgedrive.storage.paths import refuse_url

    for flag in flags:
        refuse_url(
            getattr(a, flag.strip("-").replace("-", "_")),
            flag,
            "a calibration is written beside the robot that uses it",
            "write it to a local file, then `edgedrive storage push` its folder",
        )


def _local_source(source: str, image_topic: str | None) -> str:
    """SOURCE as the camera sources take it: a URL of an uploaded folder, bag or file is
    fetched; http(s)://, rtsp:// and devices are cameras, left as they are."""
    from edgedrive.storage.paths import input_path
    from edgedrive.storage.urls import is_remote

    if is_remote(source):
        return str(input_path(source))
    low = source.strip().lower()
    device = low.startswith(("/dev/video", "v4l2:", "gst:", "picamera2", "http", "rtsp"))
    if not device and " ! " not in source and not Path(source).exists():
        what = "bag" if image_topic else "image, folder or video file"
        raise UserError(f"SOURCE {source}: no such {what}")
    if image_topic is None:
        from edgedrive.hardware.cameras import source_kind

        source_kind(source)  # an unknown form is an error naming the forms, before any work
    return source


def _frames(source: str, image_topic: str | None, every: int) -> Any:
    from edgedrive.calibration.intrinsics import iter_frames

    if image_topic is None and Path(source).is_file():
        from edgedrive.hardware.cameras.replay import IMAGE_SUFFIXES

        if Path(source).suffix.lower() in IMAGE_SUFFIXES:
            import cv2

            img = cv2.imread(source, cv2.IMREAD_COLOR)
            if img is None:
                raise ConfigError(f"{source}: OpenCV cannot decode this image")
            return iter([(Path(source).name, img)])
    return iter_frames(source, image_topic, every)


def _is_live(source: str, image_topic: str | None) -> bool:
    if image_topic is not None:
        return False
    from edgedrive.hardware.cameras import source_kind

    return source_kind(source) not in ("folder", "file")


def _camera_cmd(a: argparse.Namespace) -> int:
    from edgedrive.calibration import intrinsics as cal
    from edgedrive.camera import load_camera

    _refuse_outputs(a, ("--out", "--camera-info", "--residuals"))
    source = _local_source(a.source, a.image_topic)
    base = load_camera(a.base)
    board = _board(a)
    model = MODEL_NAMES[a.model]
    if a.every < 1:
        raise UserError(f"--every: {a.every}: take every N-th frame, N >= 1")
    if not 0.5 <= a.max_blur <= 50:
        raise UserError(f"--max-blur: {a.max_blur} px: expected 0.5..50")
    if not 0 <= a.min_change <= 4:
        raise UserError(f"--min-change: {a.min_change}: expected 0..4 (0: keep every view)")
    live = _is_live(source, a.image_topic)
    limit = a.max_frames if a.max_frames is not None else (40 if live else 0)
    out = Path(a.out)
    info_path = Path(a.camera_info) if a.camera_info else out.with_suffix(".camera_info.yaml")
    png_path = Path(a.residuals) if a.residuals else out.with_suffix(".residuals.png")
    col = cal.Collector(board, max_blur_px=a.max_blur, min_change=a.min_change)
    print(f"{board.describe()}; model {model}; reading {a.source}")
    if live:
        print(f"live camera: move the board around; stops at {limit} views (Ctrl-C: stop now)")
    unreadable: list[str] = []
    try:
        for name, img in _frames(source, a.image_topic, a.every):
            if img is None:
                unreadable.append(name)
                continue
            v = col.add(name, img)
            if v.status == "accepted":
                print(f"{name}: accepted ({v.detail}); {col.coverage_line()}", flush=True)
            elif v.status in ("blurred", "wrong size"):
                print(f"{name}: rejected, {v.status}: {v.detail}", flush=True)
            if limit and len(col.views) >= limit:
                break
    except KeyboardInterrupt:
        print("stopped; calibrating with the views so far")
    print(f"{col.frames} frames read: {len(col.views)} accepted; {col.coverage_line()}")
    for line in col.rejection_lines():
        print(line)
    if unreadable:
        print(f"unreadable {len(unreadable)}: {', '.join(unreadable[:8])}")
    low = [k for k, v in col.coverage().items() if v < 1.0]
    if low:
        print(
            f"coverage below the target in {', '.join(low)}: more views there (and tilted) "
            "make the numbers more certain"
        )
    assert col.size is not None or not col.views
    result = cal.calibrate(col.views, col.names, col.size or (0, 0), model)
    for line in result.summary():
        print(line)
    name = a.name or base.name
    spec = cal.profile_from(result, base, name)
    header = [
        f"{name}: calibrated by `edgedrive calibrate camera` from {a.source}",
        f"{board.describe()}; {len(result.names)} views, RMS reprojection error "
        f"{result.rms_px:.3f} px",
        f"mounting (height_m, pitch_deg, ...) from the base profile {a.base}: measure it with "
        "`edgedrive calibrate mount`",
    ]
    cal.write_text(out, cal.profile_yaml(spec, header))
    cal.write_text(info_path, cal.camera_info_yaml(spec, name))
    import cv2

    png_path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(png_path), cal.residual_image(result))
    print(f"wrote {out} (camera profile), {info_path} (camera_info), {png_path} (residuals)")
    return 0


def _mount_cmd(a: argparse.Namespace) -> int:
    import numpy as np

    from edgedrive.calibration import intrinsics as cal
    from edgedrive.calibration.mount import mounted, solve_mount
    from edgedrive.camera import Camera, load_camera

    _refuse_outputs(a, ("--out",))
    source = _local_source(a.source, a.image_topic)
    spec = load_camera(a.profile)
    board = _board(a)
    if not 0.0 <= a.thickness <= 0.05:
        raise UserError(f"--thickness: {a.thickness} m: expected 0..0.05")
    if a.frames < 1:
        raise UserError(f"--frames: {a.frames}: expected at least 1")
    if not spec.has_distortion:
        print(
            f"{a.profile}: no distortion in this profile; calibrate the lens first "
            "(`edgedrive calibrate camera`) unless it really has none"
        )
    camera = Camera(spec)
    mounts = []
    seen = 0
    for name, img in _frames(source, a.image_topic, 1):
        if img is None:
            continue
        seen += 1
        if (img.shape[1], img.shape[0]) != (spec.width, spec.height):
            raise UserError(
                f"{name}: {img.shape[1]}x{img.shape[0]} px, but {a.profile} is "
                f"{spec.width}x{spec.height}: calibrate this camera's size first"
            )
        import cv2

        det = board.detect(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
        if det is None:
            continue
        m = solve_mount(camera, board, det, a.board_x, a.board_y, a.board_yaw, a.thickness)
        print(f"{name}: {m.summary()}")
        mounts.append(m)
        if len(mounts) >= a.frames:
            break
    if not mounts:
        raise UserError(f"{a.source}: the board was not found in {seen} frame(s)")
    fields = ("height_m", "pitch_deg", "roll_deg", "yaw_deg", "x_m", "y_m", "rms_px")
    med = {f: float(np.median([getattr(m, f) for m in mounts])) for f in fields}
    from edgedrive.calibration.mount import Mount

    m = Mount(**med, corners=mounts[0].corners)
    if len(mounts) > 1:
        print(f"median of {len(mounts)} frames: {m.summary()}")
    new = mounted(spec, m, place=not a.no_place)
    header = [
        f"{new.name}: mount by `edgedrive calibrate mount` from {a.source} (board centre at "
        f"x {a.board_x} m, y {a.board_y} m, thickness {a.thickness} m)",
        f"intrinsics and distortion from {a.profile}",
    ]
    cal.write_text(a.out, cal.profile_yaml(new, header))
    print(f"wrote {a.out}")
    return 0


def _board_cmd(a: argparse.Namespace) -> int:
    import cv2

    _refuse_outputs(a, ("--out",))
    board = _board(a)
    if not 72 <= a.dpi <= 1200:
        raise UserError(f"--dpi: {a.dpi}: expected 72..1200")
    px = max(int(round(board.square_m / 0.0254 * a.dpi)), 8)
    img = board.image(px)
    out = Path(a.out)
    if out.suffix.lower() not in (".png", ".bmp", ".tif", ".tiff"):
        raise UserError(f"--out {out}: write a lossless image (.png)")
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), img):
        raise UserError(f"--out {out}: OpenCV cannot write this file")
    h, w = img.shape
    size_mm = (w / a.dpi * 25.4, h / a.dpi * 25.4)
    print(
        f"wrote {out}: {board.describe()}, {w}x{h} px = {size_mm[0]:.0f}x{size_mm[1]:.0f} mm "
        f"at {a.dpi} dpi ({px} px a square). Print at 100 % (no fit-to-page), glue it flat, "
        "and measure a square: give that as --square"
    )
    return 0


def _register_board(verbs: argparse._SubParsersAction) -> None:
    s = verb(
        verbs,
        "board",
        "draw a calibration board to print",
        "edgedrive calibrate board --board charuco --squares 7x5 --square 0.04 "
        "--marker 0.03 --out board.png",
    )
    _board_args(s)
    s.add_argument("--out", required=True, help="the PNG to write")
    s.add_argument("--dpi", type=int, default=300, help="the printer's resolution (default: 300)")
    s.set_defaults(func=_board_cmd)


def _register_camera(verbs: argparse._SubParsersAction) -> None:
    s = verb(
        verbs,
        "camera",
        "a camera's intrinsics and lens distortion from views of a board",
        "edgedrive calibrate camera photos/ --board checkerboard --squares 9x6 --square 0.025 "
        "--base originbot_x3 --out my_x3.yaml\n"
        "edgedrive calibrate camera /dev/video0 --board charuco --squares 7x5 --square 0.04 "
        "--marker 0.03 --model fisheye --base jetbot.yaml --out jetbot_cal.yaml\n"
        "edgedrive calibrate camera runs/bag1 --image-topic /image_raw --squares 9x6 "
        "--square 0.025 --base originbot_x3 --out x3.yaml",
        description="Find the board in each frame of SOURCE (a bag with --image-topic, an "
        "image folder, a video file or a live camera in the camera node's forms), say which "
        "frames it keeps and why it rejects the others (no board, blurred, a duplicate view), "
        "with the coverage of x, y, size and skew; then fit the lens (pinhole with "
        "radial-tangential distortion, or fisheye), print the RMS reprojection error and "
        "each frame's, and write a camera profile (the base profile's mounting kept), ROS's "
        "camera_info YAML and a picture of the residuals. See docs/calibration.md.",
    )
    s.add_argument(
        "source",
        help="a bag (with --image-topic), an image folder, a video file or a live camera "
        "(/dev/videoN, http(s)://, rtsp://, gst:..., picamera2)",
    )
    _board_args(s)
    s.add_argument(
        "--model",
        choices=tuple(MODEL_NAMES),
        default="pinhole",
        help="pinhole (k1 k2 p1 p2 k3), rational (k1..k6, p1 p2) or fisheye (k1..k4, "
        "equidistant: wide lenses such as the JetBot's) (default: pinhole)",
    )
    s.add_argument(
        "--base",
        required=True,
        metavar="PROFILE",
        help="the camera profile (a name or YAML) whose mounting and rate the result keeps",
    )
    s.add_argument("--out", required=True, help="the camera profile YAML to write")
    s.add_argument(
        "--camera-info",
        help="ROS camera_info YAML to write (default: OUT with .camera_info.yaml)",
    )
    s.add_argument(
        "--residuals", help="residual picture PNG to write (default: OUT with .residuals.png)"
    )
    s.add_argument("--name", help="the profile's and camera_info's camera name (default: base's)")
    s.add_argument(
        "--image-topic", help="a bag's image topic, SOURCE then being a bag (default: none)"
    )
    s.add_argument("--every", type=int, default=1, help="use every N-th frame (default: 1)")
    s.add_argument(
        "--max-frames",
        type=int,
        help="stop after this many accepted views (default: 40 for a live camera, all of a "
        "recording)",
    )
    s.add_argument(
        "--max-blur",
        type=float,
        default=4.0,
        metavar="PX",
        help="reject a frame whose board edges are wider than this, px (default: 4)",
    )
    s.add_argument(
        "--min-change",
        type=float,
        default=0.1,
        help="reject a view whose x+y+size+skew differ by less than this from a kept one "
        "(default: 0.1)",
    )
    s.set_defaults(func=_camera_cmd)


def _register_mount(verbs: argparse._SubParsersAction) -> None:
    s = verb(
        verbs,
        "mount",
        "a camera's height, pitch and roll from a board lying on the floor",
        "edgedrive calibrate mount board.png --profile my_x3.yaml --squares 9x6 "
        "--square 0.025 --board-x 0.35 --out my_x3.yaml",
        description="Lay the board flat on the floor in front of the robot, its printed top "
        "away from the robot, and measure where its centre is (x forward, y left of the "
        "point on the floor below the axle centre, m). One frame of SOURCE (an image, a "
        "folder, a video, a bag with --image-topic or a live camera) gives the camera's "
        "height, pitch and roll, and from the board's place its x, y and yaw, written into "
        "the profile. See docs/calibration.md.",
    )
    s.add_argument("source", help="an image file, or any source `calibrate camera` takes")
    _board_args(s)
    s.add_argument(
        "--profile",
        required=True,
        help="the calibrated camera profile (intrinsics and distortion; a name or YAML)",
    )
    s.add_argument("--out", required=True, help="the camera profile YAML to write")
    s.add_argument(
        "--board-x", type=float, required=True, metavar="M", help="the board centre's x, m"
    )
    s.add_argument(
        "--board-y", type=float, default=0.0, metavar="M", help="its y, m, left + (default: 0)"
    )
    s.add_argument(
        "--board-yaw",
        type=float,
        default=0.0,
        metavar="DEG",
        help="the board turned left from square-on, deg (default: 0)",
    )
    s.add_argument(
        "--thickness",
        type=float,
        default=0.0,
        metavar="M",
        help="the board's thickness, m: its face is that far above the floor (default: 0)",
    )
    s.add_argument(
        "--frames",
        type=int,
        default=1,
        help="the median over this many frames with the board (default: 1)",
    )
    s.add_argument(
        "--image-topic", help="a bag's image topic, SOURCE then being a bag (default: none)"
    )
    s.add_argument(
        "--no-place",
        action="store_true",
        help="write only height, pitch and roll (keep the profile's x, y and yaw)",
    )
    s.set_defaults(func=_mount_cmd)
