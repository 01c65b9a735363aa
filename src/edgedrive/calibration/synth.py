"""Boards rendered through the simulator's camera model, lens distortion included.

For the tests and the benchmark: a board at a known pose is drawn through the pinhole
(``cv2.warpPerspective`` of the printed board, exact perspective) and bent by the same
:class:`~edgedrive.sim.render.LensWarp` the simulator's renderer uses, so that calibrating
the frames must give back the profile's intrinsics and distortion.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from edgedrive.calibration.boards import Board
from edgedrive.camera import Camera, distort_normalized
from edgedrive.sim.render import lens_warp, needs_lens_warp

#: Printed board resolution used for rendering (px a square).
_PX_PER_SQUARE = 60


def _rodrigues(rvec: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3, 1))[0]


def _scaled(camera: Camera, k: int) -> Camera:
    """The same camera sampled ``k`` times finer: pixel i of the fine image is centred at
    (i + 0.5) / k - 0.5 in the coarse one."""
    if k == 1:
        return camera
    s = camera.spec
    cx, cy = s.principal_point
    return Camera(
        s.model_copy(
            update=dict(
                width=s.width * k,
                height=s.height * k,
                fx=s.fx * k,
                fy=s.fy * k,
                cx=cx * k + (k - 1) / 2,
                cy=cy * k + (k - 1) / 2,
            )
        )
    )


def render_board(
    camera: Camera,
    board: Board,
    r_cam_board: np.ndarray,
    t_cam_board: np.ndarray,
    rng: np.random.Generator | None = None,
    background: int = 128,
    noise_std: float = 0.0,
    blur_sigma: float = 0.0,
    supersample: int = 2,
) -> np.ndarray:
    """A grey uint8 image of ``board`` at pose (R, t) (board coordinates -> the optical frame,
    m) through ``camera``'s lens, rendered ``supersample`` times finer and averaged down (a
    real sensor integrates over its pixel; point sampling aliases the edges). ``noise_std``
    in 0..255 units; ``blur_sigma`` px (a blurred frame)."""
    k = int(supersample)
    fine = _scaled(camera, k)
    img_board = board.image(_PX_PER_SQUARE)
    # Board image -> ideal pinhole pixels of the camera (or of the lens's canvas).
    geom = lens_warp(fine).pinhole if needs_lens_warp(fine.spec) else fine
    plane = np.column_stack([r_cam_board[:, 0], r_cam_board[:, 1], t_cam_board])
    hmat = geom.K @ plane @ board.image_to_board(_PX_PER_SQUARE)
    canvas = np.full((geom.height, geom.width), background, np.uint8)
    cv2.warpPerspective(
        img_board,
        hmat,
        (geom.width, geom.height),
        dst=canvas,
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_TRANSPARENT,
    )
    if needs_lens_warp(fine.spec):
        out = np.zeros((fine.height, fine.width), np.uint8)
        lens_warp(fine).apply(canvas, out, 0, fine.height)
    else:
        out = canvas
    if k > 1:
        out = cv2.resize(out, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    if blur_sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma)
    if noise_std > 0:
        rng = rng or np.random.default_rng(0)
        out = np.clip(out + rng.normal(0, noise_std, out.shape), 0, 255).astype(np.uint8)
    return out


def random_views(
    camera: Camera,
    board: Board,
    n: int,
    rng: np.random.Generator,
    fill: tuple[float, float] = (0.3, 0.6),
    max_tilt_deg: float = 40.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (R, t) spread over the image, distances and tilts, as a person waving
    a board would: each view's board covers ``fill`` of the image width and lies wholly in the
    image (every outer corner at least 4 px inside)."""
    w, h = camera.width, camera.height
    bw, bh = board.size_m
    corners = np.array([[0, 0, 0], [bw, 0, 0], [bw, bh, 0], [0, bh, 0]], np.float64)
    corners += _face_origin(board)
    views: list[tuple[np.ndarray, np.ndarray]] = []
    tries = 0
    while len(views) < n:
        tries += 1
        if tries > 200 * n:
            raise RuntimeError("cannot place the board in view: is it too large for the camera?")
        u = rng.uniform(0.15, 0.85) * w
        v = rng.uniform(0.15, 0.85) * h
        frac = rng.uniform(*fill)
        depth = camera.spec.fx * bw / (frac * w)
        ray = camera.undistort_pixels(np.array([[u, v]]))[0]
        if not np.isfinite(ray).all():
            continue
        xn = (ray - camera.K[:2, 2]) / np.diag(camera.K)[:2]
        centre = np.array([xn[0], xn[1], 1.0]) * depth
        tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        spin = math.radians(rng.uniform(-30, 30))
        r = _rodrigues([tilt[0], tilt[1], 0.0]) @ _rodrigues([0.0, 0.0, spin])
        t = centre - r @ board.center
        pts = corners @ r.T + t
        if (pts[:, 2] < 0.05).any():
            continue
        uv = _project_cam(camera, pts)
        if not np.isfinite(uv).all():
            continue
        if (uv[:, 0] < 4).any() or (uv[:, 0] > w - 5).any():
            continue
        if (uv[:, 1] < 4).any() or (uv[:, 1] > h - 5).any():
            continue
        views.append((r, t))
    return views


def _face_origin(board: Board) -> np.ndarray:
    """Where the printed face's outer corner lies in board coordinates."""
    if board.kind == "checkerboard":
        return np.array([-board.square_m, -board.square_m, 0.0])
    return np.zeros(3)


def _project_cam(camera: Camera, pts_cam: np.ndarray) -> np.ndarray:
    """Points in the optical frame (m) to pixels through the lens (NaN outside its view)."""
    z = pts_cam[:, 2]
    x, y = pts_cam[:, 0] / z, pts_cam[:, 1] / z
    far = np.hypot(x, y) > camera.max_radius
    xd, yd = distort_normalized(camera.spec, x, y)
    uv = np.column_stack(
        [xd * camera.K[0, 0] + camera.K[0, 2], yd * camera.K[1, 1] + camera.K[1, 2]]
    )
    uv[far] = np.nan
    return uv


def floor_board_pose(
    camera: Camera, board: Board, x_m: float, y_m: float, yaw_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The pose (board -> optical frame) of a board lying face up on the floor with its
    centre at (x_m, y_m) in the robot's base frame (robot at the origin) and its columns
    pointing to the robot's right turned by ``yaw_deg`` (left positive): the printed page's
    top away from the robot when ``yaw_deg`` is 0."""
    a = math.radians(yaw_deg - 90.0)
    x_b = np.array([math.cos(a), math.sin(a), 0.0])
    y_b = np.array([math.sin(a), -math.cos(a), 0.0])
    z_b = np.cross(x_b, y_b)  # into the floor: the face looks up
    r_world_board = np.stack([x_b, y_b, z_b], axis=1)
    t_world_board = np.array([x_m, y_m, 0.0]) - r_world_board @ board.center
    r_cw, t_cw = camera.world_to_camera((0.0, 0.0, 0.0))
    return r_cw @ r_world_board, r_cw @ t_world_board + t_cw
