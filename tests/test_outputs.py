"""A failed or stopped run: sim, eval and export leave no half-written output; record closes
its bag on SIGTERM as on Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edgedrive.cli import main
from edgedrive.data.bag import bag_info
from edgedrive.outputs import removed_on_failure


def test_removed_on_failure_removes_only_what_the_run_made(tmp_path: Path) -> None:
    keep = tmp_path / "old"
    keep.mkdir()
    (keep / "results.json").write_text("{}")
    new = tmp_path / "a" / "b" / "out"
    with pytest.raises(RuntimeError), removed_on_failure(keep, new):
        (keep / "camera.gif").write_text("")
        new.mkdir(parents=True)
        raise RuntimeError("the run failed")
    assert sorted(p.name for p in keep.iterdir()) == ["results.json"]
    assert not (tmp_path / "a").exists()  # the parents made for it went too
    with removed_on_failure(new):  # success keeps everything
        new.mkdir(parents=True)
    assert new.is_dir()


def test_a_failed_sim_leaves_no_folder(tmp_path: Path, monkeypatch) -> None:
    import edgedrive.pipelines.sim_drive as demo

    def broken(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(demo, "write_gif", broken)
    out = tmp_path / "runs" / "sim"
    with pytest.raises(RuntimeError, match="disk full"):
        main(["sim", "--laps", "1", "--out", str(out)])
    assert not (tmp_path / "runs").exists()


def test_a_failed_eval_leaves_no_folder(tmp_path: Path, monkeypatch) -> None:
    import edgedrive.eval.line_eval as line_eval

    def broken(**kw):
        raise RuntimeError("the detector crashed")

    monkeypatch.setattr(line_eval, "run_line_eval", broken)
    out = tmp_path / "eval"
    args = ["eval", "--world", "oval", "--model", "threshold", "--laps", "1", "--jobs", "1"]
    with pytest.raises(RuntimeError, match="detector crashed"):
        main([*args, "--out", str(out)])
    assert not out.exists()


def test_a_failed_export_leaves_no_files(tmp_path: Path, capsys) -> None:
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"not a checkpoint")
    pytest.importorskip("torch")
    out = tmp_path / "deploy" / "model.onnx"
    assert main(["export", "line", "--checkpoint", str(ckpt), "--out", str(out)]) == 1
    assert "not a checkpoint of `edgedrive train line`" in capsys.readouterr().err
    assert not (tmp_path / "deploy").exists()


def _record_then(sig: int, tmp_path: Path) -> tuple[int, Path, str]:
    """Start `edgedrive record` for an hour of simulated time, send ``sig`` once it writes."""
    bag = tmp_path / "bag"
    log = tmp_path / "stderr.txt"
    edgedrive = Path(sys.executable).parent / "edgedrive"
    with log.open("w") as err:
        proc = subprocess.Popen(
            [str(edgedrive), "record", "--duration", "3600", "--out", str(bag)],
            stdout=subprocess.DEVNULL,
            stderr=err,
        )
        try:
            deadline = time.monotonic() + 60
            mcap = bag / "bag_0.mcap"
            while time.monotonic() < deadline and (
                not mcap.exists() or mcap.stat().st_size < 50_000
            ):
                time.sleep(0.2)
            assert mcap.exists(), "the recording did not start"
            proc.send_signal(sig)
            rc = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    return rc, bag, log.read_text()


@pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
@pytest.mark.parametrize(
    ("sig", "rc", "name"), [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "Ctrl-C")]
)
def test_record_closes_the_bag_on_sigterm_as_on_ctrl_c(tmp_path: Path, sig, rc, name) -> None:
    code, bag, err = _record_then(sig, tmp_path)
    assert code == rc, err
    assert (bag / "metadata.yaml").is_file()
    info = bag_info(bag)  # a complete, readable bag
    assert info["topics"]["/sim/ground_truth"]["count"] > 0
    assert f"stopped by {name}" in err


def test_an_export_that_fails_midway_leaves_no_files(tmp_path: Path, monkeypatch) -> None:
    pytest.importorskip("torch")
    import edgedrive.learn.export as export

    def half_written(checkpoint, out_path, opset=11):
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        Path(out_path).write_bytes(b"half")
        raise RuntimeError("exporter crashed")

    monkeypatch.setattr(export, "export_onnx", half_written)
    keep = tmp_path / "run"
    keep.mkdir()
    (keep / "model.pt").write_bytes(b"")
    with pytest.raises(RuntimeError, match="exporter crashed"):
        main(
            [
                "export",
                "line",
                "--checkpoint",
                str(keep / "model.pt"),
                "--out",
                str(keep / "m.onnx"),
            ]
        )
    assert sorted(p.name for p in keep.iterdir()) == ["model.pt"]
