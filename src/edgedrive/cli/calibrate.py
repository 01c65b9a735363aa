"""``edgedrive calibrate car|diff FILE``: find a robot's motor pulses by trial, write the YAML.

As ``donkey calibrate``: pick a channel, try a pulse width, watch the wheels, keep the value.
Pulses are PCA9685 ticks (0-4095 of the PWM period), shown in microseconds beside them.
``--set FIELD=VALUE`` writes the file without a board; ``--neutral`` writes the file's neutral
to the board and exits (what a launcher does when a driver died); ``--show`` prints it.
Other ``calibrate`` subcommands (a camera) join the same group.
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
            "calibrate robot hardware: motor pulses (car, diff)",
            "edgedrive calibrate car car.yaml\nedgedrive calibrate car car.yaml --neutral",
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
