"""The deployment self-check: reference frames stored by the exporter, rerun by the runtime."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime.quantization")

from edgedrive.learn import quantize  # noqa: E402
from edgedrive.perception import selfcheck  # noqa: E402
from edgedrive.perception.line import OnnxLineDetector  # noqa: E402
from onnx_models import residual_model  # noqa: E402

ALL = slice(None)


@pytest.fixture(scope="module")
def int8_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("selfcheck")
    x = np.random.default_rng(3).standard_normal((24, 3, 32, 64)).astype(np.float32)
    rep = quantize.quantize_int8(
        residual_model(d / "m.onnx"), d / "m.int8.onnx", x[:12], gate_images=x[12:]
    )
    assert rep.passed
    return Path(rep.path)


def _with_reference(src: Path, dst: Path, edit) -> Path:
    """A copy of ``src`` whose stored reference went through ``edit(Reference) -> Reference``."""
    proto = onnx.load(str(src))
    prop = next(p for p in proto.metadata_props if p.key == selfcheck.METADATA_KEY)
    prop.value = edit(selfcheck.decode_reference(prop.value))
    onnx.save(proto, str(dst))
    return dst


def test_exported_int8_carries_a_reference_that_passes(int8_model: Path) -> None:
    det = OnnxLineDetector(int8_model)
    r = det.selfcheck
    assert r is not None and r.passed and r.identical and r.max_px == 0.0
    assert r.frames == quantize.SELFCHECK_WORST_FRAMES + quantize.SELFCHECK_SPREAD_FRAMES
    assert r.tolerance_px == quantize.SELFCHECK_TOLERANCE_PX
    assert r.max_px_from_fp32 is not None and 0.0 < r.max_px_from_fp32 < quantize.GATE_MAX_P95_PX
    assert r.cpu == r.exported_cpu == selfcheck.cpu_description()
    assert "bit-identical" in r.describe("m")


def _shifted(ref: selfcheck.Reference, dx: float, frames: slice = slice(1, 2)) -> str:
    out = ref.outputs.copy()
    out[frames, 0] += dx
    return selfcheck.encode_reference(
        dataclasses.replace(ref, outputs=out, exported_cpu="elsewhere: x")
    )


def test_a_drifting_model_is_refused_with_the_cpu_and_the_drift(
    int8_model: Path, tmp_path: Path
) -> None:
    # 0.01 normalized is 0.01 * 112 * 960 / 224 = 4.8 px in the frame; on every frame, the mean
    # is over the 2 px tolerance.
    bad = _with_reference(int8_model, tmp_path / "bad.onnx", lambda r: _shifted(r, 0.01, ALL))
    with pytest.raises(selfcheck.SelfCheckError) as err:
        OnnxLineDetector(bad)
    msg = str(err.value)
    assert "self-check FAILED" in msg and "up to 4.80 px (mean 4.80 px)" in msg
    assert "(tolerance 5.00 px on a frame, 2.00 px mean)" in msg
    assert selfcheck.cpu_description() in msg and "exported on: elsewhere: x" in msg
    assert "--weight-bits 7" in msg
    assert not err.value.result.passed
    with pytest.warns(RuntimeWarning, match="self-check FAILED"):
        det = OnnxLineDetector(bad, selfcheck="warn")
    assert det.selfcheck is not None and not det.selfcheck.passed
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert OnnxLineDetector(bad, selfcheck="off").selfcheck is None
    with pytest.raises(ValueError, match="selfcheck"):
        OnnxLineDetector(bad, selfcheck="maybe")  # type: ignore[arg-type]


def test_a_small_drift_passes_and_is_reported(int8_model: Path, tmp_path: Path) -> None:
    ok = _with_reference(int8_model, tmp_path / "ok.onnx", lambda r: _shifted(r, 0.002))
    r = OnnxLineDetector(ok).selfcheck
    assert r is not None and r.passed and not r.identical
    assert r.max_px == pytest.approx(0.96, abs=0.01)
    assert "differs from the exporting machine's by up to 0.96 px" in r.describe("ok")


def test_one_frame_past_the_gate_p95_fails(int8_model: Path, tmp_path: Path) -> None:
    # 0.012 normalized = 5.76 px on one frame: the mean (1.44 px) passes, the frame does not.
    bad = _with_reference(int8_model, tmp_path / "one.onnx", lambda r: _shifted(r, 0.012))
    with pytest.raises(selfcheck.SelfCheckError, match=r"up to 5\.76 px \(mean 1\.44 px\)"):
        OnnxLineDetector(bad)


def test_nan_outputs_fail(int8_model: Path, tmp_path: Path) -> None:
    bad = _with_reference(int8_model, tmp_path / "nan.onnx", lambda r: _shifted(r, np.nan))
    with pytest.raises(selfcheck.SelfCheckError, match="up to inf px"):
        OnnxLineDetector(bad)


def test_models_without_a_reference_load(tmp_path: Path) -> None:
    assert OnnxLineDetector(residual_model(tmp_path / "fp32.onnx")).selfcheck is None


@pytest.mark.parametrize("levels", [7, 256, 300], ids=["table-7", "table-256", "plane"])
def test_reference_round_trip_is_exact(levels: int) -> None:
    rng = np.random.default_rng(levels)
    table = rng.standard_normal(levels).astype(np.float32)
    x = table[rng.integers(0, levels, (3, 3, 8, 10))]
    ref = selfcheck.Reference(x, rng.standard_normal((3, 2)).astype(np.float32), None, 1.5, "c")
    back = selfcheck.decode_reference(selfcheck.encode_reference(ref))
    np.testing.assert_array_equal(back.inputs, x)
    np.testing.assert_array_equal(back.outputs, ref.outputs)
    assert back.fp32_outputs is None and back.tolerance_px == 1.5 and back.exported_cpu == "c"


@pytest.mark.parametrize(
    "text",
    [
        "not json",
        '{"version": 99}',
        '{"version": 1, "channels": 3, "tolerance_px": 1, "exported_cpu": "c", "npz": "!!"}',
        '{"version": 1, "channels": 3, "tolerance_px": 1, "exported_cpu": "c", "npz": "AAAA"}',
    ],
)
def test_a_broken_reference_is_an_error_naming_the_file(text: str) -> None:
    with pytest.raises(ValueError, match=r"m\.onnx: metadata 'edgedrive\.selfcheck'"):
        selfcheck.decode_reference(text, "m.onnx")


def test_check_model_command(
    int8_model: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from edgedrive.cli import main

    assert main(["check", "model", str(int8_model)]) == 0
    assert "self-check passed, bit-identical" in capsys.readouterr().out
    bad = _with_reference(int8_model, tmp_path / "bad.onnx", lambda r: _shifted(r, 0.01, ALL))
    assert main(["check", "model", str(bad)]) == 1
    assert "self-check FAILED" in capsys.readouterr().out
    assert main(["check", "model", str(residual_model(tmp_path / "fp32.onnx"))]) == 0
    assert "no self-check reference stored" in capsys.readouterr().out


# --- pilots (kind "pilot": steering and throttle, normalised units) ---------------------------


@pytest.fixture(scope="module")
def pilot_models(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(FP32, INT8) pilot files as `export pilot` writes them, from a seeded untrained model."""
    torch = pytest.importorskip("torch")
    from edgedrive.learn.pilot.export import export_pilot_onnx, random_frames
    from edgedrive.learn.pilot.models import build_pilot
    from edgedrive.learn.pilot.quantize import quantize_pilot
    from edgedrive.perception.pilot import PilotSpec

    spec = PilotSpec(
        camera_width=160, camera_height=120, crop_top=24, crop_bottom=120, input_width=96,
        input_height=48, mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25), arch="fast",
    )  # fmt: skip
    torch.manual_seed(0)
    model = build_pilot("fast", (96, 48), 2).eval()
    with torch.no_grad():  # outputs of a trained pilot's size, not a fresh init's near-zeros
        model.head[-1].weight.mul_(20)
    d = tmp_path_factory.mktemp("pilot_selfcheck")
    x = random_frames(spec, 36, seed=1)  # stand-ins for val (gate) and train (calibration)
    fp32 = export_pilot_onnx(model, spec, d / "pilot.onnx", check_inputs=x[:16])
    rep = quantize_pilot(fp32, d / "pilot.int8.onnx", x[16:], x[:16], spec.outputs)
    return fp32, Path(rep.path)


