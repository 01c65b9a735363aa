"""The top-down picture's legend never runs into the 1 m scale bar, and nothing is cut off."""

from __future__ import annotations

import numpy as np

from edgedrive.sim.topdown import ROW_PX, SCALE_ROW_PX, draw_topdown, floor_image
from edgedrive.sim.world import load_world

PX_PER_M = 80  # eval's trajectories.png


def strip_of(world, label: str, title: str | None = None) -> np.ndarray:
    track = [(label, np.array([[0.0, -0.8], [0.5, -0.8]]), (0, 0, 255))]
    img = draw_topdown(world, track, px_per_m=PX_PER_M, title=title)
    floor_h = floor_image(world, PX_PER_M).shape[0]
    return img[floor_h:]


def test_a_long_label_leaves_the_scale_bar_alone_and_fits() -> None:
    world = load_world("oval")
    long = "model.int8.onnx / pursuit: 10/10 laps, a long label that is wider than the map"
    short, wide = strip_of(world, ""), strip_of(world, long)
    # The scale bar's row is the same whatever the legend says.
    assert np.array_equal(short[:SCALE_ROW_PX], wide[:SCALE_ROW_PX])
    assert (short[:SCALE_ROW_PX] < 128).any()  # and it is drawn
    # The label is shrunk to fit: its row keeps a white margin at the right edge.
    row = wide[SCALE_ROW_PX : SCALE_ROW_PX + ROW_PX]
    assert (row < 128).any() and not (row[:, -4:] < 200).any()


def test_a_title_gets_a_row_of_its_own() -> None:
    world = load_world("oval")
    plain, titled = strip_of(world, "a"), strip_of(world, "a", title="oval: 3 laps")
    assert titled.shape[0] == plain.shape[0] + ROW_PX
    assert np.array_equal(plain[:SCALE_ROW_PX], titled[:SCALE_ROW_PX])
