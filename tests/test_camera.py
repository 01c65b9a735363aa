import math

import numpy as np
import pytest

from edgedrive import contract
from edgedrive.camera import Camera, CameraSpec, load_camera


def _cam(**kw) -> Camera:
    base = dict(width=640, height=480, fx=500.0, fy=500.0, height_m=0.2, pitch_deg=0.0)
    base.update(kw)
    return Camera(CameraSpec(**base))


def test_point_straight_ahead_projects_to_principal_point():
    cam = _cam(pitch_deg=0.0)
    # A point at camera height straight ahead lies on the optical axis.
    uvz = cam.project((0.0, 0.0, 0.0), np.array([[2.0, 0.0, 0.2]]))
    cx, cy = cam.spec.principal_point
    assert uvz[0, 0] == pytest.approx(cx)
    assert uvz[0, 1] == pytest.approx(cy)
    assert uvz[0, 2] == pytest.approx(2.0)


def test_known_floor_point_projects_to_expected_pixel():
    cam = _cam(pitch_deg=30.0)
    # On the optical axis: the floor point at distance h / tan(30 deg).
    d = 0.2 / math.tan(math.radians(30.0))
    uvz = cam.project((0.0, 0.0, 0.0), np.array([[d, 0.0, 0.0]]))
    cx, cy = cam.spec.principal_point
    assert uvz[0, :2] == pytest.approx([cx, cy], abs=1e-9)
    # A floor point to the left (y > 0) appears left of centre (u < cx): by hand,
    # x_c = -0.1, z_c = depth along the axis = d / cos(30) for this point.
    uvz = cam.project((0.0, 0.0, 0.0), np.array([[d, 0.1, 0.0]]))
    depth = math.hypot(d, 0.2)
    assert uvz[0, 0] == pytest.approx(cx - 500.0 * 0.1 / depth)


def test_robot_pose_moves_the_view():
    cam = _cam(pitch_deg=20.0)
    p = np.array([[1.5, 0.4, 0.0]])
    a = cam.project((0.0, 0.0, 0.0), p)
    # The same relative geometry after moving and turning the robot and the point together.
    yaw = 1.1
    r = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    q = (r @ p[0, :2]) + np.array([3.0, -2.0])
    b = cam.project((3.0, -2.0, yaw), np.array([[q[0], q[1], 0.0]]))
    assert b == pytest.approx(a)


@pytest.mark.parametrize("profile", ["originbot_x3", "turtlebot4_yolo"])
def test_pixel_to_floor_to_pixel_round_trip(profile):
    cam = Camera(load_camera(profile))
    pose = (0.3, -0.2, 0.7)
    rows = np.linspace(cam.horizon_row + 5, cam.height - 1, 7)
    cols = np.linspace(0, cam.width - 1, 9)
    uv = np.array([(u, v) for v in rows for u in cols])
    floor = cam.pixel_to_floor(pose, uv)
    assert np.isfinite(floor).all()
    back = cam.project(pose, np.column_stack([floor, np.zeros(len(floor))]))
    assert back[:, :2] == pytest.approx(uv, abs=1e-6)


def test_pixels_above_horizon_do_not_hit_the_floor():
    cam = Camera(load_camera("originbot_x3"))
    uv = np.array([[480.0, max(cam.horizon_row - 10, 0)]])
    assert np.isnan(cam.pixel_to_floor((0, 0, 0), uv)).all()


def test_originbot_x3_crop_sees_the_floor_ahead():
    cam = Camera(load_camera("originbot_x3"))
    assert (cam.width, cam.height) == (contract.FRAME_WIDTH, contract.FRAME_HEIGHT)
    top, bottom = cam.line_crop_rows()
    assert (top, bottom) == (contract.CROP_TOP, contract.CROP_BOTTOM)
    assert cam.horizon_row < top
    cx = cam.spec.principal_point[0]
    uv = np.array([[cx, top], [cx, bottom - 1]])
    far, near = cam.pixel_to_floor((0, 0, 0), uv)
    # The crop spans roughly 0.2 m to 0.9 m ahead of the robot, centred on its axis.
    assert 0.5 < far[0] < 1.2 and 0.15 < near[0] < 0.4
    assert abs(far[1]) < 1e-9 and abs(near[1]) < 1e-9


def test_floor_homography_matches_projection():
    cam = Camera(load_camera("originbot_x3"))
    pose = (1.0, 0.5, -0.4)
    pts = np.array([[1.5, 0.4], [1.3, 0.7], [1.6, 0.6]])
    h = cam.floor_homography(pose)
    hp = np.column_stack([pts, np.ones(3)]) @ h.T
    uv = hp[:, :2] / hp[:, 2:]
    proj = cam.project(pose, np.column_stack([pts, np.zeros(3)]))
    assert uv == pytest.approx(proj[:, :2])
