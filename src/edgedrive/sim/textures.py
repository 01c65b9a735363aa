"""Floor textures, drawn in a top-down image of the floor: procedural ones, or a photo.

A texture image covers the floor rectangle at ``resolution`` m per pixel; its column axis runs
along world +x and its row axis along world -y (image rows go down, world y goes up).
Colours are RGB in config files and BGR in images (OpenCV's order).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from typing import Final

import cv2
import numpy as np

from edgedrive.compat import StrEnum

#: The largest floor image (pixels; 40 M is 12.6 x 12.6 m at 2 mm/px) and file (bytes).
MAX_FLOOR_IMAGE_PX: Final = 40_000_000
MAX_FLOOR_IMAGE_BYTES: Final = 256 << 20
FLOOR_IMAGE_FORMATS: Final = ("PNG", "JPEG")


class FloorTexture(StrEnum):
    plain = "plain"
    noise = "noise"
    tiles = "tiles"
    wood = "wood"
    carpet = "carpet"


def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell_px: float) -> np.ndarray:
    """Value noise in [-1, 1]: random values on a coarse grid, upsampled with bicubic."""
    gh, gw = max(int(h / cell_px) + 2, 2), max(int(w / cell_px) + 2, 2)
    coarse = rng.uniform(-1.0, 1.0, size=(gh, gw)).astype(np.float32)
    return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)


def make_floor(
    kind: FloorTexture,
    rgb: tuple[int, int, int],
    size_px: tuple[int, int],
    resolution: float,
    rng: np.random.Generator,
    scale: float = 1.0,
) -> np.ndarray:
    """A floor albedo image, HxWx3 float32 BGR in [0, 1].

    ``scale`` multiplies the feature size (tile edge, grain, fibre), ``resolution`` is m/px.
    """
    w, h = size_px
    base = np.array(rgb[::-1], dtype=np.float32) / 255.0
    img = np.empty((h, w, 3), np.float32)
    img[:] = base
    px_per_m = 1.0 / resolution
    if kind == FloorTexture.plain:
        shade = 1.0 + 0.03 * _smooth_noise(rng, h, w, 0.5 * px_per_m * scale)
    elif kind == FloorTexture.noise:
        shade = (
            1.0
            + 0.10 * _smooth_noise(rng, h, w, 0.08 * px_per_m * scale)
            + 0.05 * _smooth_noise(rng, h, w, 0.01 * px_per_m * scale)
        )
    elif kind == FloorTexture.tiles:
        tile = max(int(0.30 * px_per_m * scale), 4)
        grout = max(int(0.004 * px_per_m), 1)
        shade = 1.0 + 0.04 * _smooth_noise(rng, h, w, 0.2 * px_per_m)
        ty, tx = np.mgrid[0:h, 0:w]
        # Each tile gets its own slight tint, as real ceramic batches vary.
        tile_id = (ty // tile) * 1009 + (tx // tile)
        tint = rng.uniform(0.94, 1.06, size=int(tile_id.max()) + 1).astype(np.float32)
        shade = shade * tint[tile_id]
        grout_mask = ((ty % tile) < grout) | ((tx % tile) < grout)
        shade[grout_mask] *= 0.55
    elif kind == FloorTexture.wood:
        plank_w = max(int(0.12 * px_per_m * scale), 4)
        ty, tx = np.mgrid[0:h, 0:w].astype(np.float32)
        plank = (ty // plank_w).astype(np.int32)
        offsets = rng.uniform(0, 1000, size=int(plank.max()) + 1).astype(np.float32)
        tints = rng.uniform(0.85, 1.12, size=int(plank.max()) + 1).astype(np.float32)
        warp = 6.0 * _smooth_noise(rng, h, w, 0.3 * px_per_m)
        grain = np.sin((tx * resolution * 40.0 / scale + offsets[plank]) * 0.7 + warp + ty * 0.05)
        shade = tints[plank] * (
            1.0 + 0.08 * grain + 0.04 * _smooth_noise(rng, h, w, 0.02 * px_per_m)
        )
        shade[(ty % plank_w) < max(int(0.002 * px_per_m), 1)] *= 0.6
    elif kind == FloorTexture.carpet:
        fibre = rng.normal(0.0, 1.0, size=(h, w)).astype(np.float32)
        fibre = cv2.GaussianBlur(fibre, (0, 0), max(0.6, 0.0015 * px_per_m * scale))
        fibre /= max(float(fibre.std()), 1e-6)
        shade = 1.0 + 0.08 * fibre + 0.06 * _smooth_noise(rng, h, w, 0.25 * px_per_m)
    else:  # pragma: no cover - the Enum is exhaustive
        raise ValueError(f"unknown floor texture {kind!r}")
    img *= shade[..., None]
    np.clip(img, 0.0, 1.0, out=img)
    return img


def floor_image_size(path: str) -> tuple[int, int]:
    """(width, height) px of a floor image from its header, without decoding the pixels.

    ValueError naming the file when it is missing, too big, or not a PNG/JPEG image.
    """
    from PIL import Image, UnidentifiedImageError

    try:
        n_bytes = os.path.getsize(path)
    except OSError:
        raise ValueError(f"{path}: file not found (a path relative to the world file)") from None
    if n_bytes > MAX_FLOOR_IMAGE_BYTES:
        raise ValueError(f"{path}: {n_bytes:,} bytes; a floor image is at most 256 MiB")
    try:
        with Image.open(path) as im:  # reads the header only
            fmt, size = im.format, im.size
    except (UnidentifiedImageError, OSError) as err:
        raise ValueError(f"{path}: not a PNG or JPEG image ({err.__class__.__name__})") from None
    if fmt not in FLOOR_IMAGE_FORMATS:
        raise ValueError(f"{path}: a {fmt} image; a floor image is PNG or JPEG")
    return int(size[0]), int(size[1])


_CACHE: OrderedDict[tuple[str, int, int], np.ndarray] = OrderedDict()
_CACHE_LOCK = threading.Lock()
_CACHE_ENTRIES: Final = 2  # a simulator re-bakes every episode: decode each photo once


def _decoded(path: str) -> np.ndarray:
    """The floor image as HxWx3 uint8 BGR, decoded once per file version (path, mtime, size)."""
    st = os.stat(path)
    key = (os.path.realpath(path), st.st_mtime_ns, st.st_size)
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: OpenCV could not decode the floor image")
    img.setflags(write=False)
    with _CACHE_LOCK:
        _CACHE[key] = img
        while len(_CACHE) > _CACHE_ENTRIES:
            _CACHE.popitem(last=False)
    return img


def image_floor(path: str, size_px: tuple[int, int]) -> np.ndarray:
    """A floor albedo from a top-down image file, HxWx3 float32 BGR in [0, 1], resampled to
    ``size_px`` (w, h): area averaging when it shrinks, bilinear when it grows."""
    img = _decoded(path)
    w, h = size_px
    if (img.shape[1], img.shape[0]) != (w, h):
        shrink = w < img.shape[1] or h < img.shape[0]
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return img.astype(np.float32) * (1.0 / 255.0)
