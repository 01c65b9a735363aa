"""`edgedrive train signs` and `edgedrive export signs` as a user runs them, on a tiny dataset."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

from edgedrive.cli import main  # noqa: E402

pytestmark = pytest.mark.train


@pytest.fixture(scope="module")
def signs_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from edgedrive.learn.signs.synth import SynthConfig, generate_sign_dataset

    out = tmp_path_factory.mktemp("signs")
    generate_sign_dataset(
        out, n_train=6, n_val=2, n_test=2, seed=5, cfg=SynthConfig(images_per_session=2)
    )
    return out


TINY = ["--epochs", "1", "--time-budget", "6", "--batch-size", "6", "--threads", "1"]


@pytest.mark.slow
def test_train_signs_then_resume_then_export_with_int8(signs_data, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "signs", "--data", str(signs_data), *TINY, "--out", str(run)]) == 0
    assert "wrote" in capsys.readouterr().out
    for name in ("detector.pt", "metrics.json", "config.yaml", "confusion_val.png"):
        assert (run / name).is_file(), name
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["n_train"] == 6 and metrics["n_val"] == 2 and metrics["epochs_completed"] == 1
    # The saved config repeats the run; flags on top of it win.
    again = ["train", "signs", "--data", str(signs_data), "--config", str(run / "config.yaml")]
    assert main([*again, "--seed", "3", "--out", str(run), "--resume"]) == 0
    resumed = json.loads((run / "metrics.json").read_text())
    assert resumed["resumed_from"]["checkpoint"] == str(run / "detector.pt")
    assert "seed: 3" in (run / "config.yaml").read_text()

    onnx_path = tmp_path / "model.onnx"
    rc = main(
        ["export", "signs", "--checkpoint", str(run / "detector.pt"), "--out", str(onnx_path),
         "--int8", "--data", str(signs_data)]
    )  # fmt: skip
    out = capsys.readouterr()
    assert onnx_path.is_file() and "self-check" in out.out and "fp32" in out.out
    int8 = tmp_path / "model.int8.onnx"
    # Accepted (under its name, with a report) or rejected loudly (exit 1, another name).
    assert (rc == 0 and int8.is_file()) or (rc == 1 and "REJECTED" in out.err and not int8.exists())
    assert list(tmp_path.glob("model.int8*.report.json"))

    from edgedrive.perception.detector import OnnxSignDetector

    r = OnnxSignDetector(onnx_path).selfcheck
    assert r is not None and r.passed


def test_train_signs_resume_without_a_checkpoint_is_a_clear_error(signs_data, tmp_path, capsys):
    rc = main(["train", "signs", "--data", str(signs_data), "--out", str(tmp_path), "--resume"])
    assert rc == 1 and "no detector.pt" in capsys.readouterr().err


def test_export_signs_int8_needs_data(tmp_path, capsys):
    ckpt = tmp_path / "detector.pt"
    ckpt.write_bytes(b"")
    rc = main(["export", "signs", "--checkpoint", str(ckpt), "--out", str(tmp_path / "m.onnx"),
               "--int8"])  # fmt: skip
    assert rc == 1 and "--data" in capsys.readouterr().err


def test_samples_of_another_size_are_fitted_to_the_model():
    from edgedrive.data.dataset.boxes import BoxSample, IgnoredBox, SignBox
    from edgedrive.learn.signs.samples import fitted_to_model

    s = BoxSample(
        "x", Path("x.jpg"), "train", "s", (SignBox(2, 60, 30, 120, 90),),
        (IgnoredBox(SignBox(1, 0, 0, 6, 6), "tiny"),),
    )  # fmt: skip
    assert fitted_to_model(s, 300, 150) is s
    big = fitted_to_model(s, 600, 300)
    assert big.boxes[0] == SignBox(2, 30.0, 15.0, 60.0, 45.0)
    assert big.ignored[0].box == SignBox(1, 0.0, 0.0, 3.0, 3.0)
