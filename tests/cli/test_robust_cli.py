"""Inputs that used to crash the command line with a traceback: each is a clear error with an
exit code (issue 13, part 5): files that are not checkpoints, a preview name without .png, a
reader that closes the pipe."""

from __future__ import annotations

import pickle
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edgedrive.cli import main


class _Payload:
    """Unpickling this would create a file: proof that loading never runs a file's code."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self):
        return (Path.touch, (self.target,))


def _checkpoints(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Hostile .pt files, each with a phrase its error must contain."""
    torch = pytest.importorskip("torch")
    from edgedrive.learn.models import (
        CHECKPOINT_FORMAT,
        LABEL_CONVENTION,
        build_model,
        save_checkpoint,
    )

    head = {"format": CHECKPOINT_FORMAT, "label": LABEL_CONVENTION}
    spec = {"width": 160, "height": 64, "mean": [0.0] * 3, "std": [1.0] * 3}
    files: dict[str, tuple[Path, str]] = {}

    def put(name: str, obj: object, expect: str) -> None:
        p = tmp_path / f"{name}.pt"
        if isinstance(obj, bytes):
            p.write_bytes(obj)
        else:
            torch.save(obj, p)
        files[name] = (p, expect)

    put("empty", b"", "the file is empty or cut short")
    put("text", b"not a checkpoint at all", "safe loader refuses it")
    put("code", pickle.dumps(_Payload(tmp_path / "pwned"), protocol=2), "Unsupported global")
    put("no_model", dict(head), "checkpoint has no 'model' entry")
    put("input_int", {**head, "model": "fast", "input": 3, "state_dict": {}}, "'input' is of type")
    put(
        "input_bad",
        {**head, "model": "fast", "input": {**spec, "width": -5}, "state_dict": {}},
        "'input' is not an input spec",
    )
    put(
        "arch_str",
        {**head, "model": "fast", "input": spec, "arch": "flat", "state_dict": {}},
        "'arch' is of type str",
    )
    put(
        "arch_key",
        {**head, "model": "fast", "input": spec, "arch": {"bogus": 1}, "state_dict": {}},
        "cannot be built",
    )
    put("model_name", {**head, "model": "nosuch", "input": spec, "state_dict": {}}, "'nosuch'")
    put(
        "weights",
        {**head, "model": "fast", "input": spec, "state_dict": {"x": torch.zeros(1)}},
        "weights do not fit a fast model at 160x64",
    )
    model, sp = build_model("fast")
    good = save_checkpoint(tmp_path / "good.pt", model, "fast", sp)
    put("truncated", good.read_bytes()[: good.stat().st_size // 2], "cut short")
    return files


def test_files_that_are_not_checkpoints_are_clear_errors(tmp_path):
    from edgedrive.learn.models import load_checkpoint

    for name, (path, expect) in _checkpoints(tmp_path).items():
        with pytest.raises(ValueError) as e:
            load_checkpoint(path)
        msg = str(e.value)
        assert str(path) in msg and expect in msg, (name, msg)
        assert "weights_only" not in msg, (name, msg)  # never advise running the file's code
    assert not (tmp_path / "pwned").exists()


def test_export_line_of_a_foreign_pt_exits_1_and_leaves_nothing(tmp_path, capsys):
    files = _checkpoints(tmp_path)
    out = tmp_path / "out" / "m.onnx"
    for name in ("code", "no_model", "weights"):
        path, expect = files[name]
        assert main(["export", "line", "--checkpoint", str(path), "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert err.startswith("edgedrive export line: error: ") and expect in err, (name, err)
        assert not (tmp_path / "out").exists()


def test_preview_out_without_png_is_refused_naming_the_flag(tmp_path, capsys):
    out = tmp_path / "sheet"
    assert main(["dataset", "preview", str(tmp_path), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"--out {out}: the contact sheet is a PNG; give a file name ending .png" in err
    assert not out.exists()


def test_a_reader_closing_the_pipe_is_not_a_traceback_and_keeps_the_work(tmp_path):
    """`edgedrive ... | head`: the verb finishes, exits as it would have, says nothing more."""
    worlds = Path(sys.executable).with_name("edgedrive")
    t0 = time.perf_counter()
    # `worlds` prints many lines: the reader is gone before the first one.
    proc = subprocess.Popen(
        [str(worlds), "worlds"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 0, err
    assert "Traceback" not in err and "BrokenPipeError" not in err
    assert time.perf_counter() - t0 < 60
