"""JPEG frames decoded at a reduced size: the header read, the factor chosen, the pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edgedrive.perception.jpeg import decode_reduced, jpeg_size, reduction_for


def _scene(w: int = 640, h: int = 480) -> np.ndarray:
    """A smooth floor with a dark line and some texture, as a camera sees one."""
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([120 + 60 * np.sin(x / 37.0), 140 + 50 * np.cos(y / 23.0), 90 + x * 0.2], -1)
    img[:, w // 3 : w // 3 + w // 20] = 25
    img += rng.normal(0, 4, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _jpeg(img: np.ndarray, *flags: int) -> bytes:
    return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90, *flags])[1].tobytes()


@pytest.mark.parametrize("size", [(640, 480), (160, 120), (1280, 720), (33, 17)])
def test_jpeg_size_reads_the_frame_header(size):
    w, h = size
    img = np.zeros((h, w, 3), np.uint8)
    assert jpeg_size(_jpeg(img)) == size
    assert jpeg_size(_jpeg(img, cv2.IMWRITE_JPEG_PROGRESSIVE, 1)) == size
    assert jpeg_size(bytearray(_jpeg(img))) == size
    assert jpeg_size(memoryview(_jpeg(img))) == size


def test_jpeg_size_is_none_for_anything_else():
    img = np.zeros((48, 64, 3), np.uint8)
    good = _jpeg(img)
    sof = good.index(b"\xff\xc0")
    assert jpeg_size(cv2.imencode(".png", img)[1].tobytes()) is None
    assert jpeg_size(good[: sof + 4]) is None  # cut inside the frame header
    assert jpeg_size(good[:2]) is None
    assert jpeg_size(b"") is None
    assert jpeg_size(b"\xff\xd8\x00\x00garbage") is None


def test_reduction_for_never_upsamples_and_needs_an_exact_divisor():
    cam = (160, 120)
    assert reduction_for((640, 480), cam) == 4
    assert reduction_for((1280, 960), cam) == 8
    assert reduction_for((320, 240), cam) == 2
    assert reduction_for((160, 120), cam) == 1
    assert reduction_for((600, 450), cam) == 2  # 300x225, still >= 160x120
    assert reduction_for((644, 484), cam) == 4  # 161x121
    assert reduction_for((642, 482), cam) == 2  # not divisible by 4 or 8
    assert reduction_for((630, 470), cam) == 2  # 315x235 >= 160x120
    assert reduction_for((318, 238), cam) == 1  # /2 would be 159x119, under the camera


def test_a_reduced_decode_is_the_area_average_within_jpeg_noise():
    img = _scene()
    data = _jpeg(img)
    full = decode_reduced(data, 1)
    for k in (2, 4, 8):
        small = decode_reduced(data, k)
        assert small.shape == (480 // k, 640 // k, 3)
        area = cv2.resize(full, small.shape[1::-1], interpolation=cv2.INTER_AREA)
        diff = np.abs(small.astype(int) - area.astype(int))
        assert diff.mean() < 1.0 and np.percentile(diff, 99) <= 3, (k, diff.mean())
    grey = decode_reduced(data, 4, grey=True)
    assert grey.shape == (120, 160)
    assert decode_reduced(b"not a jpeg", 4) is None
    with pytest.raises(ValueError, match="1, 2, 4 or 8"):
        decode_reduced(data, 3)
