"""A world from photos of a real floor: ``edgedrive world from-photos``.

Each photo shows a printed marker of known size lying flat on the floor (an ArUco marker or a
checkerboard). The marker's corners give the photo's homography to the floor plane, in the
marker's frame (m: origin at the marker's centre, x along its top edge to the right, y towards
its top, z up). Every photo is warped through its homography into one metric top-down image;
where photos overlap they are blended, each texel weighted by how finely the photo sampled it
(image px per texel, to the 4th power, so the sharpest photo dominates) and feathered towards the
photo's edges. The tape is then found in that image (darker, lighter or of another colour than
the floor around it), traced along its centre into waypoints, smoothed and resampled, and the
world is written: the floor image beside the YAML (the tape painted out, since the simulator draws
the traced line in the tape's colour and width), the line, and a picture to check it by.

World frame of the result: the floor rectangle's centre is the origin (as every world), axes as the
marker's. Texture pixels (col, row) map to x = -sx/2 + col * res, y = sy/2 - row * res, as the
renderer's :class:`edgedrive.sim.render.Scene` maps its texture.
"""

from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import cv2
import numpy as np

from edgedrive.errors import UserError

PHOTO_SUFFIXES: Final = (".jpg", ".jpeg", ".png", ".bmp")
MAX_PHOTOS: Final = 200
MAX_PHOTO_PX: Final = 50_000_000  # one photo; a 48 MP phone photo is 8000x6000
#: Coarsest ground sampling a photo may contribute (m per image px): farther is too blurry.
DEFAULT_MAX_M_PER_PX: Final = 0.008
MAX_FLOOR_SIDE_M: Final = 30.0
DEFAULT_RESOLUTION: Final = 0.002  # m per texel, the simulator's own texture resolution
DEFAULT_SPACING: Final = 0.05  # m between waypoints
TAPE_COLORS: Final = ("auto", "dark", "light")


# -- the marker -------------------------------------------------------------------------------


@dataclass(frozen=True)
class MarkerSpec:
    """The printed marker: an ArUco marker (``size_m`` is its black square's side) or a
    checkerboard (``corners`` inner corners per row and per column, ``size_m`` a square's side)."""

    kind: Literal["aruco", "checkerboard"]
    size_m: float
    dictionary: str = "4x4_50"
    marker_id: int | None = None
    corners: tuple[int, int] = (0, 0)

    def describe(self) -> str:
        if self.kind == "aruco":
            which = "any id" if self.marker_id is None else f"id {self.marker_id}"
            return f"ArUco {self.dictionary} ({which}), {100 * self.size_m:g} cm"
        c, r = self.corners
        return f"checkerboard of {c}x{r} inner corners, {100 * self.size_m:g} cm squares"


MARKER_HELP: Final = (
    "aruco:SIZE_M[:dict=4x4_50][:id=N] (SIZE_M the black square's side) or "
    "checkerboard:COLSxROWS:SQUARE_M (inner corners; COLS + ROWS odd)"
)


def _aruco_dict(name: str) -> Any:
    const = getattr(cv2.aruco, f"DICT_{name.upper()}", None)
    if const is None or not re.fullmatch(r"\d+x\d+_\d+", name.lower()):
        raise UserError(
            f"--marker: unknown ArUco dictionary {name!r}; e.g. 4x4_50, 5x5_100, 6x6_250"
        )
    return cv2.aruco.getPredefinedDictionary(const)