def _pilot_shifted(ref: selfcheck.Reference, column: int, dv: float, frame: int = 2) -> str:
    out = ref.outputs.copy()
    out[frame, column] += dv
    return selfcheck.encode_reference(dataclasses.replace(ref, outputs=out))


def test_exported_pilots_carry_references_that_pass(pilot_models: tuple[Path, Path]) -> None:
    from edgedrive.learn.pilot import quantize as pq
    from edgedrive.perception.pilot import PilotDriver

    fp32, int8 = pilot_models
    for path, from_fp32 in ((fp32, False), (int8, True)):
        r = PilotDriver(path).selfcheck
        assert r is not None and r.kind == "pilot" and r.passed and r.identical, r
        assert r.frames == 4 and r.max_px == 0.0 and r.tolerance_px == pq.SELFCHECK_TOLERANCE
        assert (r.max_px_from_fp32 is not None) == from_fp32
        assert "bit-identical" in r.describe(str(path))
    # The INT8 file's own reference (INT8 and FP32 outputs), not the FP32 file's copied over.
    r = PilotDriver(int8).selfcheck
    assert 0.0 < r.max_px_from_fp32 <= pq.GATE_MAX_STEERING
    assert r.tolerance_fp32 == pq.SELFCHECK_TOLERANCE_FP32 == 0.15
    assert pq.SELFCHECK_TOLERANCE == 0.05


