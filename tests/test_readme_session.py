"""The README's "A typical session by hand", run as written, only shorter.

The ```sh blocks of that part of README.md are run in order, through a shell (so ``runs/bags/*``
and ``&&`` mean what they mean to a user), in a fresh folder, with the ``edgedrive`` of this
environment first on PATH. Only the amounts shrink: every ``--duration`` to a few seconds,
``--epochs`` to 2 and ``--laps`` to 1 (added where a command leaves it at its default), so a
command that stops the session (a dataset without val, a model that does not exist) fails here.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")

pytestmark = [pytest.mark.slow, pytest.mark.train]

# EDGEDRIVE_README names another file, to try an edit of the README before making it.
README = Path(
    os.environ.get("EDGEDRIVE_README") or Path(__file__).resolve().parents[1] / "README.md"
)
SECTION = "A typical session by hand"
# The shortened amounts: about 1 minute for the whole session on two cores.
SHORTER = {"--duration": "6", "--epochs": "2", "--laps": "1"}


def session_commands(text: str) -> list[str]:
    """The shell lines of the ```sh blocks from SECTION to the next heading or docs pointer."""
    start = text.index(SECTION)
    rest = text[start:]
    end = re.search(r"^(#+ |More in `docs/`)", rest, re.MULTILINE)
    part = rest[: end.start()] if end else rest
    blocks = re.findall(r"```sh\n(.*?)```", part, re.DOTALL)
    lines = []
    for block in blocks:
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()  # a trailing comment is for the reader
            if line:
                lines.append(line)
    return lines


def shorten(cmd: str) -> str:
    """The same command with smaller amounts (see SHORTER)."""
    for flag, value in SHORTER.items():
        cmd = re.sub(rf"{flag}(=|\s+)\S+", f"{flag} {value}", cmd)
    # eval's default is 10 laps: a command that relies on it gets one here.
    parts = cmd.split("&&")
    parts = [
        p.rstrip() + " --laps 1 "
        if re.search(r"\bedgedrive eval\b", p) and "--laps" not in p
        else p
        for p in parts
    ]
    return "&&".join(parts).strip()


def test_the_session_is_found_and_shortened() -> None:
    cmds = session_commands(README.read_text(encoding="utf-8"))
    assert any(c.startswith("edgedrive record") for c in cmds)
    assert any(c.startswith("edgedrive train line") for c in cmds)
    assert any(c.startswith("edgedrive eval") for c in cmds)
    assert (
        shorten("edgedrive record --duration 60 --out x") == "edgedrive record --duration 6 --out x"
    )
    assert shorten("edgedrive eval --model m --out e").endswith("--laps 1")


def test_the_readme_session_runs_through_to_a_trained_model(tmp_path: Path) -> None:
    cmds = [shorten(c) for c in session_commands(README.read_text(encoding="utf-8"))]
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.setdefault("OMP_NUM_THREADS", "1")
    for cmd in cmds:
        r = subprocess.run(
            ["bash", "-c", cmd],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, (
            f"`{cmd}` exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        )
    assert (tmp_path / "runs" / "line" / "model.pt").is_file()
    assert (tmp_path / "runs" / "eval" / "results.json").is_file()