def parse_marker(text: str) -> MarkerSpec:
    """``--marker`` text as a :class:`MarkerSpec`; UserError naming what is wrong."""
    parts = text.strip().split(":")

    def size(s: str, what: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise UserError(f"--marker {text}: {what} must be a number in m, got {s!r}") from None
        if not 0.01 <= v <= 2.0:
            raise UserError(f"--marker {text}: {what} {v:g} m; expected 0.01 to 2 m")
        return v

    if parts[0] == "aruco" and len(parts) >= 2:
        spec: dict[str, Any] = {"kind": "aruco", "size_m": size(parts[1], "the marker's side")}
        for opt in parts[2:]:
            key, _, value = opt.partition("=")
            if key == "dict":
                _aruco_dict(value)
                spec["dictionary"] = value.lower()
            elif key == "id" and value.isdigit():
                spec["marker_id"] = int(value)
            else:
                raise UserError(f"--marker {text}: unknown option {opt!r}; {MARKER_HELP}")
        return MarkerSpec(**spec)
    if parts[0] == "checkerboard" and len(parts) == 3:
        m = re.fullmatch(r"(\d+)x(\d+)", parts[1])
        if not m or min(int(m[1]), int(m[2])) < 2 or max(int(m[1]), int(m[2])) > 40:
            raise UserError(
                f"--marker {text}: COLSxROWS inner corners, 2 to 40 each; got {parts[1]!r}"
            )
        cols, rows = int(m[1]), int(m[2])
        if (cols + rows) % 2 == 0:
            # An even+even or odd+odd board looks the same turned by 180 degrees: photos
            # would disagree on its orientation.
            raise UserError(
                f"--marker {text}: {cols}x{rows} inner corners look the same turned around; "
                "use a board whose COLS + ROWS is odd (e.g. 9x6)"
            )
        return MarkerSpec("checkerboard", size(parts[2], "the square's side"), corners=(cols, rows))
    raise UserError(f"--marker {text}: expected {MARKER_HELP}")


def marker_points(spec: MarkerSpec) -> np.ndarray:
    """The marker's reference points in the marker frame (m), in the detector's order."""
    if spec.kind == "aruco":
        h = spec.size_m / 2
        return np.array([[-h, h], [h, h], [h, -h], [-h, -h]])  # TL, TR, BR, BL from above
    cols, rows = spec.corners
    i, j = np.meshgrid(np.arange(cols), np.arange(rows))
    x = (i.ravel() - (cols - 1) / 2) * spec.size_m
    y = -(j.ravel() - (rows - 1) / 2) * spec.size_m
    return np.stack([x, y], axis=1)


def marker_outline(spec: MarkerSpec) -> np.ndarray:
    """The marker's outer square (m, marker frame), with its quiet zone: what to keep out of
    the tape search."""
    if spec.kind == "aruco":
        h = spec.size_m * 0.5 * (8 / 6 + 0.25)  # the white border a printed marker has, and more
    else:
        h = spec.size_m * (max(spec.corners) + 2.5) / 2
    return np.array([[-h, h], [h, h], [h, -h], [-h, -h]])


def marker_square(spec: MarkerSpec) -> np.ndarray:
    """The marker's own square (ArUco) or the board's outer corners (m, marker frame)."""
    if spec.kind == "aruco":
        return marker_points(spec)
    h = spec.size_m * (np.array(spec.corners) + 1) / 2
    return np.array([[-h[0], h[1]], [h[0], h[1]], [h[0], -h[1]], [-h[0], -h[1]]])


@dataclass
class Detection:
    """A marker seen in a photo: its points (px) and the homography floor (m) -> photo (px)."""

    image_points: np.ndarray
    floor_points: np.ndarray
    marker_id: int | None
    homography: np.ndarray


def detect_markers(img: np.ndarray, spec: MarkerSpec) -> list[Detection]:
    """Every candidate marker of ``spec`` in a BGR photo (ArUco: one per id seen)."""
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    ref = marker_points(spec)
    out = []
    if spec.kind == "aruco":
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = 5
        params.cornerRefinementMaxIterations = 50
        params.cornerRefinementMinAccuracy = 0.01
        det = cv2.aruco.ArucoDetector(_aruco_dict(spec.dictionary), params)
        corners, ids, _ = det.detectMarkers(gray)
        for c, i in zip(corners, [] if ids is None else ids.ravel(), strict=False):
            if spec.marker_id is not None and int(i) != spec.marker_id:
                continue
            pts = c.reshape(4, 2).astype(np.float64)
            hmat = cv2.getPerspectiveTransform(ref.astype(np.float32), pts.astype(np.float32))
            hmat = _refine_aruco(gray, spec, int(i), hmat)
            out.append(Detection(pts, ref, int(i), hmat))
        return out
    ok, pts = cv2.findChessboardCornersSB(gray, spec.corners, flags=cv2.CALIB_CB_ACCURACY)
    if not ok:
        return []
    pts = pts.reshape(-1, 2).astype(np.float64)
    cols, rows = spec.corners
    grid = pts.reshape(rows, cols, 2)
    h, _ = cv2.findHomography(ref, pts, 0)
    # Seen from above, floor x right / y up becomes image u right / v down: a negative
    # Jacobian. A positive one means the detector walked the rows the other way round.
    jac = _jacobian_det(h, 0.0, 0.0)
    if jac > 0:
        grid = grid[::-1]
    # The board looks different turned by 180 degrees (COLS + ROWS odd): the square beyond
    # the first corner is the dark one.
    pts = grid.reshape(-1, 2)
    h, _ = cv2.findHomography(ref, pts, 0)
    beyond = np.array([[ref[0, 0] - spec.size_m / 2, ref[0, 1] + spec.size_m / 2],
                       [ref[-1, 0] + spec.size_m / 2, ref[-1, 1] - spec.size_m / 2]])  # fmt: skip
    uv = _apply(h, beyond)
    vals = [_sample(gray, u, v) for u, v in uv]
    if vals[0] > vals[1]:
        pts = pts[::-1]
        h, _ = cv2.findHomography(ref, pts, 0)
    return [Detection(pts, ref, None, h)]


#: Template resolution for the ArUco refinement, in parts of a marker cell.
_TEMPLATE_PX_PER_CELL: Final = 24


def _refine_aruco(gray: np.ndarray, spec: MarkerSpec, marker_id: int, h: np.ndarray) -> np.ndarray:
    """The homography refined by aligning the whole marker (every cell edge, not just its four
    corners) to the photo: OpenCV's ECC over a homography, started from the corners' one.
    Kept only when it converges near where it started (no corner moves by more than 2 px);
    otherwise the corners' homography stands. On simulated photos it cuts the floor's error
    1.2 m from an 18 cm marker from up to 1.7 cm to 1.2 cm."""
    cells = _marker_cells(MarkerSpec("aruco", spec.size_m, spec.dictionary, marker_id))
    n = cells.shape[0]
    cell = spec.size_m / n
    k = _TEMPLATE_PX_PER_CELL
    res = cell / k
    size = (n + 2) * k  # one cell of white quiet zone around the border
    tpl = np.full((size, size), 250, np.uint8)
    tpl[k : k + n * k, k : k + n * k] = np.where(np.kron(cells, np.ones((k, k), bool)), 15, 250)
    tpl = cv2.GaussianBlur(tpl.astype(np.float32), (0, 0), 1.0)
    half = spec.size_m / 2 + cell
    # Template pixel centres -> marker frame (m).
    a = np.array([[res, 0.0, -half + res / 2], [0.0, -res, half - res / 2], [0.0, 0.0, 1.0]])
    w0 = h @ a
    w0 = (w0 / w0[2, 2]).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-6)
    try:
        _, w1 = cv2.findTransformECC(tpl, gray.astype(np.float32), w0.copy(),
                                     cv2.MOTION_HOMOGRAPHY, crit, None, 3)  # fmt: skip
    except cv2.error:  # did not converge: keep the corners' homography
        return h
    refined = w1.astype(np.float64) @ np.linalg.inv(a)
    corners = marker_points(spec)
    if np.abs(_apply(refined, corners) - _apply(h, corners)).max() > 2.0:
        return h
    return refined


