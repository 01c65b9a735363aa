"""Preprocessing: decoding, the contract crop, normalization, and runtime == training."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive import contract
from edgedrive.perception import preprocess as pp

# Lossy encodings are compared to the lossless source within these bounds, in normalized
# units (1 unit = one ImageNet std, about 57 grey levels): NV12 halves chroma resolution,
# JPEG quantizes blocks. Both are also compared exactly against OpenCV's own decoding.
NV12_MEAN_TOL = 0.03
JPEG_MEAN_TOL = 0.05


def _frame(seed: int = 0) -> np.ndarray:
    """A smooth, coloured 960x544 BGR frame with a dark line crossing the crop's middle row."""
    rng = np.random.default_rng(seed)
    h, w = contract.FRAME_HEIGHT, contract.FRAME_WIDTH
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.stack([120 + 60 * xx / w, 150 + 50 * yy / h, 200 - 40 * xx / w], axis=-1)
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    cv2.line(img, (400, 0), (520, h - 1), (30, 30, 30), 24)
    return img


def test_encoding_parse_names_allowed_values() -> None:
    assert pp.Encoding.parse("BGR8") is pp.Encoding.BGR8
    with pytest.raises(ValueError, match="bgr8, rgb8, mono8, nv12, jpeg"):
        pp.Encoding.parse("yuv422")
    with pytest.raises(ValueError, match="expected one of"):
        pp.to_bgr(np.zeros((4, 4, 3), np.uint8), "bayer_rggb8")


def test_crop_takes_contract_rows_and_passes_crops_through() -> None:
    frame = _frame()
    c = pp.crop(frame)
    assert c.shape == (contract.CROP_HEIGHT, contract.CROP_WIDTH, 3)
    np.testing.assert_array_equal(c, frame[contract.CROP_TOP : contract.CROP_BOTTOM])
    assert pp.crop(c) is c
    with pytest.raises(ValueError, match=r"960x544.*960x224.*got 640x480"):
        pp.crop(np.zeros((480, 640, 3), np.uint8))


