"""Road-sign faces for the TurtleBot 4 sign course's ten classes (no artwork, Hershey fonts).

:func:`draw_sign_face` returns a square BGRA uint8 image whose alpha is the sign's shape. The
simulator pastes it on a vertical plane of :data:`SIGN_SIZE_M` x :data:`SIGN_SIZE_M` whose bottom
edge is :data:`SIGN_POST_HEIGHT_M` above the floor; the synthetic compositor
(``edgedrive.learn.signs.synth``) uses the same faces.

The write-up's detector confused left and right U-turns 25% of the time, so direction-bearing
classes are made as distinct as a shape can be:

* plain turns (``left_turn``/``right_turn``) and ``straight`` are blue **circles** with one
  bent (or straight) arrow;
* U-turns are blue **squares** with a U-shaped arrow whose head points down, on the side the
  robot turns towards; the outer shape alone already tells "turn" from "U-turn";
* each right face is the exact mirror image of its left partner, so a horizontal flip with the
  class swapped (training augmentation) produces a correct sample.

Others: ``bump`` a red-bordered **triangle**; ``speed_*`` white circles with a red ring and the
number; ``stop`` a red **octagon** with "STOP". ``bump`` and ``straight`` are mirror-symmetric;
speed and stop faces carry text and are not (see :data:`MIRROR_SYMMETRIC`).
"""

from __future__ import annotations

from functools import cache, lru_cache
from typing import Final

import cv2
import numpy as np

from edgedrive.signs import MIRROR_SYMMETRIC, SIGN_CLASSES  # noqa: F401 - the faces' property

# Physical size of every face (square plane, m) and the height of its bottom edge above the
# floor (m). One place: simulator, compositor and any range estimate read these.
SIGN_SIZE_M: Final = 0.10
SIGN_POST_HEIGHT_M: Final = 0.10
SIGN_CENTER_HEIGHT_M: Final = SIGN_POST_HEIGHT_M + SIGN_SIZE_M / 2.0

_SS: Final = 4  # supersampling factor for anti-aliased edges

# BGR colours.
_BLUE: Final = (170, 90, 0)
_RED: Final = (30, 30, 200)
_WHITE: Final = (255, 255, 255)
_BLACK: Final = (20, 20, 20)
_YELLOWISH: Final = (235, 245, 250)


