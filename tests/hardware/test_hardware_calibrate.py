"""``edgedrive calibrate car|diff``: --set, the interactive session, --neutral after a
SIGKILLed driver on a board that outlives it (a file-backed simulated PCA9685)."""

from __future__ import annotations

import io
import re
import signal
import subprocess
import sys
import textwrap

import pytest

from edgedrive.cli import main
from edgedrive.cli.calibrate import interactive
from edgedrive.hardware.motors.calibration import load_calibration
from edgedrive.hardware.motors.pca9685 import PCA9685
from edgedrive.hardware.motors.sim_board import SimBus

ADDR = 0x40


def test_set_writes_the_file_the_driver_reads(tmp_path, capsys):
    path = tmp_path / "car.yaml"
    rc = main(["calibrate", "car", str(path), "--set", "steering.left=470", "--set", "board.bus=3"])
    assert rc == 0
    cal = load_calibration(path)
    assert (cal.steering.left, cal.board.bus) == (470, 3)
    assert cal.throttle.stopped == 370  # DonkeyCar's default for what was not set
    assert re.search(r"steering.left +470 ticks +1918 us", capsys.readouterr().out)


def test_set_refuses_a_bad_value_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "car.yaml"
    assert main(["calibrate", "car", str(path), "--set", "throttle.stopped=600"]) == 2
    assert "throttle.stopped (600) must lie strictly between" in capsys.readouterr().err
    assert not path.exists()


def test_interactive_session_tries_keeps_and_saves(tmp_path):
    path = tmp_path / "car.yaml"
    sim = SimBus(addresses=[ADDR])
    board = PCA9685(sim, ADDR, sleep=lambda s: None)
    from edgedrive.hardware.motors.calibration import default_calibration

    seen = []
    out = io.StringIO()
    lines = iter(["s 480", "left", "t 400", "t 9999", "forward", "quit", "save", "quit"])

    def read(prompt: str) -> str:
        seen.append((sim.pulse(ADDR, 1), sim.pulse(ADDR, 0)))
        try:
            return next(lines)
        except StopIteration:
            raise EOFError from None

    rc = interactive(path, default_calibration("car"), board, read=read, out=out)
    assert rc == 0
    assert seen[0] == (375, 370)  # neutral before the first command
    assert seen[1] == (480, 370)  # the tried steering pulse is on the board
    assert seen[3] == (480, 400)
    text = out.getvalue()
    assert "0-4095 ticks, got 9999" in text
    assert "unsaved changes" in text
    cal = load_calibration(path)
    assert (cal.steering.left, cal.throttle.forward) == (480, 400)
    assert (sim.pulse(ADDR, 1), sim.pulse(ADDR, 0)) == (375, 370)  # neutral on the way out


def test_interactive_ends_in_neutral_on_ctrl_c(tmp_path):
    from edgedrive.hardware.motors.calibration import default_calibration

    sim = SimBus(addresses=[ADDR])
    board = PCA9685(sim, ADDR, sleep=lambda s: None)
    calls = iter(["t 450"])

    def read(prompt: str) -> str:
        for line in calls:
            return line
        raise KeyboardInterrupt

    rc = interactive(tmp_path / "c.yaml", default_calibration("car"), board, read, io.StringIO())
    assert rc == 1  # nothing saved
    assert sim.pulse(ADDR, 0) == 370


def test_diff_session_runs_a_motor(tmp_path):
    from edgedrive.hardware.motors.calibration import MOTOR_CHANNELS, default_calibration

    sim = SimBus(addresses=[0x60])
    board = PCA9685(sim, 0x60, sleep=lambda s: None)
    pwm = MOTOR_CHANNELS[2][0]
    seen = []
    lines = iter(["right 0.5", "stop", "set right.invert=true", "save", "quit"])

    def read(prompt: str) -> str:
        seen.append(sim.pulse(0x60, pwm))
        try:
            return next(lines)
        except StopIteration:
            raise EOFError from None

    path = tmp_path / "jetbot.yaml"
    assert interactive(path, default_calibration("diff"), board, read, io.StringIO()) == 0
    assert seen[1] == 2048 and seen[2] == 0
    assert load_calibration(path).right.invert is True


DRIVER = textwrap.dedent(
    """
    import sys, time
    from edgedrive.hardware.motors.calibration import load_calibration
    from edgedrive.hardware.motors.car import CarDriver
    from edgedrive.hardware.motors.pca9685 import PCA9685, open_bus
    from edgedrive.types import CarCommand

    cal = load_calibration(sys.argv[1])
    drv = CarDriver(cal, PCA9685(open_bus(cal.board.bus, cal.board.address), cal.board.address))
    drv.start(0.0)
    drv.command(CarCommand(0.5, 1.0), 1.0)
    print("driving", flush=True)
    time.sleep(600)
    """
)


@pytest.mark.parametrize("how", ["cli", "function"])
def test_neutral_after_a_sigkilled_driver(tmp_path, how):
    board_file = tmp_path / "board"
    cal_path = tmp_path / "car.yaml"
    sets = [f"board.bus=sim:{board_file}", "esc.arm_s=0"]
    assert main(["calibrate", "car", str(cal_path), *sum((["--set", s] for s in sets), [])]) == 0
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, str(cal_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "driving"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    sim = SimBus(board_file)
    # The premise: a dead driver's board keeps its last pulses (full throttle, half left).
    assert (sim.pulse(ADDR, 0), sim.pulse(ADDR, 1)) == (500, 418)
    if how == "cli":
        done = subprocess.run(
            [sys.executable, "-m", "edgedrive.cli", "calibrate", "car", str(cal_path), "--neutral"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        assert "throttle ch 0 = 370 ticks" in done.stdout
    else:
        from edgedrive.hardware.motors.neutral import neutral_for_node

        line = neutral_for_node("car_driver", {"calibration": str(cal_path)})
        assert line is not None and "steering ch 1 = 375" in line
        assert neutral_for_node("pilot", {"model": "x.onnx"}) is None
    assert (sim.pulse(ADDR, 0), sim.pulse(ADDR, 1)) == (370, 375)
    # The running chip was not put to sleep on the way (no gap in the ESC's pulses).
    tail = [w for w in sim.writes() if w.register == 0x00]
    assert all(not w.value & 0x10 for w in tail[-1:])


def test_neutral_on_another_bus(tmp_path, capsys):
    cal_path = tmp_path / "car.yaml"
    board_file = tmp_path / "empty"
    SimBus.create(board_file, [])
    assert main(["calibrate", "car", str(cal_path), "--set", "esc.arm_s=0"]) == 0
    rc = main(["calibrate", "car", str(cal_path), "--neutral", "--bus", f"sim:{board_file}"])
    assert rc == 0
    assert "neutral on PCA9685 at 0x40 (bus sim:" in capsys.readouterr().out
    assert SimBus(board_file).pulse(ADDR, 0) == 370
