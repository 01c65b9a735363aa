"""Top-down pictures of a world: the floor as baked for an episode, and driven paths on it."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from edgedrive.sim.conditions import get_condition, sample
from edgedrive.sim.render import Scene
from edgedrive.sim.world import WorldSpec


def floor_image(world: WorldSpec, px_per_m: float = 150.0, seed: int = 0) -> np.ndarray:
    """The world's floor under nominal light, BGR uint8, ``px_per_m`` pixels per metre."""
    rng = np.random.default_rng(seed)
    scene = Scene(world, sample("nominal", get_condition("nominal"), rng), rng, resolution=0.004)
    w = int(round(world.floor.size[0] * px_per_m))
    h = int(round(world.floor.size[1] * px_per_m))
    return cv2.resize(scene.texture, (w, h), interpolation=cv2.INTER_AREA)


def world_to_px(world: WorldSpec, xy: np.ndarray, px_per_m: float) -> np.ndarray:
    sx, sy = world.floor.size
    col = (np.asarray(xy)[:, 0] + sx / 2) * px_per_m
    row = (sy / 2 - np.asarray(xy)[:, 1]) * px_per_m
    return np.stack([col, row], axis=1)


def draw_topdown(
    world: WorldSpec,
    tracks: Sequence[tuple[str, np.ndarray, tuple[int, int, int]]],
    px_per_m: float = 150.0,
    title: str | None = None,
    markers: Sequence[tuple[np.ndarray, tuple[int, int, int]]] = (),
) -> np.ndarray:
    """The floor with each (label, (N, 2) xy in m, BGR colour) track drawn on it, and a legend."""
    img = floor_image(world, px_per_m)
    for _, xy, color in tracks:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        # A row of NaN separates pieces (e.g. a reset): each piece is drawn on its own.
        breaks = np.flatnonzero(np.isnan(xy).any(axis=1))
        for piece in np.split(xy, breaks):
            piece = piece[~np.isnan(piece).any(axis=1)]
            if len(piece) < 2:
                continue
            pts = np.round(world_to_px(world, piece, px_per_m) * 16).astype(np.int32)
            cv2.polylines(img, [pts], False, color, 2, cv2.LINE_AA, 4)
    for xy, color in markers:
        c = world_to_px(world, np.asarray(xy).reshape(1, 2), px_per_m)[0]
        cv2.drawMarker(img, (int(c[0]), int(c[1])), color, cv2.MARKER_TILTED_CROSS, 14, 2)
    # Below the floor: a row with the 1 m scale bar at the right, then the title and one row
    # per track. The scale bar has a row of its own, so no label, however long, runs into it.
    rows = [("title", title, None)] if title else []
    rows += [("track", label, color) for label, _, color in tracks]
    width = img.shape[1]
    strip = np.full((SCALE_ROW_PX + ROW_PX * len(rows) + 6, width, 3), 255, np.uint8)
    x1 = width - 10
    x0 = int(x1 - px_per_m)
    cv2.line(strip, (x0, 12), (x1, 12), (0, 0, 0), 2)
    cv2.putText(strip, "1 m", (x0, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    y = SCALE_ROW_PX + ROW_PX - 6
    for kind, text, color in rows:
        left = 8 if kind == "title" else 48
        if color is not None:
            cv2.line(strip, (10, y - 5), (40, y - 5), color, 3)
        text, scale = _fit(text, 0.6 if kind == "title" else 0.5, width - left - 6)
        cv2.putText(
            strip, text, (left, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA
        )
        y += ROW_PX
    return np.vstack([img, strip])


SCALE_ROW_PX = 34  # height of the scale bar's row under the floor, px
ROW_PX = 22  # height of a title or legend row, px


MIN_FONT_SCALE = 0.35  # smaller than this is unreadable: the text is cut short instead


def _fit(text: str, scale: float, max_width_px: int) -> tuple[str, float]:
    """``text`` and a font scale (at most ``scale``) at which it fits in ``max_width_px``:
    first shrunk down to MIN_FONT_SCALE, then cut short with '...'."""

    def width(t: str, sc: float) -> int:
        return cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, sc, 1)[0][0]

    w = width(text, scale)
    if w <= max_width_px:
        return text, scale
    scale = max(MIN_FONT_SCALE, scale * max_width_px / w)
    while len(text) > 1 and width(text, scale) > max_width_px:
        text = text[:-4] + "..." if len(text) > 4 else text[:-1]
    return text, scale
