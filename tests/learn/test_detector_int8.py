"""The sign detector's INT8 export runs in ONNX Runtime on frames with and without boxes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from edgedrive.learn.signs.synth import SynthConfig, generate_sign_dataset  # noqa: E402
from edgedrive.signs import SIGN_CLASSES  # noqa: E402


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny dataset, and a randomly initialised fcos_cls exported twice: with the model's
    box floor (no box on a blank frame) and with floor 0 (boxes on every frame)."""
    from edgedrive.learn.signs.model import (
        build_detector,
        checkpoint_meta,
        save_detector_checkpoint,
    )
    from edgedrive.learn.signs.onnx_export import export_detector_onnx

    out = tmp_path_factory.mktemp("det_int8")
    data = out / "data"
    generate_sign_dataset(
        data, n_train=4, n_val=2, n_test=0, seed=5, cfg=SynthConfig(images_per_session=2)
    )
    torch.manual_seed(0)
    model = build_detector("fcos_cls").eval()
    ckpt = save_detector_checkpoint(
        out / "detector.pt", model, checkpoint_meta(model, "fcos_cls", SIGN_CLASSES, seed=0)
    )
    return {
        "data": data,
        "floor": export_detector_onnx(ckpt, out / "floor.onnx"),
        "all": export_detector_onnx(ckpt, out / "all.onnx", score_thresh=0.0, max_detections=4),
    }


def _boxes(path: Path, x: np.ndarray) -> np.ndarray:
    from edgedrive.learn.export import ort_session

    return ort_session(path).run(None, {"input": x})[0]


@pytest.mark.parametrize("variant", ["floor", "all"])
def test_int8_detector_runs_with_and_without_boxes(exported, tmp_path, variant):
    from edgedrive.learn.signs.quantize import quantize_detector

    fp32 = exported[variant]
    report = quantize_detector(
        fp32, tmp_path / "m.int8.onnx", exported["data"], n_calibration=4, raise_on_fail=False
    )
    assert not [n for n in report.notes if "does not run" in n], report.notes
    blank = np.zeros((1, 3, 150, 300), np.float32)
    frame = np.random.default_rng(1).random((1, 3, 150, 300), dtype=np.float32)
    for x in (blank, frame):
        want, got = _boxes(fp32, x), _boxes(Path(report.path), x)
        assert got.ndim == 2 and got.shape[1] == 4
        if variant == "floor":
            assert len(want) == len(got) == 0  # the case that used to fail
        else:
            assert len(want) > 0 and len(got) > 0
