"""PilotDriver (robot side) against torch, its metadata, the frame-size rule and refusals."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch

from edgedrive.camera import load_camera
from edgedrive.errors import UserError
from edgedrive.learn.pilot.export import export_pilot_onnx, torch_outputs
from edgedrive.learn.pilot.models import build_pilot
from edgedrive.perception.pilot import (
    METADATA_PREFIX,
    PilotDriver,
    PilotSpec,
    normalize_u8,
    pilot_input_u8,
)
from edgedrive.types import Image

#: torch vs ONNX Runtime on the same frames, normalised units (1e-4 of full steering range).
TOL = 1e-4


def _spec(**kw) -> PilotSpec:
    base = dict(
        camera_width=160, camera_height=120, camera="donkey_160x120", crop_top=24,
        crop_bottom=120, input_width=96, input_height=48, outputs=("steering", "throttle"),
        mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25), throttle_min=0.0, throttle_max=0.6,
        arch="fast", created_at="2026-12-18T00:00:00Z",
    )  # fmt: skip
    base.update(kw)
    return PilotSpec(**base)


def _frames(n: int, w: int = 160, h: int = 120, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    torch.manual_seed(0)
    spec = _spec()
    model = build_pilot("fast", (96, 48), 2).eval()
    # Larger outputs than a fresh init gives, so a wrong preprocessing step shows in the values.
    with torch.no_grad():
        model.head[-1].weight.mul_(20)
    path = tmp_path_factory.mktemp("pilot") / "pilot.onnx"
    export_pilot_onnx(model, spec, path)
    return model, spec, path


def test_spec_metadata_round_trip():
    spec = _spec(color="bgr", outputs=("steering",), extra={"flip": "true"})
    meta = spec.to_metadata()
    assert all(k.startswith(METADATA_PREFIX) and isinstance(v, str) for k, v in meta.items())
    back = PilotSpec.from_metadata(meta)
    assert back == spec and back.extra == {"flip": "true"}
    del meta[METADATA_PREFIX + "crop_top"]
    with pytest.raises(
        UserError, match=r"m\.onnx: no pilot metadata key 'edgedrive\.pilot\.crop_top'"
    ):
        PilotSpec.from_metadata(meta, source="m.onnx")


def test_spec_metadata_old_arch_seed_reads_as_resnet18():
    """Models exported before the rename carry ``edgedrive.pilot.arch = seed``."""
    meta = _spec(arch="resnet18").to_metadata()
    assert PilotSpec.from_metadata({**meta, METADATA_PREFIX + "arch": "seed"}).arch == "resnet18"
    assert PilotSpec.from_metadata(meta).arch == "resnet18"
    assert PilotSpec.from_metadata({**meta, METADATA_PREFIX + "arch": "fast"}).arch == "fast"


def test_spec_rejects_bad_values():
    with pytest.raises(UserError, match="crop rows"):
        _spec(crop_top=100, crop_bottom=50)
    with pytest.raises(UserError, match="outputs must be one of"):
        _spec(outputs=("throttle",))
    with pytest.raises(UserError, match="color"):
        _spec(color="yuv")


def test_driver_reads_spec_and_matches_torch(exported):
    model, spec, path = exported
    drv = PilotDriver(path)
    assert drv.spec == spec
    frames = _frames(4)
    x = np.stack([normalize_u8(pilot_input_u8(f, spec), spec) for f in frames])
    ref = torch_outputs(model, x)
    assert np.abs(ref).max() > 0.05  # not a trivially zero model
    outs = [drv.predict(f) for f in frames]
    for o, r in zip(outs, ref, strict=True):
        assert o.valid and o.latency_s > 0
        assert abs(o.steering - np.clip(r[0], -1, 1)) <= TOL
        assert abs(o.throttle - np.clip(r[1], 0.0, 0.6)) <= TOL
        assert 0.0 <= o.throttle <= 0.6  # clipped to the model's throttle range
    batch = drv.predict_batch(frames)
    assert [b.steering for b in batch] == pytest.approx([o.steering for o in outs], abs=TOL)
    # An Image message of another encoding gives the same answer.
    rgb = frames[0][:, :, ::-1].copy()
    assert drv.predict(Image(0.0, rgb, "rgb8")).steering == pytest.approx(outs[0].steering, abs=TOL)


def test_preprocessing_matches_torch_normalisation():
    spec = _spec()
    f = _frames(1)[0]
    u8 = pilot_input_u8(f, spec)
    assert u8.shape == (48, 96, 3)
    t = torch.from_numpy(u8).permute(2, 0, 1).float() / 255.0
    mean = torch.tensor(spec.mean).view(3, 1, 1)
    std = torch.tensor(spec.std).view(3, 1, 1)
    assert np.array_equal(normalize_u8(u8, spec), ((t - mean) / std).numpy())
    # rgb order: the first network channel is the frame's red (BGR index 2).
    spec_bgr = _spec(color="bgr")
    assert np.array_equal(pilot_input_u8(f, spec_bgr)[:, :, 0], u8[:, :, 2])


def test_same_aspect_frame_is_resized_first(exported):
    import cv2

    _, _, path = exported
    drv = PilotDriver(path)
    big = _frames(1, 640, 480, seed=3)[0]
    small = cv2.resize(big, (160, 120), interpolation=cv2.INTER_AREA)
    assert drv.predict(big).steering == pytest.approx(drv.predict(small).steering, abs=TOL)


def test_other_aspect_frame_and_camera_are_refused(exported):
    _, _, path = exported
    drv = PilotDriver(path)
    with pytest.raises(UserError, match=r"pilot\.onnx.*160x120.*200x120"):
        drv.predict(_frames(1, 200, 120)[0])
    cam = load_camera("originbot_x3")  # 960x544: not 4:3
    with pytest.raises(UserError, match=r"pilot\.onnx.*160x120.*960x544"):
        PilotDriver(path, camera=cam)
    PilotDriver(path, camera=load_camera("donkey_160x120"))


def test_model_without_pilot_metadata_is_refused(exported, tmp_path):
    _, _, path = exported
    proto = onnx.load(str(path))
    del proto.metadata_props[:]
    bare = tmp_path / "bare.onnx"
    onnx.save(proto, str(bare))
    with pytest.raises(UserError, match=r"bare\.onnx: no pilot metadata key 'edgedrive\.pilot\."):
        PilotDriver(bare)
    with pytest.raises(UserError, match="not found"):
        PilotDriver(tmp_path / "missing.onnx")


def _nan_model(path, spec: PilotSpec) -> None:
    """A graph whose output is always NaN: flatten, then a MatMul with NaN weights."""
    from onnx import TensorProto, helper, numpy_helper

    n_in = 3 * spec.input_width * spec.input_height
    w = numpy_helper.from_array(np.full((n_in, 2), np.nan, np.float32), "w")
    graph = helper.make_graph(
        [helper.make_node("Flatten", ["input"], ["flat"]),
         helper.make_node("MatMul", ["flat", "w"], ["output"])],
        "nan",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT,
                                       ["N", 3, spec.input_height, spec.input_width])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, ["N", 2])],
        [w],
    )  # fmt: skip
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    helper.set_model_props(model, spec.to_metadata())
    onnx.save(model, str(path))


def test_nan_output_is_invalid(tmp_path):
    spec = _spec(input_width=8, input_height=6)
    path = tmp_path / "nan.onnx"
    _nan_model(path, spec)
    out = PilotDriver(path).predict(_frames(1)[0])
    assert out.valid is False and out.steering == 0.0 and out.throttle == 0.0


def test_categorical_steering_only_model_exports_and_runs(tmp_path):
    torch.manual_seed(1)
    spec = _spec(crop_top=0, input_width=160, input_height=120, outputs=("steering",),
                 arch="donkey_categorical")  # fmt: skip
    model = build_pilot("donkey_categorical", (160, 120), 1, bins=15).eval()
    path = export_pilot_onnx(model, spec, tmp_path / "cat.onnx")
    drv = PilotDriver(path)
    frames = _frames(3, seed=5)
    x = np.stack([normalize_u8(pilot_input_u8(f, spec), spec) for f in frames])
    ref = torch_outputs(model, x)[:, 0]
    got = [drv.predict(f) for f in frames]
    assert all(o.valid and o.throttle is None for o in got)
    assert [o.steering for o in got] == pytest.approx(ref.tolist(), abs=TOL)
