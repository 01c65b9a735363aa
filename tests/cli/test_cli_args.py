"""The command line refuses bad arguments before any work, with the flag and what it expects."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from edgedrive.cli import main


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["record", "--duration", "-5"], "argument --duration: must be a number > 0"),
        (["record", "--duration", "0"], "argument --duration: must be a number > 0"),
        (["record", "--duration", "nan"], "argument --duration: must be a number > 0"),
        (["record", "--jpeg-quality", "101"], "--jpeg-quality: must be an integer >= 0 and <= 100"),
        (["sim", "--laps", "0"], "argument --laps: must be an integer >= 1 (got 0)"),
        (["sim", "--laps", "-1"], "argument --laps: must be an integer >= 1 (got -1)"),
        (["sim", "--laps", "two"], "argument --laps: must be an integer >= 1 (got 'two')"),
        (["eval", "--model", "threshold", "--laps", "-3"], "--laps: must be an integer >= 1"),
        (["eval", "--model", "threshold", "--jobs", "0"], "--jobs: must be an integer >= 1"),
        (["demo", "--laps", "0"], "--laps: must be an integer >= 1"),
        (["train", "line", "--data", "d", "--epochs", "0"], "--epochs: must be an integer >= 1"),
        (["train", "line", "--data", "d", "--lr", "0"], "--lr: must be a number > 0"),
        (["dataset", "build", "b", "--every", "0"], "--every: must be an integer >= 1"),
        (["dataset", "build", "b", "--val-fraction", "1.5"], "must be a number >= 0 and <= 1"),
        (["dataset", "import", "xy", "s", "--val-fraction", "-0.1"], "must be a number >= 0"),
        (["sim", "--seed", "-1"], "argument --seed: must be an integer >= 0"),
    ],
)
def test_numbers_out_of_range_are_refused_at_parse_time(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        main([*args, "--out", str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err
    assert not out.exists()


def test_a_checkpoint_given_as_a_model_says_to_export_it(tmp_path, capsys):
    ckpt = tmp_path / "model.pt"
    with zipfile.ZipFile(ckpt, "w") as z:  # torch.save writes a zip archive
        z.writestr("archive/data.pkl", b"")
    out = tmp_path / "eval"
    assert main(["eval", "--model", f"threshold,{ckpt}", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "PyTorch checkpoint" in err
    assert f"export it first: `edgedrive export line --checkpoint {ckpt} --out" in err
    assert "INVALID_PROTOBUF" not in err and not out.exists()


def test_a_file_onnx_runtime_cannot_load_is_refused_before_driving(tmp_path, capsys):
    bad = tmp_path / "model.onnx"
    bad.write_bytes(b"not a protobuf at all")
    out = tmp_path / "eval"
    assert main(["eval", "--model", str(bad), "--out", str(out)]) == 1
    assert f"--model {bad}: not an ONNX model that ONNX Runtime can load" in capsys.readouterr().err
    assert not out.exists()
    assert main(["check", "model", str(tmp_path / "model.pt")]) == 1
    assert "no such ONNX file" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args",
    [
        ["dataset", "validate", "nope"],
        ["dataset", "preview", "nope", "--out", "p.png"],
        ["dataset", "info", "nope"],
    ],
)
def test_dataset_errors_go_to_stderr(tmp_path, capsys, args):
    args = [str(tmp_path / a) if a in ("nope", "p.png") else a for a in args]
    assert main(args) == 1
    cap = capsys.readouterr()
    assert cap.out == ""
    assert f"edgedrive {args[0]} {args[1]}: error: " in cap.err and "nope" in cap.err


def test_the_python_api_refuses_the_same_numbers(tmp_path: Path) -> None:
    from edgedrive.eval.line_eval import evaluate
    from edgedrive.pipelines.sim_drive import run_sim_demo
    from edgedrive.sim.record import RecordConfig, record_sim

    with pytest.raises(ValueError, match="duration must be > 0"):
        record_sim(tmp_path / "b", RecordConfig(duration_s=0))
    with pytest.raises(ValueError, match="laps must be >= 1"):
        run_sim_demo(tmp_path / "s", laps=0)
    with pytest.raises(ValueError, match="laps must be >= 1"):
        evaluate(["oval"], ["threshold"], ["nominal"], ["pd"], tmp_path / "e", laps=-3)
    assert not any(tmp_path.iterdir())
