import math

import numpy as np
import pytest

from edgedrive import contract
from edgedrive.sim.expert import PurePursuitExpert
from edgedrive.sim.simulator import Simulator
from edgedrive.sim.world import BUILTIN_WORLDS
from edgedrive.types import CarCommand, Twist


def _drive(sim: Simulator, steps: int):
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    out = [obs]
    for _ in range(steps):
        obs = sim.step(expert.step(obs, obs.stamp))
        out.append(obs)
    return out


def test_same_seed_same_frames():
    a = _drive(Simulator("oval", condition="mixed", seed=7), 5)
    b = _drive(Simulator("oval", condition="mixed", seed=7), 5)
    c = _drive(Simulator("oval", condition="mixed", seed=8), 5)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.image.data, y.image.data)
        assert x.truth == y.truth
    assert not np.array_equal(a[-1].image.data, c[-1].image.data)


@pytest.mark.parametrize("world", BUILTIN_WORLDS)
def test_expert_completes_a_lap_on_every_builtin_world(world):
    sim = Simulator(world, render=False, seed=0)
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    worst = 0.0
    limit = int(2 * sim.path.length / 0.1 / sim.dt)
    while obs.truth.laps < 1 and obs.step < limit:
        obs = sim.step(expert.step(obs, obs.stamp))
        worst = max(worst, abs(obs.truth.cross_track_error_m))
    assert obs.truth.laps == 1, f"no lap on {world} in {obs.stamp:.0f} s"
    assert worst < 0.05
    # Progress agrees with the line's length at the moment the lap completes (an open line is
    # driven from the world's start to its end).
    expected = sim.path.length if sim.path.closed else sim.path.length - sim.world.start.s
    assert obs.truth.progress_m == pytest.approx(expected, abs=0.05)


def test_car_expert_completes_a_lap():
    sim = Simulator("oval", robot="donkey", render=False)
    expert = PurePursuitExpert(sim.path, sim.robot_spec, speed=0.6)
    obs = sim.reset()
    while obs.truth.laps < 1 and obs.step < 3000:
        obs = sim.step(expert.step(obs, obs.stamp))
    assert obs.truth.laps == 1
    with pytest.raises(TypeError, match="CarCommand"):
        sim.step(Twist(0.1, 0.0))


def _straight_world():
    from edgedrive.sim.world import WorldSpec

    return WorldSpec(
        name="straight",
        floor={"size": [4.0, 2.0], "texture": "plain"},
        line={"closed": False, "waypoints": [[-1.8, 0.0], [0.0, 0.0], [1.8, 0.0]]},
    )


def test_label_on_a_straight_line_ahead_is_the_image_centre():
    sim = Simulator(_straight_world(), seed=0)
    obs = sim.reset(pose=(-1.0, 0.0, 0.0))
    t = obs.truth
    assert t.line_visible and t.line_on_mid_row
    assert t.line_y_px == contract.CROP_MID_ROW
    cx = sim.camera.spec.principal_point[0]
    assert abs(t.line_x_px - cx) < 0.5
    # The rendered frame shows the dark line at the label: the darkest column of the middle row.
    row = obs.image.data[contract.CROP_TOP + contract.CROP_MID_ROW].mean(axis=1)
    assert abs(int(np.argmin(row)) - t.line_x_px) < 6


def test_label_moves_right_when_robot_is_left_of_line():
    sim = Simulator(_straight_world(), seed=0, render=False)
    x0 = sim.reset(pose=(-1.0, 0.0, 0.0)).truth.line_x_px
    shifted = sim.reset(pose=(-1.0, 0.05, 0.0)).truth
    assert shifted.cross_track_error_m == pytest.approx(0.05, abs=1e-6)
    assert shifted.heading_error_rad == pytest.approx(0.0, abs=1e-6)
    # The line now lies to the robot's right. By the pinhole model: the middle row sees the
    # floor at distance d ahead of the camera, and 5 cm to the right there is fx * 0.05 / depth.
    cam = sim.camera
    mid = contract.CROP_TOP + contract.CROP_MID_ROW
    p = cam.pixel_to_floor((-1.0, 0.05, 0.0), np.array([[cam.spec.principal_point[0], mid]]))[0]
    depth = cam.project((-1.0, 0.05, 0.0), np.array([[p[0], 0.0, 0.0]]))[0, 2]
    assert shifted.line_x_px - x0 == pytest.approx(cam.spec.fx * 0.05 / depth, rel=1e-3)


def test_label_when_line_leaves_the_view():
    sim = Simulator("oval", seed=0, render=False)
    p = sim.start_pose(0.0)
    # Turned 90 degrees away from the line, the camera sees no line at all.
    away = sim.reset(pose=(p[0], p[1], p[2] + math.pi / 2)).truth
    assert not away.line_visible
    assert math.isnan(away.line_x_px) and math.isnan(away.line_y_px)
    # Turned 40 degrees: the line crosses the crop but not at its middle row, or it does at a
    # border; either way the label is inside the crop.
    partly = sim.reset(pose=(p[0], p[1], p[2] - math.radians(40))).truth
    if partly.line_visible:
        assert 0 <= partly.line_x_px <= contract.CROP_WIDTH - 1
        assert 0 <= partly.line_y_px <= contract.CROP_HEIGHT - 1


def test_lidar_rate_and_walls():
    sim = Simulator("oval", render=False)
    obs = [sim.reset()] + [sim.step(Twist(0.0, 0.0)) for _ in range(30)]
    scans = [o for o in obs if o.scan is not None]
    assert len(scans) == 11  # 10 Hz over 1 s, counting t = 0
    r = scans[0].scan.ranges
    assert np.isfinite(r).all()  # the arena walls surround the robot
    assert r.max() < math.hypot(*sim.world.floor.size)


def test_render_rows_only_renders_the_band():
    top, bottom = contract.CROP_TOP, contract.CROP_BOTTOM
    full = Simulator("oval", seed=3).reset().image.data
    band = Simulator("oval", seed=3, render_rows=(top, bottom)).reset().image.data
    assert np.array_equal(full[top:bottom], band[top:bottom])
    assert band[:top].max() == 0


def test_car_command_and_gym_env():
    import gymnasium as gym

    import edgedrive.sim.gym_env  # noqa: F401

    env = gym.make("edgedrive/LineFollow-v0", world="oval", crop_only=True)
    obs, info = env.reset(seed=1)
    assert obs.shape == (224, 960, 3)
    assert env.observation_space.contains(obs)
    total = 0.0
    for _ in range(10):
        obs, r, term, trunc, info = env.step(np.array([0.2, 0.0], np.float32))
        total += r
    assert total > 0  # driving forward along the line is progress
    assert not term
    assert CarCommand(0.0, 0.0).is_finite()
