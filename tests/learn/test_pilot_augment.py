"""Pilot training augmentation (learn.pilot.augment): flip, photometric, shadows, and the
trainer's switch for the shadows."""

from __future__ import annotations

import json
import math

import numpy as np
import torch

from edgedrive.data.dataset import DatasetWriter
from edgedrive.learn.pilot.augment import (
    SHADOW_LIGHT,
    flip_batch,
    photometric,
    shadow_light,
    shadows,
)
from edgedrive.learn.pilot.config import TrainPilotConfig


def test_flip_mirrors_the_image_and_negates_steering_only():
    img = torch.arange(2 * 2 * 3 * 3, dtype=torch.uint8).view(2, 2, 3, 3)  # N, H, W, C
    y = torch.tensor([[0.4, 0.3], [-0.2, 0.5]])
    out, y2 = flip_batch(img, y, torch.tensor([True, False]))
    assert torch.equal(out[0], img[0].flip(1)) and torch.equal(out[1], img[1])
    assert torch.allclose(y2, torch.tensor([[-0.4, 0.3], [-0.2, 0.5]]))
    assert torch.allclose(y, torch.tensor([[0.4, 0.3], [-0.2, 0.5]]))  # input untouched


def test_photometric_changes_pixels_within_uint8():
    g = torch.Generator().manual_seed(0)
    img = torch.full((4, 8, 8, 3), 128, dtype=torch.uint8)
    out = photometric(img, g)
    assert out.dtype == torch.uint8 and out.shape == img.shape
    assert not torch.equal(out, img)


def test_shadows_keep_shape_and_dtype_and_repeat_for_a_seed():
    img = torch.full((32, 48, 80, 3), 200, dtype=torch.uint8)
    a = shadows(img, torch.Generator().manual_seed(3))
    b = shadows(img, torch.Generator().manual_seed(3))
    c = shadows(img, torch.Generator().manual_seed(4))
    assert a.dtype == torch.uint8 and a.shape == img.shape
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    assert torch.equal(img, torch.full_like(img, 200))  # input untouched


def test_shadows_darken_a_region_not_the_whole_frame():
    img = torch.full((64, 48, 80, 3), 200, dtype=torch.uint8)
    out = shadows(img, torch.Generator().manual_seed(0), p=1.0)
    assert (out <= img).all()  # a shadow only takes light away
    dark = (out[..., 0] < 200).float().mean(dim=(1, 2))  # fraction of each frame shadowed
    # Every frame gets some shadow (p = 1); most frames keep some light somewhere.
    assert (dark > 0).all()
    assert (dark < 1).float().mean() > 0.5
    assert 0.05 < dark.mean() < 0.9
    # The three channels dim together (a grey frame stays grey) and never below the range.
    assert torch.equal(out[..., 0], out[..., 1]) and torch.equal(out[..., 0], out[..., 2])
    assert out.min() >= int(200 * SHADOW_LIGHT[0] ** 3) - 1


def test_shadow_edges_are_soft_and_p_zero_is_identity():
    light = shadow_light(64, 48, 80, torch.Generator().manual_seed(1), p=1.0)
    assert light.shape == (64, 48, 80) and light.dtype == torch.float32
    assert float(light.max()) == 1.0 and float(light.min()) >= SHADOW_LIGHT[0] ** 3 - 1e-6
    # Between lit and the darkest level there are intermediate values: a ramp, not a step.
    levels = torch.unique((light * 100).round())
    assert len(levels) > 20
    img = torch.randint(0, 256, (8, 12, 16, 3), dtype=torch.uint8)
    assert torch.equal(shadows(img, torch.Generator().manual_seed(0), p=0.0), img)
    # About half the frames get a shadow by default.
    lit = shadow_light(400, 12, 16, torch.Generator().manual_seed(2))
    frac = (lit.amin(dim=(1, 2)) < 1).float().mean()
    assert 0.35 < float(frac) < 0.65


def _drive_ds(path, sessions: dict[str, str], n: int = 6):
    rng = np.random.default_rng(0)
    with DatasetWriter(path, "drive", split_overrides=sessions, overwrite=True) as w:
        for s in sessions:
            for i in range(n):
                img = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
                w.add(img, {"steering": 0.1 * i, "throttle": 0.3}, session=s,
                      sample_id=f"{s}-{i}")  # fmt: skip
    return path


def test_trainer_honours_the_shadows_switch(tmp_path, monkeypatch):
    """train_pilot calls the shadow augmentation only when ``shadows`` is on, and records the
    flag in metrics.json and the checkpoint's metadata."""
    import edgedrive.learn.pilot.train as tr

    ds = _drive_ds(tmp_path / "ds", {"a": "train", "b": "val"})
    calls: list[int] = []

    def counting(batch, gen, p=0.5):
        calls.append(len(batch))
        return shadows(batch, gen, p)

    monkeypatch.setattr(tr, "shadows", counting)
    for on in (True, False):
        calls.clear()
        cfg = TrainPilotConfig(data=[str(ds)], epochs=1, batch_size=4, shadows=on)
        out = tmp_path / f"run_{on}"
        tr.train_pilot(cfg, out, progress=False)
        assert (sum(calls) == 6) if on else not calls
        assert json.loads((out / "metrics.json").read_text())["shadows"] is on
        assert tr.spec_of_run(out).extra["shadows_trained"] == str(on).lower()


def test_each_polygon_shadow_is_the_bounded_polygon_of_its_vertices():
    """A polygon's half-planes must meet in the polygon itself: an edge whose normal points
    the wrong way turns it into a wedge that runs on past the frame."""
    from edgedrive.learn.pilot.augment import _MAX_VERTS, SHADOW_RADIUS, _half_planes

    h, w = 48, 96
    planes = _half_planes(60, 3, h, w, torch.Generator().manual_seed(3)).reshape(-1, _MAX_VERTS, 3)
    # A canvas 9 frames wide around the frame: a wedge's area grows with it, a polygon's not.
    ys, xs = torch.meshgrid(
        torch.arange(-4 * h, 5 * h) + 0.5, torch.arange(-4 * w, 5 * w) + 0.5, indexing="ij"
    )
    r_max = SHADOW_RADIUS[1] * max(h, w)
    polygons = empty = 0
    for p in planes:
        if int((p[:, :2].abs().sum(-1) > 0).sum()) <= 2:
            continue  # a band: two half-planes
        polygons += 1
        inside = torch.ones_like(xs, dtype=torch.bool)
        for a, b, c in p.tolist():
            inside &= a * xs + b * ys - c >= 0
        area = int(inside.sum())
        assert area <= math.pi * r_max * r_max, area
        empty += area == 0
    assert polygons > 50 and empty <= polygons // 10, (polygons, empty)
