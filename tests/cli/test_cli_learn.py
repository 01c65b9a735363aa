"""`edgedrive train line` and `edgedrive export line` as a user runs them."""

import pytest

pytest.importorskip("torch")

from edgedrive.cli import main  # noqa: E402


def test_train_then_export_with_int8(tmp_path, capsys):
    from edgedrive.learn.line.train import write_synthetic_line_dataset

    data = tmp_path / "ds"
    write_synthetic_line_dataset(data, 60, seed=0, val_fraction=0.3)
    run = tmp_path / "run"
    assert main(["train", "line", "--data", str(data), "--epochs", "1", "--out", str(run)]) == 0
    assert "val error" in capsys.readouterr().out
    onnx_path = tmp_path / "model.onnx"
    rc = main(
        [
            "export",
            "line",
            "--checkpoint",
            str(run / "model.pt"),
            "--out",
            str(onnx_path),
            "--int8",
            "--data",
            str(data),
            "--x3",
        ]
    )
    out = capsys.readouterr()
    assert onnx_path.is_file()
    # The INT8 model is either accepted (written under its name) or rejected loudly (exit 1).
    int8 = tmp_path / "model.int8.onnx"
    assert (rc == 0 and int8.is_file()) or (rc == 1 and "REJECTED" in out.err and not int8.exists())
    assert (tmp_path / "x3").is_dir()
    assert "fp32" in out.out


def test_export_int8_without_data_is_a_clear_error(tmp_path, capsys):
    from edgedrive.learn.line.train import write_synthetic_line_dataset

    data = tmp_path / "ds"
    write_synthetic_line_dataset(data, 30, seed=0, val_fraction=0.3)
    main(["train", "line", "--data", str(data), "--epochs", "1", "--out", str(tmp_path / "r")])
    rc = main(
        [
            "export",
            "line",
            "--checkpoint",
            str(tmp_path / "r" / "model.pt"),
            "--out",
            str(tmp_path / "m.onnx"),
            "--int8",
        ]
    )
    assert rc == 1
    assert "--data" in capsys.readouterr().err
