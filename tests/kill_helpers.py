"""Killing a child process mid-write, for the recovery tests."""

from __future__ import annotations

import signal
import subprocess
import sys


def kill_after(code: str, arg: str, count: int, env: dict[str, str] | None = None) -> int:
    """Run ``python -c code arg``, read the counts it prints until one reaches ``count``, then
    SIGKILL it; returns the last count read. The child must print a running count per line."""
    proc = subprocess.Popen(
        [sys.executable, "-c", code, arg],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert proc.stdout is not None
        written = 0
        while written < count:
            line = proc.stdout.readline()
            assert line, f"the child exited early: {proc.stderr.read() if proc.stderr else ''}"
            written = int(line)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return written
