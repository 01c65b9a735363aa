"""The camera's mount from one view of a board lying flat on the floor.

The board's plane is the floor, so its pose in the camera (``cv2.solvePnP`` on the corners,
undistorted through the profile's own lens model) gives the floor's normal and distance in the
optical frame: the camera's height (plus the board's thickness), its pitch and its roll, with
no need to know where the board lies. Its measured place (the centre's x, y in the robot's
base frame, REP 103, and its columns pointing to the robot's right) then gives the camera's
x, y and yaw. A square grid is symmetric under quarter turns and any board under half turns,
so the yaw is taken as the one of those nearest 0 (a camera that looks forward, within
45 degrees).

Angles follow :mod:`edgedrive.camera`: pitch down positive; roll about the optical axis,
positive with the camera's right side down; yaw left positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edgedrive.calibration.boards import Board, Detection
from edgedrive.camera import Camera, CameraSpec
from edgedrive.errors import UserError


@dataclass(frozen=True)
class Mount:
    """The measured mount: height (m), pitch, roll and yaw (deg), x, y (m, base frame), and
    the corners' RMS reprojection error (px) of the board's fitted pose."""

    height_m: float
    pitch_deg: float
    roll_deg: float
    yaw_deg: float
    x_m: float
    y_m: float
    rms_px: float
    corners: int

    def summary(self) -> str:
        return (
            f"height {self.height_m * 1000:.1f} mm, pitch {self.pitch_deg:.2f} deg, roll "
            f"{self.roll_deg:.2f} deg, yaw {self.yaw_deg:.2f} deg, x {self.x_m * 1000:.1f} mm, "
            f"y {self.y_m * 1000:.1f} mm (board fit RMS {self.rms_px:.3f} px, "
            f"{self.corners} corners)"
        )


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def solve_mount(
    camera: Camera,
    board: Board,
    det: Detection,
    board_x_m: float,
    board_y_m: float,
    board_yaw_deg: float = 0.0,
    thickness_m: float = 0.0,
) -> Mount:
    """The camera's mount from one detection of ``board`` on the floor (see the module
    docstring); ``camera`` carries the intrinsics and distortion (its mount is not used)."""
    und = camera.undistort_pixels(det.image_points)
    ok = np.isfinite(und).all(axis=1)
    if ok.sum() < 6:
        raise UserError("fewer than 6 board corners inside the lens model's field of view")
    obj = det.object_points[ok].astype(np.float64)
    img = und[ok].astype(np.float64)
    flag = cv2.SOLVEPNP_IPPE  # planar targets: the exact solution, then refined below
    good, rvec, tvec = cv2.solvePnP(obj, img, camera.K, None, flags=flag)
    if not good:
        raise UserError("the board's pose cannot be solved from its corners")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, camera.K, None, rvec, tvec)
    r = cv2.Rodrigues(rvec)[0]
    t = tvec.ravel()
    proj = cv2.projectPoints(obj, rvec, tvec, camera.K, None)[0].reshape(-1, 2)
    dist = camera.distort_pixels(proj)
    rms = float(np.sqrt(((dist - det.image_points[ok]) ** 2).sum(axis=1).mean()))
    # The floor's up direction in the optical frame: the board's normal, towards the camera.
    up = r[:, 2].copy()
    if np.dot(up, -t) < 0:
        up = -up
    height = float(np.dot(up, -t)) + thickness_m
    # For the model R_base_cam = Rz(yaw) M(pitch) Rz(roll): up_c = (-sin(roll) cos(pitch),
    # -cos(roll) cos(pitch), -sin(pitch)).
    pitch = math.asin(max(-1.0, min(1.0, -up[2])))
    roll = math.atan2(-up[0], -up[1])
    level = Camera(
        CameraSpec(
            width=camera.width,
            height=camera.height,
            fx=camera.spec.fx,
            fy=camera.spec.fy,
            height_m=max(height, 0.011),
            pitch_deg=min(max(math.degrees(pitch), -10.0), 89.0),
            roll_deg=min(max(math.degrees(roll), -45.0), 45.0),
        )
    ).R_base_cam  # optical -> the base frame turned by -yaw
    # The board's columns in the yaw-free frame; as laid, they point to the robot's right
    # turned by board_yaw_deg.
    cols = level @ r[:, 0]
    seen = math.atan2(cols[1], cols[0])
    laid = math.radians(board_yaw_deg - 90.0)
    step = math.pi / 2 if board.cols == board.rows else math.pi
    yaw = laid - seen
    yaw = (yaw + step / 2) % step - step / 2  # the turn of the board nearest a forward camera
    centre_c = r @ board.center + t  # camera -> board centre, optical frame
    centre_b = _rot_z(yaw) @ level @ centre_c
    x = board_x_m - float(centre_b[0])
    y = board_y_m - float(centre_b[1])
    return Mount(
        height_m=height,
        pitch_deg=math.degrees(pitch),
        roll_deg=math.degrees(roll),
        yaw_deg=math.degrees(yaw),
        x_m=x,
        y_m=y,
        rms_px=rms,
        corners=int(ok.sum()),
    )


def mounted(spec: CameraSpec, m: Mount, place: bool = True) -> CameraSpec:
    """``spec`` with the measured height, pitch and roll (and x, y, yaw when ``place``)."""
    update = dict(
        height_m=round(m.height_m, 5),
        pitch_deg=round(m.pitch_deg, 4),
        roll_deg=round(m.roll_deg, 4),
    )
    if place:
        update.update(x_m=round(m.x_m, 5), y_m=round(m.y_m, 5), yaw_deg=round(m.yaw_deg, 4))
    return CameraSpec(**{**spec.model_dump(), **update})
