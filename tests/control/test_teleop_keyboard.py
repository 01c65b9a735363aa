"""The terminal keyboard: teleop_twist_keyboard's keys fed as sequences to the ROS-free core,
and the raw terminal over a pty (restored on exit, on an exception and on SIGTERM)."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import termios
import time

import pytest

from edgedrive.errors import UserError
from edgedrive.teleop.keyboard import MOVE_KEYS, KeyboardTeleop
from edgedrive.teleop.terminal import EOF, RawTerminal
from edgedrive.types import Twist


def _feed(core: KeyboardTeleop, keys: str, t0: float = 0.0, dt: float = 0.05) -> float:
    t = t0
    for k in keys:
        core.key(k, t)
        t += dt
    return t


@pytest.mark.parametrize(
    ("key", "linear", "angular"),
    [
        ("i", 1, 0), ("o", 1, -1), ("u", 1, 1), ("j", 0, 1), ("l", 0, -1),
        (",", -1, 0), (".", -1, 1), ("m", -1, -1),
    ],
)  # fmt: skip
def test_each_move_key_is_teleop_twist_keyboards(key, linear, angular) -> None:
    core = KeyboardTeleop(speed=0.3, turn=1.2)
    core.key(key, 0.0)
    assert core.twist(0.1) == Twist(0.3 * linear, 1.2 * angular)


def test_k_and_any_other_key_stop() -> None:
    core = KeyboardTeleop()
    for stop_key in ("k", " ", "a", "\x1b", "[", "K"):
        core.key("i", 0.0)
        assert core.twist(0.01).linear_x > 0
        core.key(stop_key, 0.02)
        assert core.twist(0.03) == Twist(0.0, 0.0), repr(stop_key)
    assert core.stops == 6 and not core.quit


def test_speed_keys_step_by_ten_percent_and_keep_moving_within_the_maxima() -> None:
    core = KeyboardTeleop(speed=0.2, turn=1.0, max_speed=0.25, max_turn=2.0)
    t = _feed(core, "iq")
    assert core.twist(t) == Twist(pytest.approx(0.22), pytest.approx(0.0))
    _feed(core, "wwww", t)  # 0.22 x 1.1^4 > 0.25: capped
    assert core.speed == 0.25 and core.turn == pytest.approx(1.1)
    _feed(core, "xzec", t)
    assert core.speed == pytest.approx(0.25 * 0.9 * 0.9)
    assert core.turn == pytest.approx(1.1 * 0.9 * 1.1 * 0.9)


def test_no_key_for_the_timeout_stops_and_repeats_keep_it_going() -> None:
    core = KeyboardTeleop(key_timeout_s=0.5)
    core.key("i", 0.0)
    # A held key: repeats every 30 ms for 2 s keep it moving.
    t = 0.0
    while t < 2.0:
        core.key("i", t)
        assert core.twist(t + 0.01).linear_x > 0
        t += 0.03
    assert core.twist(t + 0.4).linear_x > 0
    assert core.twist(t + 0.6) == Twist(0.0, 0.0)
    assert core.timeouts == 1
    assert core.twist(t + 5.0) == Twist(0.0, 0.0)  # and stays stopped
    assert core.twist(float("nan")) == Twist(0.0, 0.0)


def test_quit_keys_stop_for_good_and_disable_the_reading() -> None:
    for quit_key in ("\x03", "\x04"):
        core = KeyboardTeleop()
        core.key("i", 0.0)
        core.key(quit_key, 0.1)
        assert core.quit and core.twist(0.1) == Twist(0.0, 0.0)
        inp = core.teleop_input(0.1)
        assert not inp.enabled and inp.throttle == 0.0
        core.key("i", 0.2)  # nothing moves it after quit
        assert core.twist(0.2) == Twist(0.0, 0.0)


def test_teleop_input_and_car_command_are_normalised() -> None:
    core = KeyboardTeleop(speed=0.5, turn=1.0, max_speed=1.0, max_turn=2.0)
    core.key("u", 0.0)
    inp = core.teleop_input(0.1)
    assert (inp.throttle, inp.steering, inp.stamp, inp.source) == (0.5, 0.5, 0.1, "keyboard")
    assert inp.enabled and inp.is_finite()
    car = core.car_command(0.1)
    assert (car.throttle, car.steering) == (0.5, 0.5)


def test_drain_reads_every_waiting_key_and_a_closed_stdin_quits() -> None:
    core = KeyboardTeleop()
    keys = iter(["i", "q", None])
    assert core.drain(lambda _t: next(keys), 0.0) == 2
    assert core.twist(0.0).linear_x == pytest.approx(0.22)
    keys = iter(["i", EOF])
    core.drain(lambda _t: next(keys), 0.1)
    assert core.quit and core.twist(0.1) == Twist(0.0, 0.0)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="key_timeout_s"):
        KeyboardTeleop(key_timeout_s=0)
    with pytest.raises(ValueError, match="speed"):
        KeyboardTeleop(speed=2.0, max_speed=1.0)
    with pytest.raises(ValueError, match="max_turn"):
        KeyboardTeleop(max_turn=float("nan"))


def test_the_help_shows_the_layout() -> None:
    text = KeyboardTeleop(key_timeout_s=0.7).help_text()
    for row in ("u    i    o", "j    k    l", "m    ,    ."):
        assert row in text
    assert "0.7 s" in text and "Ctrl-C" in text
    assert set(MOVE_KEYS) == set("uiojlm,.")


# -- the terminal ----------------------------------------------------------------------------


def _lflag(fd: int) -> int:
    return termios.tcgetattr(fd)[3]


def test_raw_mode_reads_single_keys_and_is_restored_even_on_an_exception() -> None:
    master, slave = os.openpty()
    try:
        before = termios.tcgetattr(slave)
        assert before[3] & termios.ICANON
        with pytest.raises(RuntimeError), RawTerminal(slave) as term:
            assert not _lflag(slave) & (termios.ICANON | termios.ECHO | termios.ISIG)
            assert term.read_key(0.0) is None
            os.write(master, b"ik")
            assert term.read_key(1.0) == "i" and term.read_key(1.0) == "k"
            raise RuntimeError("boom")
        assert termios.tcgetattr(slave) == before
    finally:
        os.close(master)
        os.close(slave)


def test_a_closed_pty_reads_as_eof() -> None:
    master, slave = os.openpty()
    with RawTerminal(slave) as term:
        os.close(master)
        assert term.read_key(1.0) == EOF
    os.close(slave)


def test_not_a_terminal_is_a_clear_error() -> None:
    r, w = os.pipe()
    try:
        with pytest.raises(UserError, match="needs a terminal"), RawTerminal(r):
            pass
    finally:
        os.close(r)
        os.close(w)


def _spawn_on_pty(code: str) -> tuple[subprocess.Popen, int, int]:
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    return proc, master, slave


def _wait_raw(slave: int, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while _lflag(slave) & termios.ICANON:
        assert time.monotonic() < end, "the child never set raw mode"
        time.sleep(0.02)


def test_sigterm_restores_the_terminal() -> None:
    code = (
        "import time\nfrom edgedrive.teleop.terminal import RawTerminal, Terminated\n"
        "try:\n    with RawTerminal(0, sigterm=True):\n        time.sleep(30)\n"
        "except Terminated:\n    print('terminated')\n"
    )
    proc, master, slave = _spawn_on_pty(code)
    try:
        before = termios.tcgetattr(slave)
        _wait_raw(slave)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
        assert b"terminated" in out
        after = termios.tcgetattr(slave)
        assert after[3] & termios.ICANON and after[3] & termios.ECHO
        assert after[3] == before[3]
    finally:
        proc.kill()
        os.close(master)
        os.close(slave)


def test_the_cli_without_ros_shows_the_commands_and_quits_on_ctrl_c() -> None:
    code = "import sys\nfrom edgedrive.cli import main\nsys.exit(main(['teleop', 'keyboard']))"
    proc, master, slave = _spawn_on_pty(code)
    try:
        _wait_raw(slave)
        os.write(master, b"i")
        time.sleep(0.3)
        os.write(master, b"\x03")
        out, err = proc.communicate(timeout=10)
        text = out.decode()
        assert proc.returncode == 0, err.decode()
        assert "u    i    o" in text and "linear +0.20 m/s" in text
        assert "stopped (zero command)" in text
        assert _lflag(slave) & termios.ICANON
    finally:
        proc.kill()
        os.close(master)
        os.close(slave)


def test_the_cli_quits_when_stdin_closes() -> None:
    code = "import sys\nfrom edgedrive.cli import main\nsys.exit(main(['teleop', 'keyboard']))"
    proc, master, slave = _spawn_on_pty(code)
    try:
        _wait_raw(slave)
        os.close(master)
        master = -1
        proc.wait(timeout=10)
        assert proc.returncode == 0
    finally:
        proc.kill()
        if master >= 0:
            os.close(master)
        os.close(slave)
    assert select.select([], [], [], 0) == ([], [], [])


def test_stopped_is_every_state_without_motion() -> None:
    """What the node holds on its E-stop topic (and, silent, sends nothing for)."""
    core = KeyboardTeleop(key_timeout_s=0.5)
    assert core.stopped(0.0)  # no key yet
    core.key("i", 0.0)
    assert not core.stopped(0.1)
    core.key("q", 0.2)  # a speed key keeps the motion
    assert not core.stopped(0.3)
    core.key("k", 0.4)
    assert core.stopped(0.4)
    core.key("j", 0.5)
    core.key(" ", 0.6)  # any other key stops too
    assert core.stopped(0.6)
    core.key("l", 1.0)
    assert not core.stopped(1.5) and core.stopped(1.51)  # the key timeout
    core.key("u", 2.0)
    keys = iter(["i", ""])
    assert core.drain(lambda _timeout_s: next(keys), 2.1) == 1  # stdin closed: quit
    assert core.quit and core.stopped(2.1)


def test_on_stop_rule_refuses_an_unknown_choice_and_the_estop_topic_can_be_off() -> None:
    from edgedrive.control.teleop import silent_on_stop
    from edgedrive.ros.estop import optional_topic

    assert silent_on_stop("auto", "/teleop") and not silent_on_stop("auto", "/cmd_car")
    with pytest.raises(ValueError, match="on_stop must be one of auto, zero, silent"):
        silent_on_stop("quiet", "/teleop")
    assert optional_topic(" /estop/keyboard ") == "/estop/keyboard"
    assert optional_topic("none") == optional_topic("None") == optional_topic("") == ""
