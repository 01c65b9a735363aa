"""The CLI tells the user's errors from bugs: a :class:`UserError` (or a path's OS error)
prints one line and exits 1 (2 for a config); anything else says "a bug" and shows its
traceback. Either way a failed run leaves no partial output."""

from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import edgedrive.cli.signs as cli_signs
from edgedrive.cli import main
from edgedrive.config import ConfigError
from edgedrive.data.bag_messages import BagError
from edgedrive.data.dataset import DatasetError, ImageFileError, LabelError
from edgedrive.data.exporters import EmptyExportError
from edgedrive.data.importers import EmptyImportError, ImportSkipError, UnsafePickleError
from edgedrive.errors import UserError
from edgedrive.outputs import OutputDirError
from edgedrive.perception.selfcheck import SelfCheckError
from edgedrive.perception.yolo_onnx import ModelFormatError
from edgedrive.ros.context import RosUnavailableError

BUG_LINE = (
    "edgedrive eval signs: unexpected error (a bug): please report it with the traceback below"
)


def _eval_signs(out: Path, *extra: str) -> list[str]:
    return ["eval", "signs", "--model", "missing.onnx", "--out", str(out), *extra]


def test_input_error_classes_are_user_errors() -> None:
    for cls in (
        ConfigError,
        DatasetError,
        LabelError,
        ImageFileError,
        EmptyImportError,
        EmptyExportError,
        ImportSkipError,
        UnsafePickleError,
        ModelFormatError,
    ):
        assert issubclass(cls, UserError), cls
    # The bases that callers catch them by stay.
    assert issubclass(BagError, RuntimeError) and issubclass(BagError, UserError)
    assert issubclass(SelfCheckError, RuntimeError) and issubclass(SelfCheckError, UserError)
    assert issubclass(RosUnavailableError, RuntimeError)
    assert issubclass(OutputDirError, FileExistsError) and issubclass(OutputDirError, UserError)


def test_user_error_is_one_line_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    assert main(_eval_signs(out)) == 1  # neither --data nor --world
    err = capsys.readouterr().err
    assert err == (
        "edgedrive eval signs: error: give --data DATASET (offline) or --world WORLD (closed loop), "
        "not both\n"
    )
    assert not out.exists()


@pytest.mark.parametrize(
    ("exc", "code"),
    [
        (UserError("--foo 3: expected 1 or 2"), 1),
        (ConfigError("cfg.yaml: foo: expected a number"), 2),
        (PermissionError(13, "Permission denied", "/root/x"), 1),
        (IsADirectoryError(21, "Is a directory", "some/dir"), 1),
        (NotADirectoryError(20, "Not a directory", "a/file"), 1),
    ],
)
def test_user_errors_print_the_message(
    exc: Exception, code: int, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch
) -> None:
    def fails(a: argparse.Namespace) -> int:
        raise exc

    monkeypatch.setattr(cli_signs, "_cmd_eval_signs", fails)
    assert main(_eval_signs(tmp_path / "out")) == code
    err = capsys.readouterr().err
    assert err == f"edgedrive eval signs: error: {exc}\n"


@pytest.mark.parametrize("exc", [ValueError("an internal contract"), KeyError("missing")])
def test_a_bug_propagates_and_says_so(
    exc: Exception, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch
) -> None:
    out = tmp_path / "out"

    def buggy(a: argparse.Namespace) -> int:
        out.mkdir()
        (out / "half.json").write_text("{")
        raise exc

    monkeypatch.setattr(cli_signs, "_cmd_eval_signs", buggy)
    with pytest.raises(type(exc)) as info:
        main(_eval_signs(out, "--world", "oval"))
    assert info.value is exc
    assert capsys.readouterr().err == BUG_LINE + "\n"
    assert not out.exists()  # removed_on_failure still cleans up


_SCRIPT = textwrap.dedent(
    """
    import sys
    import edgedrive.cli.signs as s
    from edgedrive.cli import main

    def buggy(a):
        return {}["no such key"]

    def leaky(a):
        raise RuntimeError("while reading s3://AKIAKEY:TOPSECRET@bkt/x?token=T0KEN")

    if sys.argv[1] == "bug":
        s._cmd_eval_signs = buggy
    if sys.argv[1] == "leak":
        s._cmd_eval_signs = leaky
    sys.exit(main(sys.argv[2:]))
    """
)


def _run(mode: str, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _SCRIPT, mode, *_eval_signs(out, *extra)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_command_user_error_has_no_traceback(tmp_path: Path) -> None:
    r = _run("user", tmp_path / "out")
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        "edgedrive eval signs: error: give --data DATASET (offline) or --world WORLD (closed loop), "
        "not both"
    ]


def test_command_bug_shows_the_traceback(tmp_path: Path) -> None:
    r = _run("bug", tmp_path / "out", "--world", "oval")
    assert r.returncode == 1
    lines = r.stderr.splitlines()
    assert BUG_LINE in lines
    assert "Traceback (most recent call last):" in lines
    assert lines.index(BUG_LINE) < lines.index("Traceback (most recent call last):")
    assert lines[-1] == "KeyError: 'no such key'"


def test_a_bugs_traceback_masks_credentials_in_urls(tmp_path: Path) -> None:
    r = _run("leak", tmp_path / "out", "--world", "oval")
    assert r.returncode == 1 and BUG_LINE in r.stderr.splitlines()
    assert "Traceback (most recent call last):" in r.stderr
    assert "TOPSECRET" not in r.stderr and "T0KEN" not in r.stderr and "AKIAKEY" not in r.stderr
    assert "s3://****@bkt/x?token=****" in r.stderr
