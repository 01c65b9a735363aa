"""Calibration boards: a checkerboard or a ChArUco board, found in an image and drawn.

A board is given by its squares (``cols`` x ``rows``, counted as printed: a 9x6 checkerboard
has 8x5 inner corners, the points found), the side of a square in m and, for ChArUco, the side
of a marker in m and its ArUco dictionary. Board coordinates (m): x along the columns, y along
the rows, z = 0 on the board's face; a checkerboard's origin is its first inner corner, a
ChArUco board's its outer corner, as OpenCV gives them. A checkerboard must be seen whole; a
ChArUco board may be seen in part (its corners are identified by the markers), so it suits
wide lenses whose edges are the part worth measuring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from edgedrive.config import ConfigError

BoardKind = Literal["checkerboard", "charuco"]
#: The ArUco dictionaries accepted by name (``4x4_50`` is cv2.aruco.DICT_4X4_50).
DICTIONARIES = tuple(f"{b}x{b}_{n}" for b in (4, 5, 6, 7) for n in (50, 100, 250, 1000)) + (
    "aruco_original",
)
#: Fewest corners a ChArUco view needs to count (fewer cannot fix a homography well).
MIN_CHARUCO_CORNERS = 8


@dataclass(frozen=True)
class Detection:
    """The board in one image: ``image_points`` (N, 2) px, ``object_points`` (N, 3) m,
    ``ids`` (N,) the corner indices (row-major over the inner corners), ``complete`` when every
    corner was found."""

    image_points: np.ndarray
    object_points: np.ndarray
    ids: np.ndarray
    complete: bool


@dataclass(frozen=True)
class Board:
    """A calibration board; see the module docstring for its units and frame."""

    kind: BoardKind
    cols: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = "4x4_50"

    def __post_init__(self) -> None:
        if self.kind not in ("checkerboard", "charuco"):
            raise ConfigError(f"--board: {self.kind!r} is not checkerboard or charuco")
        if self.cols < 3 or self.rows < 3 or self.cols > 64 or self.rows > 64:
            raise ConfigError(
                f"--squares: {self.cols}x{self.rows}: a board has 3..64 squares each way "
                "(squares as printed, not inner corners)"
            )
        if not (0.001 <= self.square_m <= 1.0):
            raise ConfigError(f"--square: {self.square_m} m: a square's side is 0.001..1 m")
        if self.kind == "charuco":
            if not (0.0 < self.marker_m < self.square_m):
                raise ConfigError(
                    f"--marker: {self.marker_m} m: a ChArUco marker is smaller than its square "
                    f"({self.square_m} m); give --marker"
                )
            if self.dictionary.lower() not in DICTIONARIES:
                raise ConfigError(
                    f"--dictionary: {self.dictionary!r} is not one of {', '.join(DICTIONARIES)}"
                )
            n_markers = (self.cols * self.rows) // 2
            size = 1000 if self.dictionary.endswith("original") else int(self.dictionary[4:])
            if n_markers > size:
                raise ConfigError(
                    f"--dictionary: {self.dictionary} holds {size} markers; a {self.cols}x"
                    f"{self.rows} ChArUco board needs {n_markers}"
                )

    @property
    def inner(self) -> tuple[int, int]:
        """Inner corners (columns, rows): the pattern size OpenCV's checkerboard finder takes."""
        return self.cols - 1, self.rows - 1

    @property
    def corner_count(self) -> int:
        return (self.cols - 1) * (self.rows - 1)

    @property
    def size_m(self) -> tuple[float, float]:
        """The printed squares' extent (width, height) in m."""
        return self.cols * self.square_m, self.rows * self.square_m

    @property
    def center(self) -> np.ndarray:
        """The board's centre in board coordinates (m)."""
        if self.kind == "checkerboard":
            return np.array([(self.cols - 2) / 2, (self.rows - 2) / 2, 0.0]) * self.square_m
        return np.array([self.cols / 2, self.rows / 2, 0.0]) * self.square_m

    def object_points(self) -> np.ndarray:
        """Every inner corner (N, 3) in m, row-major, in this board's frame."""
        nc, nr = self.inner
        j, i = np.meshgrid(np.arange(nc), np.arange(nr))
        pts = np.column_stack([j.ravel(), i.ravel(), np.zeros(nc * nr)]) * self.square_m
        if self.kind == "charuco":
            pts[:, :2] += self.square_m
        return pts.astype(np.float64)

    def describe(self) -> str:
        what = f"{self.kind} {self.cols}x{self.rows} squares of {self.square_m * 1000:g} mm"
        if self.kind == "charuco":
            what += f", markers {self.marker_m * 1000:g} mm ({self.dictionary})"
        return what

    # -- OpenCV objects -----------------------------------------------------------------

    def _aruco(self) -> tuple[object, object]:
        name = self.dictionary.upper()
        const = "DICT_ARUCO_ORIGINAL" if name == "ARUCO_ORIGINAL" else f"DICT_{name}"
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, const))
        board = cv2.aruco.CharucoBoard(
            (self.cols, self.rows), self.square_m, self.marker_m, dictionary
        )
        return board, dictionary

    def detect(self, gray: np.ndarray) -> Detection | None:
        """The board in a grey uint8 image, corners to sub-pixel accuracy; None if not found."""
        if self.kind == "checkerboard":
            # The classic finder is fast; the sector-based one finds boards it misses (blur,
            # strong perspective). Both are refined to the saddle point by cornerSubPix.
            flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            ok, corners = cv2.findChessboardCorners(gray, self.inner, flags=flags)
            if not ok or corners is None:
                flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
                ok, corners = cv2.findChessboardCornersSB(gray, self.inner, flags=flags)
            if not ok or corners is None:
                return None
            pts = _refine(gray, corners.reshape(-1, 2), self.inner)
            nc, nr = self.inner
            # The finder may start a row from either end: a mirrored grid, which no pose can
            # explain. The board's face as printed (x right, y down) is seen unmirrored.
            grid = pts.reshape(nr, nc, 2)
            a, b = grid[0, -1] - grid[0, 0], grid[-1, 0] - grid[0, 0]
            if a[0] * b[1] - a[1] * b[0] < 0:
                grid = grid[:, ::-1]
            pts = np.ascontiguousarray(grid.reshape(-1, 2))
            ids = np.arange(len(pts))
            return Detection(pts, self.object_points(), ids, True)
        board, _ = self._aruco()
        detector = cv2.aruco.CharucoDetector(board)
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
            return None
        ids = ids.ravel().astype(np.int64)
        pts = corners.reshape(-1, 2).astype(np.float64)
        # The window must stay inside the white margin around a marker: a wider one sees the
        # marker's edges (0.4 of the spacing: 0.55 px RMS against the detector's own 0.17).
        grid = np.full((self.corner_count, 2), np.nan)
        grid[ids] = pts
        margin = (self.square_m - self.marker_m) / (2 * self.square_m)
        pts = _refine(gray, pts, self.inner, grid=grid, fraction=0.8 * margin)
        obj = self.object_points()[ids]
        # All on one line (a row of the board) fixes nothing.
        centred = obj[:, :2] - obj[:, :2].mean(axis=0)
        if np.linalg.matrix_rank(centred, tol=1e-9) < 2:
            return None
        return Detection(pts, obj, ids, len(ids) == self.corner_count)

    def image(self, px_per_square: int = 100, margin_squares: float = 1.0) -> np.ndarray:
        """The board as a grey uint8 image to print (``px_per_square`` px a square, a white
        margin of ``margin_squares`` squares): print it at 100 % and measure a square."""
        s = int(px_per_square)
        margin = int(round(margin_squares * s))
        w, h = self.cols * s, self.rows * s
        if self.kind == "charuco":
            board, _ = self._aruco()
            try:
                face = board.generateImage((w, h), marginSize=0, borderBits=1)
            except cv2.error:
                # OpenCV rounds the marker's cells and refuses some sizes.
                raise ConfigError(
                    f"OpenCV cannot draw this ChArUco board at {s} px a square; try another"
                ) from None
        else:
            yy, xx = np.mgrid[0:h, 0:w]
            face = np.where(((yy // s) + (xx // s)) % 2 == 0, 0, 255).astype(np.uint8)
        out = np.full((h + 2 * margin, w + 2 * margin), 255, np.uint8)
        out[margin : margin + h, margin : margin + w] = face
        return out

    def image_to_board(self, px_per_square: int, margin_squares: float = 1.0) -> np.ndarray:
        """3x3 matrix from :meth:`image` pixels (u, v, 1) to board coordinates (x, y, 1) m."""
        s = self.square_m / px_per_square
        margin = round(margin_squares * px_per_square)
        # Pixel centres: pixel k covers [k, k+1) of the printed face, so its centre is k + 0.5.
        off = -margin + 0.5
        # Board origin: a checkerboard's first inner corner is one square in from the face.
        o = self.square_m if self.kind == "checkerboard" else 0.0
        return np.array([[s, 0.0, off * s - o], [0.0, s, off * s - o], [0.0, 0.0, 1.0]])


def _refine(
    gray: np.ndarray,
    pts: np.ndarray,
    inner: tuple[int, int],
    grid: np.ndarray | None = None,
    fraction: float = 0.4,
) -> np.ndarray:
    """Corners to the saddle point (cornerSubPix), in a window of 0.4 of the smallest spacing
    between grid neighbours (a wider one would reach the next corner)."""
    nc, nr = inner
    g = (pts if grid is None else grid).reshape(nr, nc, 2)
    dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
    near = np.concatenate([dx.ravel(), dy.ravel()])
    near = near[np.isfinite(near)]
    if not near.size:
        return pts.astype(np.float64)
    spacing = float(near.min())
    win = int(max(2, min(11, math.floor(fraction * spacing))))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.001)
    c = np.ascontiguousarray(pts.reshape(-1, 1, 2), np.float32)
    c = cv2.cornerSubPix(gray, c, (win, win), (-1, -1), crit)
    return c.reshape(-1, 2).astype(np.float64)


def parse_squares(text: str) -> tuple[int, int]:
    """``9x6`` -> (9, 6); ConfigError naming --squares otherwise."""
    parts = text.lower().replace("*", "x").split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ConfigError(f"--squares: {text!r} is not COLSxROWS (squares as printed, e.g. 9x6)")
    return int(parts[0]), int(parts[1])


def edge_width_px(gray: np.ndarray, points: np.ndarray) -> float:
    """How blurred the board is: the width (px) of its black-white edges, from the contrast
    over the strongest gradients inside the corners' hull. A sharp print in focus gives
    1-2 px; a Gaussian blur of sigma s adds about 2.5 s."""
    hull = cv2.convexHull(points.astype(np.float32)).reshape(-1, 2)
    x0, y0 = np.floor(hull.min(axis=0)).astype(int)
    x1, y1 = np.ceil(hull.max(axis=0)).astype(int) + 1
    h, w = gray.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    roi = gray[y0:y1, x0:x1].astype(np.float32)
    if roi.size < 16:
        return float("inf")
    mask = np.zeros(roi.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(hull - [x0, y0]).astype(np.int32), 1)
    inside = mask.astype(bool)
    gx = cv2.Sobel(roi, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(roi, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    mag = np.hypot(gx, gy)[inside]
    vals = roi[inside]
    if mag.size < 16:
        return float("inf")
    contrast = float(np.percentile(vals, 95) - np.percentile(vals, 5))
    peak = float(np.percentile(mag, 99))
    if contrast < 10 or peak <= 0:
        return float("inf")
    return contrast / peak