def _canvas(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((n, n, 3), np.uint8), np.zeros((n, n), np.uint8)


def _circle_base(n: int, fill: tuple[int, int, int], ring: tuple[int, int, int] | None):
    img, mask = _canvas(n)
    c, r = n // 2, int(n * 0.48)
    cv2.circle(mask, (c, c), r, 255, -1, cv2.LINE_AA)
    if ring is not None:
        cv2.circle(img, (c, c), r, ring, -1, cv2.LINE_AA)
        cv2.circle(img, (c, c), int(r * 0.80), fill, -1, cv2.LINE_AA)
    else:
        cv2.circle(img, (c, c), r, _WHITE, -1, cv2.LINE_AA)
        cv2.circle(img, (c, c), int(r * 0.93), fill, -1, cv2.LINE_AA)
    return img, mask


def _square_base(n: int, fill: tuple[int, int, int]):
    img, mask = _canvas(n)
    m = int(n * 0.04)
    rr = np.array([[m, m], [n - m, m], [n - m, n - m], [m, n - m]], np.int32)
    cv2.fillConvexPoly(mask, rr, 255, cv2.LINE_AA)
    cv2.fillConvexPoly(img, rr, _WHITE, cv2.LINE_AA)
    b = int(n * 0.08)
    inner = np.array([[b, b], [n - b, b], [n - b, n - b], [b, n - b]], np.int32)
    cv2.fillConvexPoly(img, inner, fill, cv2.LINE_AA)
    return img, mask


def _arrow_head(img: np.ndarray, tip: tuple[float, float], direction: tuple[float, float], n: int):
    """A filled triangular head at ``tip`` pointing along unit ``direction`` (image axes)."""
    dx, dy = direction
    L, W = 0.20 * n, 0.13 * n
    bx, by = tip[0] - dx * L, tip[1] - dy * L
    px, py = -dy, dx
    pts = np.array([tip, (bx + px * W, by + py * W), (bx - px * W, by - py * W)], np.int32)
    cv2.fillConvexPoly(img, pts, _WHITE, cv2.LINE_AA)


def _straight(n: int):
    img, mask = _circle_base(n, _BLUE, None)
    t = int(0.09 * n)
    cv2.line(img, (n // 2, int(0.80 * n)), (n // 2, int(0.35 * n)), _WHITE, t, cv2.LINE_AA)
    _arrow_head(img, (n / 2, 0.15 * n), (0.0, -1.0), n)
    return img, mask


def _left_turn(n: int):
    img, mask = _circle_base(n, _BLUE, None)
    t = int(0.09 * n)
    # Up from the bottom, then a right angle to the left.
    x0, y_bot, y_knee = int(0.60 * n), int(0.82 * n), int(0.45 * n)
    cv2.line(img, (x0, y_bot), (x0, y_knee), _WHITE, t, cv2.LINE_AA)
    cv2.line(img, (x0 + t // 2, y_knee), (int(0.38 * n), y_knee), _WHITE, t, cv2.LINE_AA)
    _arrow_head(img, (0.15 * n, float(y_knee)), (-1.0, 0.0), n)
    return img, mask


def _left_uturn(n: int):
    img, mask = _square_base(n, _BLUE)
    t = int(0.09 * n)
    # Up the right leg, over the top in a half circle, and down the left leg to a head.
    xr, xl, y_bot, y_top = int(0.66 * n), int(0.30 * n), int(0.86 * n), int(0.42 * n)
    cx, r = (xr + xl) // 2, (xr - xl) // 2
    cv2.line(img, (xr, y_bot), (xr, y_top), _WHITE, t, cv2.LINE_AA)
    cv2.ellipse(img, (cx, y_top), (r, r), 0, 180, 360, _WHITE, t, cv2.LINE_AA)
    cv2.line(img, (xl, y_top), (xl, int(0.55 * n)), _WHITE, t, cv2.LINE_AA)
    _arrow_head(img, (float(xl), 0.80 * n), (0.0, 1.0), n)
    return img, mask


_SPEED_FONT: Final = cv2.FONT_HERSHEY_DUPLEX


def _speed_layout(n: int, text: str) -> tuple[tuple[int, int], float, int]:
    """Where a speed face's number goes on an n-px face: baseline origin (px), font scale and
    stroke thickness (px)."""
    thick = max(1, int(0.05 * n))
    (w, _), _ = cv2.getTextSize(text, _SPEED_FONT, 1.0, thick)
    scale = 0.52 * n / w
    (w, h), _ = cv2.getTextSize(text, _SPEED_FONT, scale, thick)
    return ((n - w) // 2, (n + h) // 2), scale, thick


def _speed(n: int, text: str):
    img, mask = _circle_base(n, _WHITE, _RED)
    org, scale, thick = _speed_layout(n, text)
    cv2.putText(img, text, org, _SPEED_FONT, scale, _BLACK, thick, cv2.LINE_AA)
    return img, mask


def _stop(n: int):
    img, mask = _canvas(n)
    c, r = n / 2, n * 0.48
    ang = np.deg2rad(22.5 + 45.0 * np.arange(8))
    pts = np.stack([c + r * np.cos(ang), c + r * np.sin(ang)], axis=1).astype(np.int32)
    cv2.fillConvexPoly(mask, pts, 255, cv2.LINE_AA)
    cv2.fillConvexPoly(img, pts, _WHITE, cv2.LINE_AA)
    inner = np.stack([c + 0.9 * r * np.cos(ang), c + 0.9 * r * np.sin(ang)], axis=1)
    cv2.fillConvexPoly(img, inner.astype(np.int32), _RED, cv2.LINE_AA)
    font = cv2.FONT_HERSHEY_DUPLEX
    thick = max(1, int(0.045 * n))
    (w, _), _ = cv2.getTextSize("STOP", font, 1.0, thick)
    scale = 0.70 * n / w
    (w, h), _ = cv2.getTextSize("STOP", font, scale, thick)
    cv2.putText(img, "STOP", ((n - w) // 2, (n + h) // 2), font, scale, _WHITE, thick, cv2.LINE_AA)
    return img, mask


def _bump(n: int):
    img, mask = _canvas(n)
    top, bl, br = (n / 2, 0.06 * n), (0.02 * n, 0.92 * n), (0.98 * n, 0.92 * n)
    pts = np.array([top, br, bl], np.int32)
    cv2.fillConvexPoly(mask, pts, 255, cv2.LINE_AA)
    cv2.fillConvexPoly(img, pts, _RED, cv2.LINE_AA)
    cx, cy = n / 2, (top[1] + 2 * bl[1]) / 3  # centroid
    inner = (np.array([top, br, bl]) - (cx, cy)) * 0.72 + (cx, cy)
    cv2.fillConvexPoly(img, inner.astype(np.int32), _YELLOWISH, cv2.LINE_AA)
    # A road line with a hump in the middle.
    y = int(0.78 * n)
    t = max(1, int(0.05 * n))
    cv2.line(img, (int(0.24 * n), y), (int(0.76 * n), y), _BLACK, t, cv2.LINE_AA)
    cv2.ellipse(img, (n // 2, y), (int(0.14 * n), int(0.12 * n)), 0, 180, 360, _BLACK, -1)
    return img, mask


def _mirror(face: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return cv2.flip(face[0], 1), cv2.flip(face[1], 1)


_SPEED_TEXT: Final = {"speed_10": "10", "speed_20": "20", "speed_30": "30"}

_DRAWERS = {
    "bump": _bump,
    "left_turn": _left_turn,
    "left_Uturn": _left_uturn,
    "right_turn": lambda n: _mirror(_left_turn(n)),
    "right_Uturn": lambda n: _mirror(_left_uturn(n)),
    **{name: (lambda n, t=text: _speed(n, t)) for name, text in _SPEED_TEXT.items()},
    "stop": _stop,
    "straight": _straight,
}


@lru_cache(maxsize=64)
def _draw_cached(class_name: str, size_px: int) -> np.ndarray:
    big = size_px * _SS
    bgr, mask = _DRAWERS[class_name](big)
    bgra = np.dstack([bgr, mask])
    out = cv2.resize(bgra, (size_px, size_px), interpolation=cv2.INTER_AREA)
    # Colour outside the shape is undefined; zero it so a careless paste shows nothing.
    out[out[..., 3] == 0, :3] = 0
    out.setflags(write=False)
    return out


def draw_sign_face(class_name: str, size_px: int = 128) -> np.ndarray:
    """The face of ``class_name`` as a (size_px, size_px, 4) BGRA uint8 image.

    Alpha is 255 inside the sign's shape, 0 outside, anti-aliased at the edge. The returned
    array is a fresh writable copy.
    """
    if class_name not in SIGN_CLASSES:
        raise ValueError(f"unknown sign class {class_name!r}; expected one of {list(SIGN_CLASSES)}")
    if not isinstance(size_px, int) or size_px < 16:
        raise ValueError(f"size_px must be an int >= 16, got {size_px!r}")
    return _draw_cached(class_name, size_px).copy()


@cache
def legend_box(class_name: str) -> tuple[float, float, float, float] | None:
    """The part of a face that alone tells its class from the faces most like it, as face
    fractions (a0, b0, a1, b1): a from the face's left edge to its right, b from top to bottom.

    The three speed faces differ only in their leading digit (the second is "0" on all of
    them), so for them it is the box of that digit's ink; a speed sign cut by the border
    or an occluder through that digit cannot be named by anyone. Every other face is told by
    its shape and its whole symbol: ``None``.
    """
    if class_name not in SIGN_CLASSES:
        raise ValueError(f"unknown sign class {class_name!r}; expected one of {list(SIGN_CLASSES)}")
    text = _SPEED_TEXT.get(class_name)
    if text is None:
        return None
    # The ink of the leading digit alone, drawn as the face draws it.
    n = 128 * _SS
    org, scale, thick = _speed_layout(n, text)
    ink = np.zeros((n, n), np.uint8)
    cv2.putText(ink, text[0], org, _SPEED_FONT, scale, 255, thick, cv2.LINE_AA)
    x, y, w, h = cv2.boundingRect(cv2.findNonZero(ink))
    return (x / n, y / n, (x + w) / n, (y + h) / n)


def _on_grey(name: str, background: tuple[int, int, int], size_px: int) -> np.ndarray:
    """A face of ``size_px`` over ``background``, float32 BGR (what a camera integrates)."""
    face = draw_sign_face(name, size_px).astype(np.float32)
    alpha = face[..., 3:] / 255.0
    return face[..., :3] * alpha + np.float32(background) * (1.0 - alpha)


def _sheet(rows: list[list[np.ndarray]], headers: list[str], cell_px: int) -> np.ndarray:
    """A grid of small float BGR images, each shown at ``cell_px`` with nearest-neighbour
    pixels, white gaps, and a header line of ``headers`` (one per column) as uint8 BGR."""
    gap = max(2, cell_px // 16)
    lines = []
    for row in rows:
        cells = []
        for small in row:
            big = cv2.resize(small, (cell_px, cell_px), interpolation=cv2.INTER_NEAREST)
            cells += [big, np.full((cell_px, gap, 3), 255.0, np.float32)]
        lines.append(np.hstack(cells[:-1]))
    width = lines[0].shape[1]
    spacer = np.full((gap, width, 3), 255.0, np.float32)
    body = np.vstack([part for line in lines for part in (line, spacer)][:-1])
    body = np.clip(body + 0.5, 0, 255).astype(np.uint8)
    header = np.full((max(14, cell_px // 3), width, 3), 255, np.uint8)
    for k, text in enumerate(headers):
        x = k * (cell_px + gap) + 2
        cv2.putText(header, text, (x, header.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, _BLACK, 1, cv2.LINE_AA)  # fmt: skip
    return np.vstack([header, body])


def face_size_sheet(
    sizes_px: tuple[int, ...] = (8, 10, 12, 14, 16, 20, 24, 32),
    cell_px: int = 64,
    background: tuple[int, int, int] = (200, 200, 200),
) -> np.ndarray:
    """Every face at every height in ``sizes_px`` (px), as an ideal camera would see it, as BGR.

    One row per class (write-up order), one column per size: the face is area-averaged down to that
    many pixels (each camera pixel integrates the face) over a grey ``background``, then shown
    enlarged to ``cell_px`` with nearest-neighbour pixels. It answers "from how many pixels
    can a detector tell this sign?", the question behind a dataset's minimum box height
    (``edgedrive.sim.sign_data.SignDataConfig.min_height_px``).
    """
    if not sizes_px or min(sizes_px) < 2 or max(sizes_px) > cell_px:
        raise ValueError(f"sizes_px: expected sizes in 2..{cell_px}, got {sizes_px}")
    rows = []
    for name in SIGN_CLASSES:
        rgb = _on_grey(name, background, 128)
        rows.append([cv2.resize(rgb, (px, px), interpolation=cv2.INTER_AREA) for px in sizes_px])
    return _sheet(rows, [f"{px} px" for px in sizes_px], cell_px)


def speed_legibility_sheet(
    height_px: int = 20,
    shares: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25, 0.0),
    widths_px: tuple[int, ...] = (20, 16, 14, 12, 10, 8, 6),
    cell_px: int = 64,
    background: tuple[int, int, int] = (200, 200, 200),
) -> np.ndarray:
    """The three speed faces, ``height_px`` tall, as an ideal camera sees them, as BGR: first
    cut by the image border (white) so that each of ``shares`` of the leading digit
    (:func:`legend_box`) is left, then squeezed to each of ``widths_px`` (an oblique view).
    It answers "when can the number still be read?", the question behind the dataset's
    legend rules (``edgedrive.sim.sign_data``)."""
    if not 2 <= height_px <= cell_px or any(not 1 <= w <= height_px for w in widths_px):
        raise ValueError(
            f"speed_legibility_sheet: expected 2 <= height_px <= {cell_px} and widths in "
            f"1..height_px, got {height_px} and {widths_px}"
        )
    rows = []
    for name in _SPEED_TEXT:
        rgb = _on_grey(name, background, 240)  # fine enough to cut at 1% of the face
        n = rgb.shape[1]
        a0, _, a1, _ = legend_box(name)  # type: ignore[misc]
        row = []
        for share in shares:
            cut = rgb.copy()
            cut[:, : int(round((a1 - share * (a1 - a0)) * n))] = 255.0
            row.append(cv2.resize(cut, (height_px, height_px), interpolation=cv2.INTER_AREA))
        for w in widths_px:
            cell = np.full((height_px, height_px, 3), background, np.float32)
            x0 = (height_px - w) // 2
            cell[:, x0 : x0 + w] = cv2.resize(rgb, (w, height_px), interpolation=cv2.INTER_AREA)
            row.append(cell)
        rows.append(row)
    headers = [f"{share:.0%}" for share in shares] + [f"{w} px" for w in widths_px]
    return _sheet(rows, headers, cell_px)
