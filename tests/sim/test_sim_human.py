"""The simulated human: drives whole laps on the Donkey car, deterministically, and not like the
expert (delay, drift, uneven speed)."""

from __future__ import annotations

import numpy as np
import pytest

from edgedrive.control.teleop import TeleopMux
from edgedrive.sim.expert import PurePursuitExpert
from edgedrive.sim.human import SimulatedHuman
from edgedrive.sim.simulator import Simulator
from edgedrive.types import CarCommand, Twist


def _drive(world: str, seed: int, laps: int = 1, robot: str = "donkey", **kw):
    """(laps, |cross-track| per step, human commands, expert commands on the same frames)."""
    camera = "donkey_160x120" if robot == "donkey" else "originbot_x3"
    sim = Simulator(world, robot=robot, camera=camera, render=False, seed=seed)
    human = SimulatedHuman(sim.path, sim.robot_spec, np.random.default_rng(seed), sim.dt, **kw)
    expert = PurePursuitExpert(sim.path, sim.robot_spec, lookahead=human.lookahead)
    obs = sim.reset()
    cte, cmds, ref = [], [], []
    while obs.truth.laps < laps and obs.stamp < 150.0 * laps:
        cmd = human.step(obs, obs.stamp)
        cmds.append(cmd)
        ref.append(expert.step(obs, obs.stamp))
        obs = sim.step(cmd)
        cte.append(abs(obs.truth.cross_track_error_m))
    return obs.truth.laps, np.array(cte), cmds, ref


@pytest.mark.parametrize("world", ["oval", "test_track"])
def test_it_drives_a_whole_lap_of_the_donkey_car_without_leaving_the_line(world) -> None:
    laps, cte, cmds, _ = _drive(world, seed=3)
    assert laps == 1
    assert all(isinstance(c, CarCommand) for c in cmds)
    # The line is 2.5 cm wide at most in the built-in worlds; the car stays on it.
    assert cte.max() < 0.05, f"max cross-track {cte.max():.3f} m"
    assert cte.mean() < 0.02


def test_its_commands_differ_measurably_from_the_experts() -> None:
    _, _, cmds, ref = _drive("test_track", seed=1)
    steer = np.array([c.steering for c in cmds])
    steer_ref = np.array([c.steering for c in ref])
    thr = np.array([c.throttle for c in cmds])
    thr_ref = np.array([c.throttle for c in ref])
    # Steering: the drift and the tremor, in normalised units of full lock.
    assert np.sqrt(np.mean((steer - steer_ref) ** 2)) > 0.02
    # Throttle: the expert's is piecewise constant (cruise or the curve's limit); the
    # human's varies about it by several percent.
    assert np.std(thr / thr_ref) > 0.03
    # The reaction delay: the human's steering best matches the expert's of ~5 frames before
    # (0.25 s at 20 Hz), not of the same frame.
    lags = range(0, 11)
    err = [np.mean((steer[lag:] - steer_ref[: len(steer_ref) - lag]) ** 2) for lag in lags]
    assert int(np.argmin(err)) in (4, 5, 6)


def test_it_is_deterministic_for_a_seed_and_differs_between_seeds() -> None:
    a = _drive("oval", seed=5, laps=1)[2][:200]
    b = _drive("oval", seed=5, laps=1)[2][:200]
    c = _drive("oval", seed=6, laps=1)[2][:200]
    assert a == b
    assert a != c


def test_a_diff_drive_robot_gets_a_twist_and_drives_too() -> None:
    laps, cte, cmds, _ = _drive("oval", seed=0, robot="originbot")
    assert laps == 1 and cte.max() < 0.05
    assert all(isinstance(c, Twist) for c in cmds)


def test_its_teleop_input_drives_through_the_mux() -> None:
    sim = Simulator("oval", robot="donkey", camera="donkey_160x120", render=False, seed=2)
    human = SimulatedHuman(sim.path, sim.robot_spec, np.random.default_rng(2), sim.dt)
    mux = TeleopMux()
    obs = sim.reset()
    while obs.truth.laps < 1 and obs.stamp < 100:
        inp = human.teleop_input(obs, obs.stamp)
        assert inp.enabled and inp.source == "sim_human" and inp.stamp == obs.stamp
        mux.human(inp)
        cmd = mux.step(None, obs.stamp)
        assert (cmd.steering, cmd.throttle) == (inp.steering, inp.throttle)
        obs = sim.step(cmd)
    assert obs.truth.laps == 1


def test_bad_settings_are_refused() -> None:
    sim = Simulator("oval", robot="donkey", camera="donkey_160x120", render=False)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="reaction_s"):
        SimulatedHuman(sim.path, sim.robot_spec, rng, sim.dt, reaction_s=-0.1)
    with pytest.raises(ValueError, match="dt"):
        SimulatedHuman(sim.path, sim.robot_spec, rng, 0.0)
    with pytest.raises(ValueError, match="steer_noise"):
        SimulatedHuman(sim.path, sim.robot_spec, rng, sim.dt, steer_noise=-1)


def test_record_drives_with_the_human_on_the_donkey(tmp_path) -> None:
    from edgedrive.cli import main

    out = tmp_path / "bag"
    argv = [
        "record",
        "--world",
        "test_track",
        "--robot",
        "donkey",
        "--camera",
        "donkey_160x120",
        "--driver",
        "human",
        "--duration",
        "2",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    import yaml

    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert (saved["driver"], saved["robot"], saved["camera"]) == (
        "human",
        "donkey",
        "donkey_160x120",
    )
    assert "/cmd_car" in (out / "metadata.yaml").read_text()
