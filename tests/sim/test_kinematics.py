import math

import numpy as np
import pytest

from edgedrive.sim.robots import Car, CarSpec, DiffDrive, DiffDriveSpec, load_robot
from edgedrive.types import CarCommand, Twist


def _dd(**kw) -> DiffDrive:
    spec = dict(
        wheel_separation=0.2, max_wheel_speed=1.0, max_linear_accel=100.0, max_angular_accel=1000.0
    )
    spec.update(kw)
    return DiffDrive(DiffDriveSpec(**spec), np.random.default_rng(0))


def test_straight_line():
    r = _dd()
    r.reset((1.0, 2.0, math.pi / 2))
    for _ in range(100):
        r.step(Twist(0.3, 0.0), 0.01)
    # After the first step's (instant) acceleration, 1 s at 0.3 m/s straight up the y axis.
    assert r.pose[0] == pytest.approx(1.0, abs=1e-9)
    assert r.pose[1] == pytest.approx(2.3, abs=1e-6)
    assert r.pose[2] == pytest.approx(math.pi / 2)


def test_circle_of_radius_v_over_omega():
    r = _dd()
    r.reset((0.0, 0.0, 0.0))
    v, w = 0.2, 0.5  # radius 0.4 m, centre at (0, 0.4) for a left turn
    pts = []
    for _ in range(int(2 * math.pi / w / 0.01)):
        r.step(Twist(v, w), 0.01)
        pts.append(r.pose[:2].copy())
    d = np.hypot(np.array(pts)[:, 0], np.array(pts)[:, 1] - 0.4)
    assert d == pytest.approx(0.4, abs=1e-6)
    # One full period brings it back to the start.
    assert np.hypot(*r.pose[:2]) < 0.01


def test_wheel_speed_limit_keeps_the_turn_radius():
    r = _dd(max_wheel_speed=0.3)
    r.reset((0.0, 0.0, 0.0))
    r.step(Twist(1.0, 2.0), 0.01)
    v, w = r.velocity
    assert v / w == pytest.approx(0.5)
    assert abs(v) + abs(w) * 0.1 <= 0.3 + 1e-9


def test_acceleration_limit():
    r = _dd(max_linear_accel=0.5)
    r.reset((0.0, 0.0, 0.0))
    r.step(Twist(1.0, 0.0), 0.1)
    assert r.velocity[0] == pytest.approx(0.05)


def test_nan_command_stops():
    r = _dd()
    r.reset((0.0, 0.0, 0.0))
    r.step(Twist(0.3, 0.0), 0.1)
    r.step(Twist(float("nan"), 0.0), 0.1)
    assert r.velocity == (0.0, 0.0)


def test_car_circle_radius_from_steering():
    spec = CarSpec(
        wheelbase=0.2,
        max_steer_deg=30,
        max_speed=1.0,
        throttle_time_constant=0.01,
        steer_rate_deg_s=1e6,
    )
    car = Car(spec, np.random.default_rng(0))
    car.reset((0.0, 0.0, 0.0))
    for _ in range(3000):
        car.step(CarCommand(steering=1.0, throttle=0.5), 0.002)
    radius = 0.2 / math.tan(math.radians(30))
    assert car.velocity[0] == pytest.approx(0.5, rel=1e-3)
    assert car.velocity[0] / car.velocity[1] == pytest.approx(radius, rel=1e-3)


@pytest.mark.parametrize("name", ["originbot", "turtlebot4", "donkey"])
def test_profiles_load(name):
    spec = load_robot(name)
    assert spec.name == name
