"""What the car and diff driver nodes share, ROS-free: opening the board a node's parameters
name, the E-stop holders, and the health line."""

from __future__ import annotations

from collections import Counter
from typing import Any

from edgedrive.errors import UserError
from edgedrive.hardware.motors.calibration import Calibration, load_calibration
from edgedrive.hardware.motors.pca9685 import PCA9685, open_bus

#: Counts that mean a command was not applied as sent (the others: applied, clamped...).
REFUSALS = ("nonfinite", "out_of_range", "estop", "arming")


def bus_param(value: Any) -> int | str | None:
    """A node's ``bus`` parameter: "" (the file's), a bus number, or ``sim:PATH``."""
    text = str(value).strip()
    if not text:
        return None
    if text.isdigit():
        return int(text)
    if text.startswith("sim:"):
        return text
    raise UserError(
        f"bus must be empty (the calibration file's), a number or sim:PATH, got {text!r}"
    )


def open_driver_board(node: str, path: Any, kind: str, bus: Any) -> tuple[Calibration, PCA9685]:
    """The calibration (of ``kind``) and its board, for node ``node``'s parameters."""
    if not str(path):
        raise UserError(
            f"{node}: parameter calibration is empty; give the file `edgedrive calibrate "
            f"{kind} --out FILE` wrote"
        )
    cal = load_calibration(str(path))
    if cal.kind != kind:
        raise UserError(f"{node}: {path} is a {cal.kind} calibration; this node needs {kind}")
    spec = bus_param(bus)
    spec = cal.board.bus if spec is None else spec
    board = PCA9685(open_bus(spec, cal.board.address), cal.board.address)
    board.name = f"PCA9685 at {cal.board.address:#04x} on bus {spec}"
    return cal, board


class EstopHolders:
    """E-stop topics' last values: held while any of them said True."""

    def __init__(self) -> None:
        self.values: dict[str, bool] = {}

    def update(self, topic: str, value: bool) -> bool:
        self.values[topic] = bool(value)
        return self.held

    @property
    def held(self) -> bool:
        return any(self.values.values())

    def holders(self) -> list[str]:
        return sorted(t for t, v in self.values.items() if v)


def new_refusals(before: Counter, after: Counter) -> list[str]:
    """The refusal reasons counted between two snapshots of a driver's counts."""
    return [r for r in REFUSALS if after[r] > before[r]]


def health(stopped: str, counts: Counter) -> tuple[bool, str]:
    """(ok, message) for /diagnostics: not ok while stopped; the counts in the message."""
    shown = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    if stopped:
        return False, f"neutral: {stopped}" + (f" ({shown})" if shown else "")
    return True, shown