def test_to_bgr_each_encoding() -> None:
    bgr = _frame()
    np.testing.assert_array_equal(pp.to_bgr(bgr, "bgr8"), bgr)
    np.testing.assert_array_equal(pp.to_bgr(bgr[:, :, ::-1].copy(), "rgb8"), bgr)
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    mono = pp.to_bgr(gray, "mono8")
    assert mono.shape == bgr.shape
    for ch in range(3):
        np.testing.assert_array_equal(mono[:, :, ch], gray)
    nv12 = pp.bgr_to_nv12(bgr)
    assert nv12.shape == (bgr.shape[0] * 3 // 2, bgr.shape[1])
    ref = cv2.cvtColor(nv12, cv2.COLOR_YUV2BGR_NV12)
    np.testing.assert_array_equal(pp.to_bgr(nv12, "nv12"), ref)
    flat = nv12.reshape(-1)
    np.testing.assert_array_equal(pp.to_bgr(flat, "nv12", bgr.shape[1], bgr.shape[0]), ref)
    with pytest.raises(ValueError, match="width and height"):
        pp.to_bgr(flat, "nv12")
    with pytest.raises(ValueError, match="needs"):
        pp.to_bgr(flat[:-2], "nv12", bgr.shape[1], bgr.shape[0])
    ok, jpg = cv2.imencode(".jpg", bgr)
    assert ok
    np.testing.assert_array_equal(pp.to_bgr(jpg, "jpeg"), cv2.imdecode(jpg, cv2.IMREAD_COLOR))
    with pytest.raises(ValueError, match="decoded"):
        pp.to_bgr(np.arange(100, dtype=np.uint8), "jpeg")
    with pytest.raises(ValueError, match="uint8"):
        pp.to_bgr(bgr.astype(np.float32), "bgr8")


def test_nv12_round_trip_is_close() -> None:
    bgr = _frame()
    back = pp.to_bgr(pp.bgr_to_nv12(bgr), "nv12")
    # Chroma is subsampled 2x2; away from the line's edges the smooth frame survives.
    assert np.abs(back.astype(int) - bgr.astype(int)).mean() < 4.0


def test_normalize_and_shapes() -> None:
    spec = pp.FAST_SPEC
    rgb = np.zeros((spec.height, spec.width, 3), np.uint8)
    rgb[..., 0] = 255  # pure red
    out = pp.normalize(rgb, spec)
    assert out.dtype == np.float32 and out.shape == (3, spec.height, spec.width)
    m, s = contract.IMAGENET_MEAN, contract.IMAGENET_STD
    np.testing.assert_allclose(out[0], (1.0 - m[0]) / s[0], rtol=1e-6)
    np.testing.assert_allclose(out[1], (0.0 - m[1]) / s[1], rtol=1e-6)
    with pytest.raises(ValueError, match="expected a 64x160x3"):
        pp.normalize(np.zeros((10, 10, 3), np.uint8), spec)
    frames = [_frame(0), _frame(1)]
    batch = pp.preprocess_batch(frames, "bgr8", spec)
    assert batch.shape == (2, 3, spec.height, spec.width)
    np.testing.assert_array_equal(batch[1], pp.preprocess(frames[1], "bgr8", spec)[0])
    rgb_b = np.stack([pp.frame_to_rgb(f, "bgr8", spec) for f in frames])
    np.testing.assert_array_equal(pp.normalize_batch(rgb_b, spec), batch)


def test_resize_keeps_the_line_position() -> None:
    spec = pp.FAST_SPEC
    rgb = pp.resize_rgb(pp.crop(_frame()), spec)
    assert rgb.shape == (spec.height, spec.width, 3)
    # The line crosses the crop's middle row (frame row 272) at x ~ 400 + 120 * 272 / 543.
    x_frame = 400 + 120 * (contract.CROP_TOP + contract.CROP_MID_ROW) / (contract.FRAME_HEIGHT - 1)
    col = int(np.argmin(rgb[spec.height // 2].sum(axis=1)))
    assert (
        abs(col * contract.FRAME_WIDTH / spec.width - x_frame)
        < 2 * contract.FRAME_WIDTH / spec.width
    )


def test_spec_registry_and_metadata() -> None:
    assert pp.get_spec("resnet18_224") == pp.RESNET18_224_SPEC == pp.InputSpec(224, 224)
    assert pp.get_spec("seed") == pp.RESNET18_224_SPEC  # the older name
    assert pp.get_spec("fast") == pp.FAST_SPEC
    with pytest.raises(ValueError, match="known: fast, resnet18_224"):
        pp.get_spec("huge")
    assert pp.InputSpec.from_metadata(pp.FAST_SPEC.to_metadata()) == pp.FAST_SPEC
    with pytest.raises(ValueError, match="edgedrive.input_width"):
        pp.InputSpec.from_metadata({})
    with pytest.raises(ValueError, match="> 0"):
        pp.InputSpec(0, 10)


def test_preprocess_module_does_not_import_torch() -> None:
    code = "import sys, edgedrive.perception.preprocess; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def _training_input(image_file: Path, spec: pp.InputSpec) -> np.ndarray:
    """What training feeds the network for this file, with augmentation off."""
    from edgedrive.learn.line.train import LineSample, LineTorchDataset

    sample = LineSample("t", image_file, 480.0, 112.0, "train", "s")
    ds = LineTorchDataset([sample], spec, images=None, augment=False)
    return ds[0][0].numpy()


@pytest.mark.parametrize("spec", [pp.RESNET18_224_SPEC, pp.FAST_SPEC], ids=["resnet18_224", "fast"])
def test_runtime_equals_training_for_every_encoding(tmp_path: Path, spec: pp.InputSpec) -> None:
    pytest.importorskip("torch")
    frame = _frame(3)

    def train_on(bgr_frame: np.ndarray, name: str) -> np.ndarray:
        # Datasets store the 960x224 crop; PNG keeps it lossless.
        f = tmp_path / f"{name}.png"
        cv2.imwrite(str(f), pp.crop(bgr_frame))
        return _training_input(f, spec)

    def rt(data: np.ndarray, enc: str) -> np.ndarray:
        return pp.preprocess(data, enc, spec)[0]

    exact = 1e-6
    ref = train_on(frame, "bgr")
    np.testing.assert_allclose(rt(frame, "bgr8"), ref, atol=exact)
    np.testing.assert_allclose(rt(np.ascontiguousarray(frame[:, :, ::-1]), "rgb8"), ref, atol=exact)

    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    ref_mono = train_on(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), "mono")
    np.testing.assert_allclose(rt(gray, "mono8"), ref_mono, atol=exact)

    nv12 = pp.bgr_to_nv12(frame)
    got = rt(nv12, "nv12")
    np.testing.assert_allclose(
        got, train_on(cv2.cvtColor(nv12, cv2.COLOR_YUV2BGR_NV12), "nv12"), atol=exact
    )
    assert np.abs(got - ref).mean() < NV12_MEAN_TOL

    ok, jpg = cv2.imencode(".jpg", pp.crop(frame), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    jpg_file = tmp_path / "crop.jpg"
    jpg_file.write_bytes(jpg.tobytes())
    got = rt(jpg, "jpeg")
    np.testing.assert_allclose(got, _training_input(jpg_file, spec), atol=exact)
    assert np.abs(got - ref).mean() < JPEG_MEAN_TOL


def _normalize_arithmetic(rgb_u8: np.ndarray, spec: pp.InputSpec) -> np.ndarray:
    """The formula the lookup table stands for, in float32 and in this order."""
    mean = np.asarray(spec.mean, np.float32).reshape(3, 1, 1)
    std = np.asarray(spec.std, np.float32).reshape(3, 1, 1)
    return (rgb_u8.transpose(2, 0, 1).astype(np.float32) / np.float32(255.0) - mean) / std


@pytest.mark.parametrize(
    "spec",
    [pp.RESNET18_224_SPEC, pp.FAST_SPEC, pp.InputSpec(96, 48, [0.5, 0.4, 0.3], [0.2, 0.3, 0.25])],
    ids=["resnet18_224", "fast", "custom-lists"],
)
def test_lookup_normalization_is_bit_identical(spec: pp.InputSpec) -> None:
    # Every grey level in every channel, then real frames through the fused path.
    levels = np.arange(256, dtype=np.uint8)
    img = np.stack([levels, levels[::-1], np.roll(levels, 7)], axis=-1)
    img = np.resize(img, (spec.height, spec.width, 3))
    np.testing.assert_array_equal(pp.normalize(img, spec), _normalize_arithmetic(img, spec))
    lut = pp.normalize_lut(spec)
    assert lut.shape == (3, 256) and lut.dtype == np.float32 and not lut.flags.writeable
    np.testing.assert_array_equal(
        lut, _normalize_arithmetic(levels[:, None, None].repeat(3, 2), spec)[:, :, 0]
    )
    for seed in range(3):
        frame = _frame(seed)
        ref = _normalize_arithmetic(pp.frame_to_rgb(frame, "bgr8", spec), spec)[None]
        np.testing.assert_array_equal(pp.preprocess(frame, "bgr8", spec), ref)
        crop = pp.crop(frame)
        np.testing.assert_array_equal(pp.preprocess(crop, "bgr8", spec), ref)
        nv12 = pp.bgr_to_nv12(frame)
        np.testing.assert_array_equal(
            pp.preprocess(nv12, "nv12", spec),
            _normalize_arithmetic(pp.frame_to_rgb(nv12, "nv12", spec), spec)[None],
        )
    batch = np.stack([pp.frame_to_rgb(_frame(s), "bgr8", spec) for s in range(2)])
    np.testing.assert_array_equal(
        pp.normalize_batch(batch, spec), np.stack([_normalize_arithmetic(b, spec) for b in batch])
    )


def test_lookup_normalization_matches_training_torch() -> None:
    pytest.importorskip("torch")
    import torch

    from edgedrive.learn.line.train import normalize_torch

    for spec in (pp.RESNET18_224_SPEC, pp.FAST_SPEC):
        levels = torch.arange(256, dtype=torch.uint8).repeat(3, 1).view(3, 1, 256)
        np.testing.assert_array_equal(
            normalize_torch(levels, spec).numpy()[:, 0], pp.normalize_lut(spec)
        )
