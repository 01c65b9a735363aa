"""The one-shot stop: neutral pulses written to a board whose driver process is gone.

A PCA9685 keeps its last pulses when the process that set them dies, so a SIGKILLed car
driver leaves the ESC at its last throttle. :func:`write_neutral` opens the board a
calibration file names and writes that file's neutral (steering centre and throttle stopped;
both motors coasting for a diff drive) without re-programming a chip that already runs at the
file's frequency (its outputs never blink). The launcher calls :func:`neutral_for_node` for
each node of a profile that ended; ``edgedrive calibrate car|diff FILE --neutral`` is the
same from a shell.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from edgedrive.hardware.motors.calibration import (
    CarCalibration,
    load_calibration,
)
from edgedrive.hardware.motors.pca9685 import PCA9685, open_bus, ticks_to_us

#: The edgedrive nodes that hold a board, and the parameter naming their calibration file.
DRIVER_NODES = {
    "car_driver": "calibration",
    "diff_driver": "calibration",
    "edgedrive.ros.nodes.car_driver:CarDriverNode": "calibration",
    "edgedrive.ros.nodes.diff_driver:DiffDriverNode": "calibration",
}


def write_neutral(path: str | Path, bus: int | str | None = None) -> str:
    """Write neutral to the board of the calibration file ``path`` (``bus`` overrides the
    file's); a line saying what was written. BoardError when the board does not answer."""
    cal = load_calibration(path)
    spec = cal.board.bus if bus in (None, "") else bus
    board = PCA9685(open_bus(spec, cal.board.address), cal.board.address)
    try:
        board.configure(cal.board.frequency_hz)
        freq = cal.board.frequency_hz
        if isinstance(cal, CarCalibration):
            s, t = cal.steering, cal.throttle
            board.set_ticks(t.channel, t.stopped)  # the ESC first: it is what moves the car
            board.set_ticks(s.channel, s.center)
            return (
                f"neutral on {board.name} (bus {spec}): throttle ch {t.channel} = {t.stopped} "
                f"ticks ({ticks_to_us(t.stopped, freq):.0f} us), steering ch {s.channel} = "
                f"{s.center} ticks ({ticks_to_us(s.center, freq):.0f} us)"
            )
        for motor in (cal.left, cal.right):
            for ch in motor.channels:
                board.set_ticks(ch, 0)
        return f"neutral on {board.name} (bus {spec}): motors {cal.left.motor} and {cal.right.motor} coasting"
    finally:
        board.close()


def neutral_for_node(node: str, parameters: Mapping[str, Any]) -> str | None:
    """For a launch profile's node that ended: the neutral written to its board (a line), or
    None when the node drives no board. Errors (no board answering, a bad file) raise."""
    key = DRIVER_NODES.get(node)
    if key is None or not parameters.get(key):
        return None
    return write_neutral(str(parameters[key]), parameters.get("bus") or None)