def _apply(h: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = np.column_stack([xy, np.ones(len(xy))]) @ h.T
    return p[:, :2] / p[:, 2:3]


def _jacobian_det(h: np.ndarray, x: float, y: float) -> float:
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    return float(np.linalg.det(h) / w**3)


def _sample(gray: np.ndarray, u: float, v: float) -> float:
    r, c = int(round(v)), int(round(u))
    if not (0 <= r < gray.shape[0] and 0 <= c < gray.shape[1]):
        return 128.0
    return float(gray[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3].mean())


# -- photos -----------------------------------------------------------------------------------


@dataclass
class PhotoResult:
    """What became of one photo: ``status`` is used, no_marker, other_marker or unreadable."""

    name: str
    status: str
    reason: str = ""
    marker_id: int | None = None
    coverage_m2: float = 0.0
    image: np.ndarray | None = field(default=None, repr=False)
    detection: Detection | None = field(default=None, repr=False)


def list_photos(paths: list[str | Path]) -> list[Path]:
    """The photo files named: files as given, folders' images (sorted) by suffix."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(f for f in p.iterdir() if f.suffix.lower() in PHOTO_SUFFIXES)
        elif p.is_file():
            out.append(p)
        else:
            raise UserError(f"{p}: no such photo or folder")
    if not out:
        raise UserError(f"no photos in {', '.join(map(str, paths))} (suffixes {PHOTO_SUFFIXES})")
    if len(out) > MAX_PHOTOS:
        raise UserError(f"{len(out)} photos; at most {MAX_PHOTOS} in one world")
    return out


def _read_photo(path: Path) -> np.ndarray | None:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            if im.size[0] * im.size[1] > MAX_PHOTO_PX:
                return None
    except (UnidentifiedImageError, OSError):
        return None
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


# -- stitching --------------------------------------------------------------------------------


def _tex_to_floor(origin_xy: tuple[float, float], res: float) -> np.ndarray:
    """Texel (col, row) -> marker-frame floor (x, y) m, for a texture whose texel (0, 0) lies at
    ``origin_xy`` (its top-left: min x, max y)."""
    x0, y1 = origin_xy
    return np.array([[res, 0.0, x0], [0.0, -res, y1], [0.0, 0.0, 1.0]])


def _photo_weight(
    h_img_tex: np.ndarray, size_px: tuple[int, int], img_shape: tuple[int, ...], min_q: float
) -> np.ndarray:
    """Per texel: the blend weight of one photo (0 where it does not see the texel, or sees it
    more coarsely than ``min_q`` image px per texel)."""
    w, h = size_px
    cols = np.arange(w, dtype=np.float32)[None, :]
    rows = np.arange(h, dtype=np.float32)[:, None]
    hh = h_img_tex.astype(np.float64)
    den = (hh[2, 0] * cols + hh[2, 1] * rows + hh[2, 2]).astype(np.float32)
    det = float(np.linalg.det(hh))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        q2 = np.abs(det / den**3)  # image px^2 per texel (the map's Jacobian)
    q2[~(den > 0)] = 0.0
    q2[~np.isfinite(q2)] = 0.0
    q2[q2 < min_q**2] = 0.0
    # Feather: distance to the photo's border (px), warped with the photo itself.
    ih, iw = img_shape[:2]
    yy, xx = np.mgrid[0:ih, 0:iw].astype(np.float32)
    edge = np.minimum(np.minimum(xx, iw - 1 - xx), np.minimum(yy, ih - 1 - yy))
    feather = np.clip(edge / max(0.05 * min(iw, ih), 1.0), 0.0, 1.0)
    fw = cv2.warpPerspective(
        feather, h_img_tex, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT, borderValue=0.0,
    )  # fmt: skip
    return (fw * q2 * q2).astype(np.float32)


def stitch(
    photos: list[PhotoResult], res: float, max_m_per_px: float
) -> tuple[np.ndarray, np.ndarray, tuple[float, float], list[np.ndarray]]:
    """The blended top-down image (BGR uint8), its coverage mask, its top-left corner in the
    marker frame (m) and each photo's weight map. The extent is the union of what the photos
    see finely enough, found on a coarse grid first."""
    coarse = 0.02
    span = MAX_FLOOR_SIDE_M / 2
    t_coarse = _tex_to_floor((-span, span), coarse)
    n = int(2 * span / coarse)
    seen = np.zeros((n, n), bool)
    for ph in photos:
        hmat = ph.detection.homography @ t_coarse  # type: ignore[union-attr]
        wgt = _photo_weight(hmat, (n, n), ph.image.shape, res / max_m_per_px * coarse / res)  # type: ignore[union-attr]
        seen |= wgt > 0
    if not seen.any():
        raise UserError(
            "the photos see no floor finely enough (move closer, or raise --max-m-per-px)"
        )
    rr, cc = np.nonzero(seen)
    x0, x1 = -span + cc.min() * coarse, -span + (cc.max() + 1) * coarse
    y0, y1 = span - (rr.max() + 1) * coarse, span - rr.min() * coarse
    w, h = int(math.ceil((x1 - x0) / res)), int(math.ceil((y1 - y0) / res))
    origin = (x0, y1)
    t = _tex_to_floor(origin, res)
    acc = np.zeros((h, w, 3), np.float32)
    wsum = np.zeros((h, w), np.float32)
    weights = []
    for ph in photos:
        hmat = ph.detection.homography @ t  # type: ignore[union-attr]
        wgt = _photo_weight(hmat, (w, h), ph.image.shape, res / max_m_per_px)  # type: ignore[union-attr]
        warped = cv2.warpPerspective(
            ph.image, hmat, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0),
        )  # fmt: skip
        acc += warped.astype(np.float32) * wgt[..., None]
        wsum += wgt
        ph.coverage_m2 = float((wgt > 0).sum()) * res * res
        weights.append(wgt)
    covered = wsum > 0
    img = np.zeros((h, w, 3), np.uint8)
    img[covered] = np.clip(acc[covered] / wsum[covered, None] + 0.5, 0, 255).astype(np.uint8)
    return img, covered, origin, weights


# -- the tape ---------------------------------------------------------------------------------


@dataclass
class Tape:
    """The traced tape: centreline points (texel px), closed or not, colour (RGB), width (m)."""

    points_px: np.ndarray
    closed: bool
    rgb: tuple[int, int, int]
    width_m: float
    mode: str
    mask: np.ndarray = field(repr=False)
    background: np.ndarray = field(repr=False)


def parse_tape_color(text: str) -> str | tuple[int, int, int]:
    """``--tape-color``: auto, dark, light or #RRGGBB."""
    t = text.strip().lower()
    if t in TAPE_COLORS:
        return t
    m = re.fullmatch(r"#?([0-9a-f]{6})", t)
    if not m:
        raise UserError(f"--tape-color {text}: expected auto, dark, light or #RRGGBB")
    v = m[1]
    return (int(v[0:2], 16), int(v[2:4], 16), int(v[4:6], 16))


def _responses(
    img: np.ndarray, valid: np.ndarray, width_px: float, want: str | tuple[int, int, int]
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per candidate tape colour: the response (how tape-like a texel is, 0..) and the floor
    without the tape (BGR float) for painting it out."""
    k = int(2 * round(1.5 * width_px) + 1)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    f = img.astype(np.float32)
    lab = cv2.cvtColor(f / 255.0, cv2.COLOR_BGR2LAB)
    light = lab[..., 0]
    out = {}
    if want in ("auto", "dark"):
        bg = cv2.morphologyEx(f, cv2.MORPH_CLOSE, disc)
        r = cv2.morphologyEx(light, cv2.MORPH_CLOSE, disc) - light
        out["dark"] = (r * valid, bg)
    if want in ("auto", "light"):
        bg = cv2.morphologyEx(f, cv2.MORPH_OPEN, disc)
        r = light - cv2.morphologyEx(light, cv2.MORPH_OPEN, disc)
        out["light"] = (r * valid, bg)
    if isinstance(want, tuple) or want == "auto":
        # Chroma against the local floor: the floor's colour from a wide median (the tape is
        # too thin to move it).
        small = cv2.resize(img, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
        kk = int(2 * round(2.5 * width_px / 4) + 1) | 1
        bg_small = cv2.medianBlur(small, max(kk, 3))
        bg = cv2.resize(bg_small, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR)
        bg_lab = cv2.cvtColor(bg.astype(np.float32) / 255.0, cv2.COLOR_BGR2LAB)
        if isinstance(want, tuple):
            target = np.array([[list(want[::-1])]], np.float32) / 255.0
            t_lab = cv2.cvtColor(target, cv2.COLOR_BGR2LAB)[0, 0]
            d_t = np.linalg.norm(lab - t_lab, axis=2)
            d_bg = np.linalg.norm(bg_lab - t_lab, axis=2)
            r = np.clip(d_bg - d_t, 0, None)  # nearer the asked colour than the floor is
            out["#" + "".join(f"{v:02x}" for v in want)] = (r * valid, bg.astype(np.float32))
        else:
            r = np.linalg.norm(lab[..., 1:] - bg_lab[..., 1:], axis=2)
            out["colour"] = (r * valid, bg.astype(np.float32))
    return out


def _largest_line(resp: np.ndarray, width_px: float) -> tuple[np.ndarray, float, float]:
    """The largest connected blob of strong response: its mask, its length estimate (px) and
    the response level the tape has (its median)."""
    pos = resp[resp > 0]
    if pos.size < 10:
        return np.zeros(resp.shape, bool), 0.0, 0.0
    hi = float(np.percentile(pos, 99.5))
    thr = max(0.35 * hi, 4.0)
    mask = (resp > thr).astype(np.uint8)
    small = max(int(width_px * 0.3), 1)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((small, small), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return np.zeros(resp.shape, bool), 0.0, 0.0
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    comp = lab == best
    length = float(stats[best, cv2.CC_STAT_AREA]) / max(width_px, 1.0)
    return comp, length, float(np.median(resp[comp]))


def _bilinear(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``img`` sampled at (N, 2) (col, row) points; 0 outside."""
    m = cv2.remap(
        img, pts[:, 0].astype(np.float32).reshape(1, -1), pts[:, 1].astype(np.float32).reshape(1, -1),
        cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0,
    )  # fmt: skip
    return m.ravel()


def _walk(
    soft: np.ndarray, start: np.ndarray, d0: np.ndarray, width_px: float, step: float,
    max_gap_px: float, close: bool, max_steps: int,
) -> tuple[list[np.ndarray], bool]:  # fmt: skip
    """Follow the tape from ``start`` along ``d0``: each step moves ``step`` px ahead and snaps
    to the centroid of the tape's cross-section there. Past a crossing or a blob (much more
    tape than one width) it goes on straight; across a gap up to ``max_gap_px`` too."""
    half = 2.0 * width_px
    ts = np.arange(-half, half + 0.25, 0.5)
    expect = width_px / 0.5  # samples per cross-section that a tape fills
    p, d = start.astype(np.float64), d0 / np.linalg.norm(d0)
    pts = [p.copy()]
    gap = 0.0
    turn = 0.0  # rad per step, kept through a crossing
    travelled = 0.0
    d1 = d.copy()  # the heading at the first snapped point
    for _ in range(max_steps):
        c, s = math.cos(turn), math.sin(turn)
        d_pred = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
        q = p + step * d_pred
        nrm = np.array([-d_pred[1], d_pred[0]])
        prof = _bilinear(soft, q[None, :] + ts[:, None] * nrm[None, :])
        mass = float(prof.sum())
        travelled += step
        if mass < 0.4 * expect or mass > 1.8 * expect:
            gap += step
            if mass < 0.4 * expect and gap > max_gap_px:
                break
            p, d = q, d_pred
            if mass > 1.8 * expect:  # a crossing: straight through, no correction
                pts.append(p.copy())
            continue
        offset = float((prof * ts).sum() / mass)
        q = q + offset * nrm
        d_new = (q - p) / np.linalg.norm(q - p)
        ang = math.atan2(d[0] * d_new[1] - d[1] * d_new[0], float(d @ d_new))
        turn = 0.7 * turn + 0.3 * ang if gap == 0 else turn
        gap = 0.0
        p, d = q, d_new
        pts.append(p.copy())
        # Closed when it comes back to its first snapped point, heading the same way.
        far = travelled > 20 * width_px + 10 * step and len(pts) > 20
        back = far and np.linalg.norm(p - pts[1]) < 2.0 * step and float(d @ d1) > 0.5
        if close and back:
            pts.pop()
            return pts[1:], True
        if len(pts) == 2:
            d1 = d.copy()
    return pts, False


def trace_tape(
    img: np.ndarray,
    valid: np.ndarray,
    res: float,
    keep_out: np.ndarray | None,
    color: str | tuple[int, int, int] = "auto",
    width_m: float | None = None,
    max_gap_m: float = 0.12,
) -> Tape:
    """Find and trace the tape in a top-down image (``res`` m/px). ``keep_out`` masks texels
    (the marker) that are not tape."""
    guess_px = (width_m or 0.02) / res
    inner = cv2.erode(valid.astype(np.uint8), np.ones((int(3 * guess_px) | 1,) * 2, np.uint8)) > 0
    if keep_out is not None:
        inner &= ~keep_out
    cands = _responses(img, inner.astype(np.float32), guess_px, color)
    found = []
    for mode, (resp, bg) in cands.items():
        comp, length, level = _largest_line(resp, guess_px)
        found.append((length, mode, comp, level, resp, bg))
    # Longest first; a lightness stroke before a hue one of about its length (dark tape on a
    # brown floor differs in both; the lightness response is the sharper, full resolution).
    found.sort(key=lambda f: -f[0] * (1.0 if f[1] in ("dark", "light") else 0.7))
    tried = []
    for length, mode, comp, level, resp, bg in found:
        if length * res < 0.3:
            tried.append(f"{mode}: longest stroke {length * res:.2f} m")
            continue
        tape, coverage = _trace(img, comp, level, resp, bg, mode, res, width_m, max_gap_m)
        if coverage >= MIN_COVERAGE:
            return tape
        # A grid (tile grout, floorboard seams) or several strokes: not one tape line.
        tried.append(f"{mode}: a {length * res:.1f} m network, {100 * coverage:.0f} % of it on "
                     "one line")  # fmt: skip
    raise UserError(
        f"no tape line found in the photos ({'; '.join(tried)}); give --tape-color "
        "dark|light|#RRGGBB (the tape's colour), or photograph the tape from closer"
    )


#: The traced line must run through this fraction of its stroke's texels: a grid of floor lines
#: (grout, seams) or several strokes joined fail, and the next candidate colour is tried.
MIN_COVERAGE: Final = 0.8


def _trace(
    img: np.ndarray, comp: np.ndarray, level: float, resp: np.ndarray, bg: np.ndarray,
    mode: str, res: float, width_m: float | None, max_gap_m: float,
) -> tuple[Tape, float]:  # fmt: skip
    """Trace one candidate stroke; the tape and the fraction of the stroke the trace covers."""
    # Width: twice the distance from the stroke's middle to its edge (the 80th percentile,
    # above the thin ends, below the crossings).
    dt = cv2.distanceTransform(comp.astype(np.uint8), cv2.DIST_L2, 5)
    measured_px = 2.0 * float(np.percentile(dt[comp], 80)) + 1.0
    width_px = width_m / res if width_m else measured_px
    # A soft response, 1 inside the tape, ramping over its edges: the cross-section centroid is
    # then the tape's middle to a fraction of a texel.
    near = cv2.dilate(comp.astype(np.uint8), np.ones((int(width_px) | 1,) * 2, np.uint8)) > 0
    soft = np.clip(resp / max(level, 1e-6), 0.0, 1.0).astype(np.float32) * near
    rows, cols = np.nonzero(comp)
    # Start at the stroke's topmost texel (no crossing is that high), half a width down.
    k = int(np.argmin(rows))
    start = np.array([float(cols[k]), rows[k] + width_px / 2])
    sel = np.hypot(cols - start[0], rows - start[1]) < 4 * width_px
    pts_local = np.stack([cols[sel], rows[sel]], axis=1).astype(np.float64)
    pts_local -= pts_local.mean(axis=0)
    _, _, vt = np.linalg.svd(pts_local, full_matrices=False)
    d0 = vt[0]
    step = max(0.01 / res, 2.0)
    # No walk is longer than the stroke (its area over its width), with room for crossings.
    max_steps = int(1.5 * len(rows) / max(width_px, 1.0) / step) + 50
    fwd, closed = _walk(soft, start, d0, width_px, step, max_gap_m / res, True, max_steps)
    if closed:
        pts = np.array(fwd)
    else:
        # The other way round; it may close the loop where the first walk lost the tape.
        back, closed = _walk(soft, start, -d0, width_px, step, max_gap_m / res, True, max_steps)
        pts = np.array(back[::-1] if closed else back[::-1][:-1] + fwd)
    traced = np.zeros(comp.shape, np.uint8)
    poly = np.round(pts * 16).astype(np.int32)
    cv2.polylines(traced, [poly], closed, 1, int(2 * width_px) + 3, cv2.LINE_8, 4)
    coverage = float((traced[comp] > 0).mean())
    on = (soft > 0.8) & comp
    bgr = np.median(img[on], axis=0) if on.any() else np.array([20, 20, 20])
    tape = Tape(
        points_px=pts,
        closed=closed,
        rgb=(int(bgr[2]), int(bgr[1]), int(bgr[0])),
        width_m=float(np.clip(width_px * res, 0.005, 0.1)),
        mode=mode,
        mask=near & (soft > 0.05) & (traced > 0),
        background=bg,
    )
    return tape, coverage


def smooth_resample(pts: np.ndarray, closed: bool, sigma: float, spacing: float) -> np.ndarray:
    """A polyline (N, 2) smoothed with a Gaussian of ``sigma`` (same units, along its arc) and
    resampled every ``spacing``."""
    seg = np.diff(np.vstack([pts, pts[:1]]) if closed else pts, axis=0)
    length = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    total = length[-1]
    ref = np.vstack([pts, pts[:1]]) if closed else pts
    n_fine = max(int(total / (sigma / 4)), 8)
    s = np.linspace(0, total, n_fine, endpoint=not closed)
    fine = np.stack([np.interp(s, length, ref[:, k]) for k in (0, 1)], axis=1)
    ds = total / (n_fine if closed else n_fine - 1)
    half = int(math.ceil(3 * sigma / ds))
    kern = np.exp(-0.5 * (np.arange(-half, half + 1) * ds / sigma) ** 2)
    kern /= kern.sum()
    if closed:
        padded = np.vstack([fine[-half:], fine, fine[:half]]) if half else fine
    else:
        padded = np.vstack([np.repeat(fine[:1], half, 0), fine, np.repeat(fine[-1:], half, 0)])
    sm = np.stack([np.convolve(padded[:, k], kern, mode="valid") for k in (0, 1)], axis=1)
    if not closed:  # keep the ends where they are: the smoothing would pull them inwards
        sm[0], sm[-1] = fine[0], fine[-1]
    seg = np.diff(np.vstack([sm, sm[:1]]) if closed else sm, axis=0)
    length = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    total = length[-1]
    n = max(int(round(total / spacing)), 3 if closed else 2)
    s = np.linspace(0, total, n, endpoint=not closed)
    ref = np.vstack([sm, sm[:1]]) if closed else sm
    return np.stack([np.interp(s, length, ref[:, k]) for k in (0, 1)], axis=1)


# -- the whole job ----------------------------------------------------------------------------


@dataclass
class Reconstruction:
    """The result of :func:`world_from_photos`: what was written, and what each photo gave."""

    world_yaml: Path
    floor_png: Path
    check_png: Path
    photos: list[PhotoResult]
    floor_size_m: tuple[float, float]
    marker_xy: tuple[float, float]  # the marker's centre in the world frame, m
    waypoints: np.ndarray
    closed: bool
    tape_mode: str
    tape_rgb: tuple[int, int, int]
    tape_width_m: float
    line_length_m: float
    seconds: float

    @property
    def used(self) -> list[PhotoResult]:
        return [p for p in self.photos if p.status == "used"]

    def summary(self) -> dict[str, Any]:
        return {
            "world": str(self.world_yaml),
            "floor_size_m": list(self.floor_size_m),
            "marker_xy_m": list(self.marker_xy),
            "line": {
                "closed": self.closed,
                "length_m": round(self.line_length_m, 3),
                "waypoints": len(self.waypoints),
                "tape": self.tape_mode,
                "color_rgb": list(self.tape_rgb),
                "width_m": round(self.tape_width_m, 4),
            },
            "photos": [
                {
                    "name": p.name,
                    "status": p.status,
                    "reason": p.reason,
                    "marker_id": p.marker_id,
                    "coverage_m2": round(p.coverage_m2, 3),
                }
                for p in self.photos
            ],  # fmt: skip
            "counts": {
                s: sum(p.status == s for p in self.photos)
                for s in ("used", "no_marker", "other_marker", "unreadable")
            },  # fmt: skip
            "seconds": round(self.seconds, 2),
        }


def world_from_photos(
    photos: list[str | Path],
    marker: MarkerSpec,
    out: str | Path,
    *,
    name: str | None = None,
    tape_color: str | tuple[int, int, int] = "auto",
    tape_width_m: float | None = None,
    line: Literal["auto", "closed", "open"] = "auto",
    reverse: bool = False,
    resolution: float = DEFAULT_RESOLUTION,
    spacing: float = DEFAULT_SPACING,
    max_m_per_px: float = DEFAULT_MAX_M_PER_PX,
    margin: float = 0.5,
) -> Reconstruction:
    """Photos of a floor with ``marker`` on it -> ``out``/world.yaml, floor.png, check.png and
    report.json. UserError when no photo is usable or no tape is found."""
    t0 = time.perf_counter()
    out = Path(out)
    files = list_photos(photos)
    results: list[PhotoResult] = []
    for f in files:
        img = _read_photo(f)
        if img is None:
            results.append(PhotoResult(f.name, "unreadable", "not an image OpenCV can read"))
            continue
        dets = detect_markers(img, marker)
        if not dets:
            results.append(PhotoResult(f.name, "no_marker", f"no {marker.describe()} found"))
            continue
        results.append(PhotoResult(f.name, "used", image=img, detection=dets[0],
                                   marker_id=dets[0].marker_id))  # fmt: skip
        results[-1].reason = ",".join(str(d.marker_id) for d in dets)  # resolved below
    # Several ArUco ids may show; the one most photos see is the floor's reference.
    if marker.kind == "aruco" and marker.marker_id is None:
        seen: dict[int, int] = {}
        for r in results:
            if r.status == "used":
                for i in r.reason.split(","):
                    seen[int(i)] = seen.get(int(i), 0) + 1
        chosen = max(sorted(seen), key=lambda i: seen[i]) if seen else None
        for r in results:
            if r.status != "used":
                continue
            ids = [int(i) for i in r.reason.split(",")]
            if chosen in ids:
                dets = detect_markers(
                    r.image, MarkerSpec(**{**marker.__dict__, "marker_id": chosen})
                )  # type: ignore[arg-type]
                r.detection, r.marker_id = dets[0], chosen
            else:
                r.status, r.marker_id = "other_marker", ids[0]
                r.image = r.detection = None
                r.reason = f"marker id {ids} but the others show id {chosen}"
    for r in results:
        if r.status == "used":
            r.reason = ""
    used = [r for r in results if r.status == "used"]
    if not used:
        detail = "; ".join(f"{r.name}: {r.reason}" for r in results[:10])
        raise UserError(
            f"no usable photo: the marker ({marker.describe()}) was found in none of "
            f"{len(results)} photos ({detail})"
        )
    texture, covered, origin, weights = stitch(used, resolution, max_m_per_px)
    t_floor = _tex_to_floor(origin, resolution)
    keep_out = np.zeros(covered.shape, np.uint8)
    box = _apply(np.linalg.inv(t_floor), marker_outline(marker))
    cv2.fillPoly(keep_out, [np.round(box).astype(np.int32)], 1)
    tape = trace_tape(texture, covered, resolution, keep_out > 0, tape_color, tape_width_m)
    closed = tape.closed if line == "auto" else line == "closed"
    pts = tape.points_px
    if line == "open" and tape.closed:
        pts = np.vstack([pts, pts[:1]])
    # The floor: the line's extent and ``margin`` around it, within what the photos cover.
    pad = margin / resolution
    ys, xs = np.nonzero(covered)
    c0 = int(max(math.floor(pts[:, 0].min() - pad), xs.min()))
    c1 = int(min(math.ceil(pts[:, 0].max() + pad), xs.max() + 1))
    r0 = int(max(math.floor(pts[:, 1].min() - pad), ys.min()))
    r1 = int(min(math.ceil(pts[:, 1].max() + pad), ys.max() + 1))
    texture, covered = texture[r0:r1, c0:c1], covered[r0:r1, c0:c1]
    tape.mask, tape.background = tape.mask[r0:r1, c0:c1], tape.background[r0:r1, c0:c1]
    pts = pts - np.array([c0, r0])
    origin = (origin[0] + c0 * resolution, origin[1] - r0 * resolution)
    h_px, w_px = texture.shape[:2]
    size = (w_px * resolution, h_px * resolution)
    # Texel -> world: the floor's centre is the world's origin.
    to_world = np.array([[resolution, 0.0, -size[0] / 2], [0.0, -resolution, size[1] / 2]])
    xy = pts @ to_world[:, :2].T + to_world[:, 2]
    wp = smooth_resample(xy, closed, sigma=0.015, spacing=spacing)
    if closed:
        area = 0.5 * float(
            np.sum(wp[:, 0] * np.roll(wp[:, 1], -1) - np.roll(wp[:, 0], -1) * wp[:, 1])
        )
        if area < 0:  # counter-clockwise from above, unless --reverse
            wp = wp[::-1]
    if reverse:
        wp = wp[::-1]
    from edgedrive.sim.world import MAX_WAYPOINTS

    if len(wp) > MAX_WAYPOINTS:
        raise UserError(
            f"the traced line is {len(wp) * spacing:.0f} m long: {len(wp)} waypoints at "
            f"--spacing {spacing:g} m, more than {MAX_WAYPOINTS}; give a larger --spacing"
        )
    # Inside the floor, as the world format requires (smoothing may touch its edge).
    hx, hy = size[0] / 2 - 1e-6, size[1] / 2 - 1e-6
    wp = np.column_stack([np.clip(wp[:, 0], -hx, hx), np.clip(wp[:, 1], -hy, hy)])
    # marker frame -> world is a shift: world = marker - (floor centre in the marker frame)
    centre = (origin[0] + size[0] / 2, origin[1] - size[1] / 2)
    marker_xy = (-centre[0], -centre[1])

    # The floor image: uncovered texels get the floor's median colour; the tape is painted
    # out (the simulator draws the traced line over it).
    floor_bgr = np.median(texture[covered & ~tape.mask], axis=0)
    painted = texture.copy()
    painted[~covered] = np.round(floor_bgr).astype(np.uint8)
    m = tape.mask & covered
    painted[m] = np.clip(tape.background[m] + 0.5, 0, 255).astype(np.uint8)

    out.mkdir(parents=True, exist_ok=True)
    floor_png = out / "floor.png"
    if not cv2.imwrite(str(floor_png), painted):
        raise UserError(f"{floor_png}: could not write the floor image")
    length = float(np.sum(np.hypot(*np.diff(np.vstack([wp, wp[:1]]) if closed else wp, axis=0).T)))
    world_name = name or out.name or "my_floor"
    world = {
        "name": world_name,
        "description": (
            f"A real floor from {len(used)} photos (edgedrive world from-photos); the marker "
            f"({marker.describe()}) lay at ({marker_xy[0]:.3f}, {marker_xy[1]:.3f}) m."
        ),
        "floor": {
            "size": [round(size[0], 6), round(size[1], 6)],
            "color": [int(floor_bgr[2]), int(floor_bgr[1]), int(floor_bgr[0])],
            "image": floor_png.name,
            "image_resolution": resolution,
        },
        "line": {
            "closed": bool(closed),
            "width": round(tape.width_m, 4),
            "color": list(tape.rgb),
            "waypoints": [[round(float(x), 4), round(float(y), 4)] for x, y in wp],
        },
        "start": {"s": 0.0},
    }
    import yaml

    world_yaml = out / "world.yaml"
    world_yaml.write_text(
        "# " + world["description"] + "\n" + yaml.safe_dump(world, sort_keys=False, width=100)
    )
    # Validated as every consumer will read it: a world that does not load is a bug here.
    from edgedrive.sim.world import load_world

    load_world(world_yaml)
    rec = Reconstruction(
        world_yaml=world_yaml,
        floor_png=floor_png,
        check_png=out / "check.png",
        photos=results,
        floor_size_m=size,
        marker_xy=marker_xy,
        waypoints=wp,
        closed=bool(closed),
        tape_mode=tape.mode,
        tape_rgb=tape.rgb,
        tape_width_m=tape.width_m,
        line_length_m=length,
        seconds=0.0,
    )
    check = check_picture(rec, texture, covered, origin, resolution, marker)
    cv2.imwrite(str(rec.check_png), check)
    rec.seconds = time.perf_counter() - t0
    (out / "report.json").write_text(json.dumps(rec.summary(), indent=2))
    return rec


def check_picture(
    rec: Reconstruction,
    texture: np.ndarray,
    covered: np.ndarray,
    origin: tuple[float, float],
    res: float,
    marker: MarkerSpec,
    width_px: int = 1200,
) -> np.ndarray:
    """The picture to check the result by: the stitched floor from above with the traced line
    (green) and the marker (red) on it, then each used photo with the line projected into it."""
    sx, sy = rec.floor_size_m
    scale = min(width_px / texture.shape[1], 1.0)
    top = cv2.resize(texture, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    top[cv2.resize(covered.astype(np.uint8), (top.shape[1], top.shape[0])) == 0] = (60, 60, 60)
    px_per_m = scale / res

    def world_px(xy: np.ndarray) -> np.ndarray:
        return np.stack([(xy[:, 0] + sx / 2) * px_per_m, (sy / 2 - xy[:, 1]) * px_per_m], axis=1)

    wp = rec.waypoints
    line = world_px(np.vstack([wp, wp[:1]]) if rec.closed else wp)
    cv2.polylines(
        top, [np.round(line * 16).astype(np.int32)], False, (0, 230, 0), 1, cv2.LINE_AA, 4
    )
    for p in world_px(wp)[:: max(len(wp) // 60, 1)]:
        cv2.circle(top, (int(p[0]), int(p[1])), 2, (0, 230, 0), -1)
    m_world = marker_square(marker) + rec.marker_xy
    cv2.polylines(top, [np.round(world_px(m_world)).astype(np.int32)], True, (0, 0, 255), 2)
    s0 = world_px(wp[:1])[0]
    cv2.putText(top, "start", (int(s0[0]) + 4, int(s0[1]) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (0, 230, 0), 1, cv2.LINE_AA)  # fmt: skip
    x1 = top.shape[1] - 10
    cv2.line(top, (int(x1 - px_per_m), 20), (x1, 20), (255, 255, 255), 3)
    cv2.putText(top, "1 m", (int(x1 - px_per_m), 40), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
    tiles = []
    thumb_w = top.shape[1] // 2 - 4
    for ph in rec.used:
        img = ph.image.copy()  # type: ignore[union-attr]
        # World -> marker frame -> photo.
        mk = (np.vstack([wp, wp[:1]]) if rec.closed else wp) - rec.marker_xy
        uv = _apply(ph.detection.homography, mk)  # type: ignore[union-attr]
        ok = np.isfinite(uv).all(axis=1) & (np.abs(uv) < 1e5).all(axis=1)
        lw = max(img.shape[1] // 400, 1)
        for a, b in zip(uv[:-1][ok[:-1] & ok[1:]], uv[1:][ok[:-1] & ok[1:]], strict=False):
            cv2.line(img, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)),
                     (0, 230, 0), lw, cv2.LINE_AA)  # fmt: skip
        mp = np.round(_apply(ph.detection.homography, marker_square(marker))).astype(np.int32)  # type: ignore[union-attr]
        cv2.polylines(img, [mp], True, (0, 0, 255), lw + 1)
        f = thumb_w / img.shape[1]
        t = cv2.resize(img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
        cv2.putText(
            t, ph.name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA
        )
        tiles.append(t)
    rows = [top]
    for i in range(0, len(tiles), 2):
        pair = tiles[i : i + 2]
        hmax = max(t.shape[0] for t in pair)
        row = np.full((hmax + 8, top.shape[1], 3), 255, np.uint8)
        x = 0
        for t in pair:
            row[4 : 4 + t.shape[0], x + 2 : x + 2 + t.shape[1]] = t
            x += t.shape[1] + 6
        rows.append(row)
    return np.vstack(rows)


# -- synthetic photos (tests, benchmarks, trying the verb without a floor) ---------------------


def marker_distractors(spec: MarkerSpec, center: tuple[float, float]) -> list[dict[str, Any]]:
    """An ArUco marker as world patches (a white quiet zone, then its black cells, one patch
    per run of black cells in a row), axis-aligned at ``center`` (m): a marker on a simulated
    floor, for photos that the simulator renders."""
    if spec.kind != "aruco":
        raise ValueError("marker_distractors draws ArUco markers")
    cells = _marker_cells(spec)
    cell = spec.size_m / cells.shape[0]
    n = cells.shape[0]
    quiet = spec.size_m + 2 * cell
    out: list[dict[str, Any]] = [
        {"type": "patch", "center": list(center), "size": [quiet, quiet], "color": [250, 250, 250]}
    ]
    for r in range(n):
        c = 0
        while c < n:
            if cells[r, c]:
                c1 = c
                while c1 + 1 < n and cells[r, c1 + 1]:
                    c1 += 1
                x = center[0] + ((c + c1) / 2 - (n - 1) / 2) * cell
                y = center[1] - (r - (n - 1) / 2) * cell
                out.append({"type": "patch", "center": [x, y], "size": [(c1 - c + 1) * cell, cell],
                            "color": [15, 15, 15]})  # fmt: skip
                c = c1 + 1
            else:
                c += 1
    return out


def floor_with_marker(
    size_m: tuple[float, float], res: float, spec: MarkerSpec, center: tuple[float, float],
    texture: str = "wood", rgb: tuple[int, int, int] = (190, 150, 110), seed: int = 0,
) -> np.ndarray:  # fmt: skip
    """A procedural floor image (BGR uint8, texel (col, row) at x = -sx/2 + col * res,
    y = sy/2 - row * res) with the marker (ArUco or checkerboard) printed on it, axis-aligned
    at ``center`` (m).

    The marker's edges are area-sampled (8 x 8 per texel), so it is its size to a fraction of
    a texel: drawn as world patches it would grow by the rasterizer's boundary (~0.7 texel a
    side), a scale error that a reconstruction test would measure instead of its own."""
    from edgedrive.sim.textures import FloorTexture, make_floor

    w, h = int(round(size_m[0] / res)), int(round(size_m[1] / res))
    tex = make_floor(FloorTexture(texture), rgb, (w, h), res, np.random.default_rng(seed))
    img = np.clip(tex * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if spec.kind == "aruco":
        cells = _marker_cells(spec)
        cell = spec.size_m / cells.shape[0]
    else:  # the board's squares, the top-left one dark (as detect_markers expects)
        cols, rows = spec.corners
        cells = (np.add.outer(np.arange(rows + 1), np.arange(cols + 1)) % 2) == 0
        cell = spec.size_m
    n_r, n = cells.shape
    half_x, half_y = n * cell / 2 + cell, n_r * cell / 2 + cell  # a quiet zone of one cell
    c0 = int(math.floor((center[0] - half_x + size_m[0] / 2) / res)) - 1
    c1 = int(math.ceil((center[0] + half_x + size_m[0] / 2) / res)) + 2
    r0 = int(math.floor((size_m[1] / 2 - center[1] - half_y) / res)) - 1
    r1 = int(math.ceil((size_m[1] / 2 - center[1] + half_y) / res)) + 2
    ss = 8
    sub = (np.arange(ss) + 0.5) / ss - 0.5  # sub-texel offsets around each texel's centre
    cc = (np.arange(c0, c1)[:, None] + sub[None, :]).ravel()
    rr = (np.arange(r0, r1)[:, None] + sub[None, :]).ravel()
    x = -size_m[0] / 2 + cc * res - center[0]
    y = size_m[1] / 2 - rr * res - center[1]
    ix = np.floor((x + n * cell / 2) / cell).astype(int)
    iy = np.floor((n_r * cell / 2 - y) / cell).astype(int)
    inside_x, inside_y = (ix >= 0) & (ix < n), (iy >= 0) & (iy < n_r)
    quiet_x, quiet_y = np.abs(x) <= half_x, np.abs(y) <= half_y
    black = cells[np.clip(iy, 0, n_r - 1)[:, None], np.clip(ix, 0, n - 1)[None, :]]
    black &= inside_y[:, None] & inside_x[None, :]
    white = quiet_y[:, None] & quiet_x[None, :] & ~black

    def pool(a: np.ndarray) -> np.ndarray:
        return a.reshape(r1 - r0, ss, c1 - c0, ss).mean(axis=(1, 3))

    k_black, k_white = pool(black.astype(np.float32)), pool(white.astype(np.float32))
    roi = img[r0:r1, c0:c1].astype(np.float32)
    roi = roi * (1 - k_black - k_white)[..., None] + 15.0 * k_black[..., None]
    roi += 250.0 * k_white[..., None]
    img[r0:r1, c0:c1] = np.clip(roi + 0.5, 0, 255).astype(np.uint8)
    return img


def _marker_cells(spec: MarkerSpec) -> np.ndarray:
    """The marker's cells, border included (True = black), row 0 at its top."""
    d = _aruco_dict(spec.dictionary)
    n = d.markerSize + 2
    img = cv2.aruco.generateImageMarker(d, spec.marker_id or 0, n * 10, borderBits=1)
    return img[5::10, 5::10] < 128


def render_photo(
    world: Any, pose: tuple[float, float, float], height_m: float, pitch_deg: float,
    size: tuple[int, int] = (1280, 960), fx: float = 1000.0, seed: int = 0,
) -> np.ndarray:  # fmt: skip
    """A pinhole photo (BGR) of a world's floor, taken from (x, y, yaw) at ``height_m`` looking
    down by ``pitch_deg``, under nominal light, with the simulator's renderer."""
    from edgedrive.camera import Camera, CameraSpec
    from edgedrive.sim.conditions import get_condition, sample
    from edgedrive.sim.render import Renderer, Scene

    rng = np.random.default_rng(seed)
    cam = CameraSpec(name="phone", width=size[0], height=size[1], fx=fx, fy=fx,
                     height_m=height_m, pitch_deg=pitch_deg)  # fmt: skip
    scene = Scene(world, sample("nominal", get_condition("nominal"), rng), rng, resolution=0.002)
    return Renderer(Camera(cam), scene, rng).render(pose)


def write_marker_png(
    path: str | Path, size_m: float, marker_id: int = 0, dictionary: str = "4x4_50", dpi: int = 300
) -> int:
    """An ArUco marker to print: its black square ``size_m`` wide at ``dpi`` (stored in the
    PNG, so a printer at 100 % keeps the size), a white quiet zone, and a caption. Returns the
    black square's side in px."""
    from PIL import Image

    d = _aruco_dict(dictionary)
    if not 0 <= marker_id < d.bytesList.shape[0]:
        raise UserError(f"--id {marker_id}: {dictionary} has ids 0 to {d.bytesList.shape[0] - 1}")
    side = int(round(size_m / 0.0254 * dpi))
    cell = side / (d.markerSize + 2)
    mk = cv2.aruco.generateImageMarker(d, marker_id, side, borderBits=1)
    quiet = int(math.ceil(1.5 * cell))
    caption = int(0.4 * dpi)
    page = np.full((side + 2 * quiet + caption, side + 2 * quiet), 255, np.uint8)
    page[quiet : quiet + side, quiet : quiet + side] = mk
    text = f"ArUco {dictionary} id {marker_id}: black square {100 * size_m:g} cm - print at 100 %"
    scale = max(page.shape[1] / 1400, 0.4)
    cv2.putText(page, text, (quiet, side + 2 * quiet + caption // 2), cv2.FONT_HERSHEY_SIMPLEX,
                scale, 0, max(int(scale * 2), 1), cv2.LINE_AA)  # fmt: skip
    Image.fromarray(page).save(str(path), dpi=(dpi, dpi))
    return side
