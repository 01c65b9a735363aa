"""Hand-made or damaged model metadata: one clear line from every loader, never a traceback
or a huge allocation (issue 28, section 3)."""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")

from edgedrive.cli import main  # noqa: E402
from edgedrive.errors import UserError  # noqa: E402
from edgedrive.perception import selfcheck  # noqa: E402
from line_models import constant_model  # noqa: E402


def _npz(**arrays: np.ndarray) -> str:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _doc(**over) -> dict:
    x = np.zeros((2, 1, 224, 224), np.float32)
    doc = {
        "version": selfcheck.FORMAT_VERSION,
        "channels": 1,
        "tolerance_px": 1.0,
        "exported_cpu": "x",
        "kind": "line",
        "npz": _npz(plane0=x[:, 0], outputs=np.zeros((2, 2), np.float32)),
    }
    doc.update(over)
    return doc


HOSTILE = {
    "a list": json.dumps([1, 2, 3]),
    "a number": "3",
    "not json": "{",
    "NaN tolerance": json.dumps(_doc(tolerance_px=float("nan"))),
    "a string tolerance": json.dumps(_doc(tolerance_px="wide")),
    "0-d outputs": json.dumps(_doc(npz=_npz(plane0=np.zeros((2, 224, 224)), outputs=np.zeros(())))),
    "0-d inputs": json.dumps(_doc(npz=_npz(plane0=np.zeros(()), outputs=np.zeros((2, 2))))),
    "inputs of the wrong size": json.dumps(
        _doc(npz=_npz(plane0=np.zeros((2, 8, 8), np.float32), outputs=np.zeros((2, 2))))
    ),
    "channels a list": json.dumps(_doc(channels=[1])),
    "channels huge": json.dumps(_doc(channels=10**9)),
    "npz not base64": json.dumps(_doc(npz="%%%")),
    "npz a pickle": json.dumps(_doc(npz=base64.b64encode(b"\x80\x04K\x01.").decode("ascii"))),
    "kind unknown": json.dumps(_doc(kind="laser")),
    "columns a number": json.dumps(_doc(kind="pilot", columns=3)),
}


@pytest.mark.parametrize("case", list(HOSTILE), ids=list(HOSTILE))
def test_check_model_on_damaged_selfcheck_metadata_is_one_line(case, tmp_path, capsys):
    model = constant_model(tmp_path, [0.0, 0.0], metadata={selfcheck.METADATA_KEY: HOSTILE[case]})
    assert main(["check", "model", str(model)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "a bug" not in err, err
    assert err.count("\n") == 1 and str(model) in err, err


@pytest.mark.parametrize("case", list(HOSTILE), ids=list(HOSTILE))
def test_the_line_detector_refuses_damaged_selfcheck_metadata(case, tmp_path):
    from edgedrive.perception.line import OnnxLineDetector

    model = constant_model(tmp_path, [0.0, 0.0], metadata={selfcheck.METADATA_KEY: HOSTILE[case]})
    with pytest.raises(UserError, match=str(Path(model).name)):
        OnnxLineDetector(model, selfcheck="raise")


def _pilot_with_meta(tmp_path: Path, **over: str) -> Path:
    from pilot_models import line_pilot

    path = line_pilot(tmp_path / "pilot.onnx")
    proto = onnx.load(str(path))
    props = {p.key: p.value for p in proto.metadata_props}
    props.update({f"edgedrive.pilot.{k}": v for k, v in over.items()})
    onnx.helper.set_model_props(proto, props)
    onnx.save(proto, str(path))
    return path


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"input_width": "100000", "input_height": "100000"}, r"input size must be 1\.\.2048"),
        ({"camera_width": "400000"}, r"camera size must be 1\.\.8192"),
        ({"input_height": "60"}, r"the graph's input is \[1, 3, 40, 80\], its metadata says"),
        ({"std": "nan 1 1"}, "std > 0"),
        ({"mean": "0 0"}, "mean/std need 3 values"),
        ({"input_width": "eighty"}, "bad pilot metadata value"),
    ],
)
def test_a_pilot_with_hostile_metadata_is_refused_before_any_allocation(tmp_path, over, match):
    from edgedrive.perception.pilot import PilotDriver

    with pytest.raises(UserError, match=match):
        PilotDriver(_pilot_with_meta(tmp_path, **over), selfcheck="off")