def test_a_pilot_whose_weights_changed_after_export_is_refused(
    pilot_models: tuple[Path, Path], tmp_path: Path
) -> None:
    from edgedrive.perception.pilot import PilotDriver

    proto = onnx.load(str(pilot_models[0]))
    bias = next(t for t in reversed(proto.graph.initializer) if t.dims == [2])
    b = onnx.numpy_helper.to_array(bias).copy()
    b[1] += 0.2  # the throttle output's bias: every frame's throttle moves by 0.2
    bias.CopyFrom(onnx.numpy_helper.from_array(b, bias.name))
    bad = tmp_path / "perturbed.onnx"
    onnx.save(proto, str(bad))
    with pytest.raises(selfcheck.SelfCheckError) as err:
        PilotDriver(bad)
    msg = str(err.value)
    assert str(bad) in msg and "self-check FAILED, the pilot must not drive" in msg
    assert "the throttle differs from the exporting machine's by 0.2000 on reference frame" in msg
    assert "(tolerance 0.0500 on any frame, normalised units)" in msg
    assert selfcheck.cpu_description() in msg


def test_altered_pilot_expectations_fail_past_the_gate_p95_and_pass_under_it(
    pilot_models: tuple[Path, Path], tmp_path: Path
) -> None:
    from edgedrive.perception.pilot import PilotDriver

    int8 = pilot_models[1]
    bad = _with_reference(int8, tmp_path / "bad.onnx", lambda r: _pilot_shifted(r, 0, 0.06))
    with pytest.raises(selfcheck.SelfCheckError, match=r"steering differs .* by 0\.0600 on "
                       r"reference frame 2 of 4"):  # fmt: skip
        PilotDriver(bad)
    with pytest.warns(RuntimeWarning, match="self-check FAILED"):
        assert not PilotDriver(bad, selfcheck="warn").selfcheck.passed
    ok = _with_reference(int8, tmp_path / "ok.onnx", lambda r: _pilot_shifted(r, 1, 0.02))
    r = PilotDriver(ok).selfcheck
    assert r.passed and not r.identical and r.max_px == pytest.approx(0.02, abs=1e-6)
    assert r.worst_frame == 2 and r.worst_output == "throttle"
    nan = _with_reference(int8, tmp_path / "nan.onnx", lambda r: _pilot_shifted(r, 1, np.nan))
    with pytest.raises(selfcheck.SelfCheckError, match="throttle differs .* by inf"):
        PilotDriver(nan)


def test_an_int8_pilot_past_the_gate_s_largest_drift_from_fp32_is_refused(
    pilot_models: tuple[Path, Path], tmp_path: Path
) -> None:
    from edgedrive.perception.pilot import PilotDriver

    def far_fp32(ref: selfcheck.Reference) -> str:
        fp32 = ref.fp32_outputs.copy()
        fp32[3, 0] -= 0.2  # as if this CPU's INT8 had drifted 0.2 + the exporting drift
        return selfcheck.encode_reference(dataclasses.replace(ref, fp32_outputs=fp32))

    bad = _with_reference(pilot_models[1], tmp_path / "far.onnx", far_fp32)
    with pytest.raises(selfcheck.SelfCheckError, match=r"the INT8 gate's largest: 0\.1500"):
        PilotDriver(bad)


def test_a_pilot_without_a_reference_loads_with_a_warning(tmp_path: Path) -> None:
    from edgedrive.perception.pilot import PilotDriver

    proto = onnx.load(str(_bare_pilot(tmp_path)))
    with pytest.warns(RuntimeWarning, match="no self-check reference frames stored"):
        assert PilotDriver(tmp_path / "bare.onnx").selfcheck is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert PilotDriver(tmp_path / "bare.onnx", selfcheck="off").selfcheck is None
    assert not any(p.key == selfcheck.METADATA_KEY for p in proto.metadata_props)


def _bare_pilot(tmp_path: Path) -> Path:
    from pilot_models import line_pilot  # hand-made, no reference frames

    return line_pilot(tmp_path / "bare.onnx")


def test_a_pilot_reference_round_trip_keeps_columns_and_bounds() -> None:
    rng = np.random.default_rng(0)
    x = rng.integers(0, 3, (2, 3, 4, 5)).astype(np.float32)
    ref = selfcheck.Reference(
        x, rng.standard_normal((2, 2)).astype(np.float32), None, 0.05, "c", kind="pilot",
        columns=("steering", "throttle"), tolerance_fp32=0.15,
    )  # fmt: skip
    back = selfcheck.decode_reference(selfcheck.encode_reference(ref))
    assert back.columns == ("steering", "throttle") and back.tolerance_fp32 == 0.15
    bad = dataclasses.replace(ref, columns=("steering",))
    with pytest.raises(ValueError, match="inconsistent"):
        selfcheck.decode_reference(selfcheck.encode_reference(bad))


def test_check_model_command_on_pilots(
    pilot_models: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from edgedrive.cli import main

    for path in pilot_models:
        assert main(["check", "model", str(path)]) == 0
        assert "self-check passed, bit-identical" in capsys.readouterr().out
    bad = _with_reference(
        pilot_models[1], tmp_path / "bad.onnx", lambda r: _pilot_shifted(r, 1, -0.3, frame=0)
    )
    assert main(["check", "model", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "self-check FAILED" in out and "throttle differs" in out and "frame 0 of 4" in out
    assert main(["check", "model", str(_bare_pilot(tmp_path))]) == 0
    assert "no self-check reference stored" in capsys.readouterr().out
