"""Pictures and animations written by the demos and reports (PNG contact sheets, GIFs)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from PIL import Image as PILImage


def write_gif(
    path: str | Path, frames_bgr: Sequence[np.ndarray], fps: float = 10.0, width: int = 480
) -> Path:
    """Write BGR frames as an animated GIF, scaled to ``width`` px wide."""
    if not frames_bgr:
        raise ValueError(f"{path}: no frames to write")
    images = []
    for f in frames_bgr:
        h = int(round(f.shape[0] * width / f.shape[1]))
        small = cv2.resize(f, (width, h), interpolation=cv2.INTER_AREA)
        images.append(PILImage.fromarray(small[..., ::-1]))
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        p, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0, optimize=True
    )
    return p


def contact_sheet(
    tiles: Sequence[tuple[str, np.ndarray]], columns: int = 2, width: int = 480
) -> np.ndarray:
    """Tiles (caption, BGR image) in a grid, each scaled to ``width`` px, caption on top."""
    cells = []
    for caption, img in tiles:
        h = int(round(img.shape[0] * width / img.shape[1]))
        c = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
        cv2.rectangle(c, (0, 0), (width, 26), (0, 0, 0), -1)
        cv2.putText(
            c, caption, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA
        )
        cells.append(c)
    h = max(c.shape[0] for c in cells)
    cells = [np.vstack([c, np.zeros((h - c.shape[0], width, 3), np.uint8)]) for c in cells]
    while len(cells) % columns:
        cells.append(np.zeros_like(cells[0]))
    return np.vstack([np.hstack(cells[i : i + columns]) for i in range(0, len(cells), columns)])


def write_png(path: str | Path, img: np.ndarray) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), img):
        raise OSError(f"{p}: could not write the image")
    return p
