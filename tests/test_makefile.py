"""The Makefile picks the first Python 3.11-3.13 on PATH, says which, and says what to do when
there is none. Fake interpreters on a PATH of their own stand in for the real ones."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAKE = shutil.which("make")

pytestmark = pytest.mark.skipif(MAKE is None, reason="make is not installed")


def fake_python(bin_dir: Path, name: str, version: str) -> None:
    """An executable ``name`` that reports ``version`` and passes the Makefile's check if the
    version is 3.11-3.13 (the check runs ``-c 'import sys; sys.exit(...)'``)."""
    major, minor = (int(x) for x in version.split(".")[:2])
    ok = 0 if (3, 11) <= (major, minor) < (3, 14) else 1
    p = bin_dir / name
    p.write_text(
        f'#!/bin/sh\nif [ "$1" = "--version" ]; then echo "Python {version}"; exit 0; fi\nexit {ok}\n'
    )
    p.chmod(0o755)


def python_info(tmp_path: Path, pythons: dict[str, str]) -> subprocess.CompletedProcess:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, version in pythons.items():
        fake_python(bin_dir, name, version)
    (bin_dir / "head").symlink_to(shutil.which("head"))
    return subprocess.run(
        [MAKE, "-s", "-C", str(REPO), "python-info"],
        env={"PATH": str(bin_dir)},
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_the_first_suitable_python_is_picked_and_named(tmp_path: Path) -> None:
    # No python3.11; python3 is too old: python3.12 is the first that fits.
    r = python_info(
        tmp_path, {"python3": "3.10.12", "python3.12": "3.12.3", "python3.13": "3.13.1"}
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("python3.12: Python 3.12.3 at ")


def test_python3_is_used_when_it_is_new_enough(tmp_path: Path) -> None:
    r = python_info(tmp_path, {"python3": "3.12.3"})
    assert r.returncode == 0 and r.stdout.startswith("python3: Python 3.12.3"), r.stderr


def test_no_suitable_python_is_a_clear_error(tmp_path: Path) -> None:
    r = python_info(tmp_path, {"python3": "3.10.12", "python3.14": "3.14.0"})
    assert r.returncode != 0
    assert "no Python 3.11, 3.12 or 3.13 on PATH" in r.stderr
    assert "make PYTHON=" in r.stderr and "not found" not in r.stderr
