import math

import numpy as np
import pytest

from edgedrive.sim.lidar import Lidar, LidarSpec, cast_rays


def test_range_to_wall_at_known_distance_and_angle():
    # A wall along x = 2 (from y = -5 to 5); the robot at the origin facing +x.
    wall = np.array([[2.0, -5.0, 2.0, 5.0]])
    lidar = Lidar(LidarSpec(noise_std=0.0), np.random.default_rng(0))
    scan = lidar.scan(0.0, (0.0, 0.0, 0.0), wall, np.zeros((0, 3)))
    ang = scan.angles()
    for deg in (0.0, 30.0, -45.0, 60.0):
        i = int(np.argmin(np.abs(ang - math.radians(deg))))
        assert scan.ranges[i] == pytest.approx(2.0 / math.cos(ang[i]), rel=1e-5)
    # Beams pointing away from the wall see nothing: +inf, as LaserScan specifies.
    back = np.abs(np.abs(ang) - math.pi) < 0.3
    assert np.isposinf(scan.ranges[back]).all()


def test_mounting_yaw_shifts_the_beams():
    wall = np.array([[2.0, -5.0, 2.0, 5.0]])
    # The lidar's zero points to the robot's left: the wall ahead is at beam angle -90 deg.
    lidar = Lidar(LidarSpec(noise_std=0.0, yaw_deg=90.0), np.random.default_rng(0))
    scan = lidar.scan(0.0, (0.0, 0.0, 0.0), wall, np.zeros((0, 3)))
    i = int(np.argmin(scan.ranges))
    assert math.degrees(scan.angles()[i]) == pytest.approx(-90.0, abs=0.5)
    assert scan.ranges[i] == pytest.approx(2.0, rel=1e-5)


def test_circle_and_range_limits():
    circles = np.array([[1.0, 0.0, 0.25]])
    r = cast_rays(np.zeros(2), np.array([0.0, math.pi]), np.zeros((0, 4)), circles, 10.0)
    assert r[0] == pytest.approx(0.75)
    assert np.isposinf(r[1])
    spec = LidarSpec(noise_std=0.0, range_min=0.8)
    scan = Lidar(spec, np.random.default_rng(0)).scan(0.0, (0, 0, 0), np.zeros((0, 4)), circles)
    assert np.isneginf(scan.ranges[np.argmin(np.abs(scan.angles()))])  # closer than range_min


def test_default_is_360_degrees_at_half_a_degree():
    spec = LidarSpec()
    assert spec.beams == 720
    scan = Lidar(spec, np.random.default_rng(0)).scan(
        0.0, (0, 0, 0), np.zeros((0, 4)), np.zeros((0, 3))
    )
    assert len(scan.ranges) == 720
    assert scan.angle_increment == pytest.approx(math.radians(0.5))
    assert scan.angle_min + 719 * scan.angle_increment == pytest.approx(scan.angle_max)
