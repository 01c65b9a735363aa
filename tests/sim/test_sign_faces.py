"""Procedural sign faces: shapes, mirror partners, distinctness, errors."""

from __future__ import annotations

import numpy as np
import pytest

from edgedrive.signs import MIRROR, SIGN_CLASSES
from edgedrive.sim.sign_faces import (
    MIRROR_SYMMETRIC,
    SIGN_CENTER_HEIGHT_M,
    SIGN_POST_HEIGHT_M,
    SIGN_SIZE_M,
    draw_sign_face,
    face_size_sheet,
    legend_box,
    speed_legibility_sheet,
)

N = 128

# Alpha area as a fraction of the square, from each shape's geometry in sign_faces.
EXPECTED_AREA = {
    "circle": np.pi * 0.48**2,
    "octagon": 2 * np.sqrt(2) * 0.48**2,
    "triangle": 0.96 * 0.86 / 2,
    "square": 0.92**2,
}
SHAPE = {
    "bump": "triangle",
    "left_turn": "circle",
    "right_turn": "circle",
    "straight": "circle",
    "left_Uturn": "square",
    "right_Uturn": "square",
    "speed_10": "circle",
    "speed_20": "circle",
    "speed_30": "circle",
    "stop": "octagon",
}


@pytest.mark.parametrize("name", SIGN_CLASSES)
def test_face_is_bgra_with_the_right_shape(name):
    face = draw_sign_face(name, N)
    assert face.shape == (N, N, 4) and face.dtype == np.uint8
    assert face[0, 0, 3] == 0 and face[-1, -1, 3] == 0  # corners outside every shape
    assert face[N // 2, N // 2, 3] == 255
    area = face[..., 3].astype(float).sum() / 255 / N**2
    assert area == pytest.approx(EXPECTED_AREA[SHAPE[name]], abs=0.02)


def test_right_faces_are_mirrors_of_left_faces():
    for left, right in MIRROR.items():
        a, b = draw_sign_face(left, N), draw_sign_face(right, N)
        assert np.array_equal(a[:, ::-1], b), (left, right)
        # ... and clearly different from the unflipped partner.
        assert np.abs(a[..., :3].astype(int) - b[..., :3]).mean() > 10


def test_symmetric_faces_survive_a_flip():
    for name in MIRROR_SYMMETRIC:
        f = draw_sign_face(name, N).astype(int)
        assert np.abs(f - f[:, ::-1]).mean() < 3, name
    # Text is not mirror-symmetric: such faces must not be listed as symmetric.
    f = draw_sign_face("speed_20", N).astype(int)
    assert np.abs(f - f[:, ::-1]).mean() > 3


def test_every_pair_of_faces_differs():
    faces = {c: draw_sign_face(c, 64).astype(int) for c in SIGN_CLASSES}
    for i, a in enumerate(SIGN_CLASSES):
        for b in SIGN_CLASSES[i + 1 :]:
            # At least 1% of the pixels differ strongly (speed signs differ only in a digit).
            changed = (np.abs(faces[a] - faces[b]).max(axis=2) > 64).mean()
            assert changed > 0.01, (a, b, changed)


def test_turn_and_uturn_differ_in_outline():
    a = draw_sign_face("left_turn", N)[..., 3].astype(int)
    b = draw_sign_face("left_Uturn", N)[..., 3].astype(int)
    assert np.abs(a - b).mean() > 20


def test_returns_a_writable_copy():
    f = draw_sign_face("stop", 32)
    f[:] = 0
    assert draw_sign_face("stop", 32)[16, 16, 3] == 255


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown sign class 'yield'"):
        draw_sign_face("yield")
    with pytest.raises(ValueError, match="size_px"):
        draw_sign_face("stop", 4)


def test_physical_constants():
    assert 0.03 <= SIGN_SIZE_M <= 0.5
    assert SIGN_POST_HEIGHT_M >= 0
    assert pytest.approx(SIGN_POST_HEIGHT_M + SIGN_SIZE_M / 2) == SIGN_CENTER_HEIGHT_M


def test_face_size_sheet_shows_each_class_at_each_size():
    sheet = face_size_sheet(sizes_px=(8, 16, 32), cell_px=32)
    gap = 2  # max(2, 32 // 16)
    header = 14
    assert sheet.shape == (header + 10 * 32 + 9 * gap, 3 * 32 + 2 * gap, 3)
    assert sheet.dtype == np.uint8
    # Each 8 px face is drawn as 8x8 blocks of 4x4 equal pixels (nearest-neighbour zoom).
    cell = sheet[header : header + 32, :32].astype(int)
    assert (cell[::4, ::4] == cell[3::4, 3::4]).all()
    # A face at 8 px differs from the same face at 32 px (the sizes are really applied).
    assert np.abs(cell - sheet[header : header + 32, -32:].astype(int)).mean() > 5
    with pytest.raises(ValueError, match="sizes_px"):
        face_size_sheet(sizes_px=(8, 99), cell_px=64)


def test_legend_box_is_the_leading_digits_ink():
    for name in ("speed_10", "speed_20", "speed_30"):
        a0, b0, a1, b1 = legend_box(name)
        assert 0.2 < a0 < a1 < 0.5 < b1 < 0.75 and 0.25 < b0 < 0.5  # left of the centre
        face = draw_sign_face(name, 256)
        dark = (face[..., :3].max(axis=2) < 100) & (face[..., 3] > 127)  # ink; the ring is red
        box = dark[int(b0 * 256) : int(np.ceil(b1 * 256)), int(a0 * 256) : int(np.ceil(a1 * 256))]
        # The digit fills its box, and the ink left of the box is nil (it is the leading one).
        assert box.mean() > 0.2 and not dark[:, : int(a0 * 256) - 1].any()
    assert all(legend_box(n) is None for n in SIGN_CLASSES if not n.startswith("speed_"))
    with pytest.raises(ValueError, match="unknown sign class"):
        legend_box("speed_40")


def test_speed_legibility_sheet_cuts_and_squeezes_the_speed_faces():
    sheet = speed_legibility_sheet(height_px=16, shares=(1.0, 0.0), widths_px=(16, 4), cell_px=32)
    gap, header = 2, 14
    assert sheet.shape == (header + 3 * 32 + 2 * gap, 4 * 32 + 3 * gap, 3)
    cells = [sheet[header : header + 32, k * (32 + gap) : k * (32 + gap) + 32].astype(int)
             for k in range(4)]  # fmt: skip
    # The cut face shows more white (beyond the border); the squeezed one more grey.
    assert (cells[1] == 255).all(axis=2).sum() > (cells[0] == 255).all(axis=2).sum()
    assert (cells[3] == 200).all(axis=2).sum() > (cells[2] == 200).all(axis=2).sum()
    with pytest.raises(ValueError, match="widths"):
        speed_legibility_sheet(height_px=16, widths_px=(20,))
