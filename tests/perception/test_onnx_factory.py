"""One ONNX Runtime session factory: the model's kind, the provider choice, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("onnx")

import onnxruntime as ort  # noqa: E402

from edgedrive.cli import main  # noqa: E402
from edgedrive.errors import UserError  # noqa: E402
from edgedrive.perception import onnx as factory  # noqa: E402
from edgedrive.perception.line import OnnxLineDetector  # noqa: E402
from edgedrive.perception.pilot import PilotDriver, load_if_pilot  # noqa: E402
from line_models import constant_model  # noqa: E402
from pilot_models import line_pilot  # noqa: E402


@pytest.mark.parametrize(
    ("meta", "kind"),
    [
        ({"edgedrive.pilot.version": "1"}, "pilot"),
        ({"classes": "[]", "image_size": "[300, 150]", "label_offset": "1"}, "signs"),
        ({"names": "{0: 'stop'}"}, "signs"),
        ({"edgedrive.input_spec": "fast"}, "line"),
        ({"classes": "[]"}, None),  # a partial detector record says nothing
        ({}, None),
    ],
)
def test_the_kind_comes_from_the_exporters_metadata(meta, kind):
    assert factory.model_kind(meta) == kind


def test_a_pilot_is_refused_where_a_line_model_is_expected_naming_its_verbs(tmp_path):
    pilot = line_pilot(tmp_path / "pilot.onnx")
    with pytest.raises(UserError, match=r"pilot\.onnx: this is a pilot model .*eval pilot"):
        OnnxLineDetector(pilot, selfcheck="off")
    assert load_if_pilot(pilot) is not None


def test_a_line_model_is_refused_by_the_pilot_and_the_sign_detector(tmp_path):
    line = constant_model(tmp_path, [0.0, 0.0], metadata={"edgedrive.input_spec": "seed"})
    with pytest.raises(UserError, match=r"this is a line model .*node line_follower"):
        PilotDriver(line, selfcheck="off")
    with pytest.raises(UserError, match=r"this is a line model"):
        factory.open_session(line, expect="signs")
    assert load_if_pilot(line) is None


def test_a_model_without_kind_metadata_still_loads_as_a_line_model(tmp_path):
    det = OnnxLineDetector(constant_model(tmp_path, [0.1, 0.2]), selfcheck="off")
    assert det.session.get_providers() == ["CPUExecutionProvider"]


def test_eval_line_refuses_a_pilot_before_driving(tmp_path, capsys):
    pilot = line_pilot(tmp_path / "pilot.onnx")
    out = tmp_path / "eval"
    assert main(["eval", "--model", str(pilot), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"--model {pilot}: this is a pilot model" in err and "Traceback" not in err
    assert not out.exists()


def test_bad_files_are_one_line_naming_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"--model .*nope\.onnx: ONNX model not found"):
        factory.open_session(tmp_path / "nope.onnx", flag="--model")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not a protobuf")
    with pytest.raises(UserError, match=r"junk\.onnx: not an ONNX model that ONNX Runtime"):
        factory.open_session(junk)
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"PK\x03\x04 zip")
    with pytest.raises(UserError, match=r"PyTorch checkpoint.*export it first: `do it`"):
        factory.check_model_file(ckpt, export="`do it`")
    with pytest.raises(UserError, match="threads: expected >= 1"):
        factory.open_session(junk, threads=0)


def test_providers_by_short_name_with_the_cpu_as_fallback(monkeypatch):
    have = ["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"]
    monkeypatch.setattr(ort, "get_available_providers", lambda: have)
    assert factory.resolve_providers(None) == ["CPUExecutionProvider"]
    assert factory.resolve_providers("tensorrt,cuda") == have
    assert factory.resolve_providers(["CUDAExecutionProvider"]) == have[1:]
    assert factory.resolve_providers(["cpu"]) == ["CPUExecutionProvider"]


def test_a_missing_provider_names_the_package_that_brings_it(monkeypatch):
    monkeypatch.setattr(ort, "get_available_providers", lambda: ["CPUExecutionProvider"])
    with pytest.raises(UserError, match=r"provider cuda: not in this onnxruntime \(it has: cpu\); "
                       r"install onnxruntime-gpu"):  # fmt: skip
        factory.resolve_providers("cuda")
    with pytest.raises(UserError, match="install onnxruntime-openvino"):
        factory.resolve_providers(["OpenVINOExecutionProvider"])
    with pytest.raises(UserError, match=r"provider 'tpu': expected one of cpu, cuda"):
        factory.resolve_providers("tpu")


def test_the_line_detector_passes_the_provider_choice_through(tmp_path, monkeypatch):
    monkeypatch.setattr(ort, "get_available_providers", lambda: ["CPUExecutionProvider"])
    with pytest.raises(UserError, match="install onnxruntime-gpu"):
        OnnxLineDetector(constant_model(tmp_path, [0.1, 0.2]), providers=["cuda"])


def test_every_loader_goes_through_the_factory():
    """No module but the factory builds its own InferenceSession."""
    src = Path(__file__).resolve().parents[2] / "src" / "edgedrive"
    offenders = [
        str(p.relative_to(src))
        for p in src.rglob("*.py")
        if p.name != "onnx.py" and "InferenceSession(" in p.read_text(encoding="utf-8")
    ]
    assert offenders == [], offenders
