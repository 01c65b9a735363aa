"""Progress bars: a bar on a terminal, a few plain lines in a log."""

import io
import re
import time
from pathlib import Path

from edgedrive.progress import progress_bar


class FakeTty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_timed_lines_without_carriage_returns():
    log = io.StringIO()
    interval, n = 0.05, 120
    t0 = time.perf_counter()
    for _ in progress_bar(range(n), desc="work", file=log, interval_s=interval):
        time.sleep(0.005)
    elapsed = time.perf_counter() - t0
    text = log.getvalue()
    assert "\r" not in text and text.endswith("\n")
    lines = text.splitlines()
    # The start, at most one per interval, and the end; each a whole line of counts.
    assert 4 <= len(lines) <= elapsed / interval + 2
    assert all(line.startswith("work: ") for line in lines)
    assert "0/120" in lines[0] and "120/120" in lines[-1]
    assert "\u2588" not in text  # no drawn bar


def test_a_fast_long_loop_writes_two_lines_and_postfix_does_not_add_any():
    log = io.StringIO()
    bar = progress_bar(total=100_000, desc="frames", unit="frame", file=log)
    for i in range(100_000):
        bar.update(1)
        if i % 10 == 0:
            bar.set_postfix(loss=f"{i}")  # tqdm would redraw on every call
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 2
    assert "100000/100000" in lines[1] and "loss=99990" in lines[1]


def test_a_short_transient_bar_writes_nothing_to_a_log():
    log = io.StringIO()
    for _ in progress_bar(range(1000), desc="decode", leave=False, file=log):
        pass
    assert log.getvalue() == ""


def test_the_default_stream_is_stderr_at_call_time(capsys):
    for _ in progress_bar(range(10), desc="default"):
        pass
    err = capsys.readouterr().err  # pytest's captured stderr is not a terminal
    assert "\r" not in err and len(err.splitlines()) == 2


def test_a_terminal_keeps_the_bar():
    tty = FakeTty()
    bar = progress_bar(total=50, desc="work", file=tty)
    for _ in range(50):
        bar.update(1)
        bar.set_postfix(loss="0.1")  # redraws at once on a terminal
    bar.close()
    text = tty.getvalue()
    assert text.count("\r") > 10  # redrawn in place
    assert "|" in text and "50/50" in text


def test_every_tqdm_bar_of_the_project_is_made_by_progress_bar():
    src = Path(__file__).resolve().parents[1] / "src" / "edgedrive"
    users = [
        p.relative_to(src).as_posix()
        for p in src.rglob("*.py")
        if re.search(r"^\s*(from tqdm|import tqdm)", p.read_text(), re.MULTILINE)
    ]
    assert users == ["progress.py"]
