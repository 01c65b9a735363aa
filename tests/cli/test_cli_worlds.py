"""Every verb that takes ``--world`` drives a user's world YAML file, not only a built-in name.

The world file is a copy of the oval under another ``name:``, so a verb that looks the world
up again by its name (the bug of issue 20) fails: ``my_world`` is not a built-in world.
"""

import json
from pathlib import Path

import pytest

from edgedrive.cli import main
from edgedrive.data.bag import read_bag
from edgedrive.sim.world import builtin_world_path

NAME = "my_world"


@pytest.fixture
def world_file(tmp_path: Path) -> Path:
    text = builtin_world_path("oval").read_text()
    assert text.startswith("name: oval\n")
    p = tmp_path / "worlds" / "user_track.yaml"  # the file's stem differs from its name
    p.parent.mkdir()
    p.write_text(text.replace("name: oval\n", f"name: {NAME}\n", 1))
    return p


def test_sim_drives_a_world_file(tmp_path, world_file, capsys):
    out = tmp_path / "sim"
    assert main(["sim", "--world", str(world_file), "--laps", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["world"] == NAME and summary["laps_completed"] == 1
    assert (out / "topdown.png").stat().st_size > 0
    assert capsys.readouterr().out.startswith(f"{NAME}: 1 laps")


def test_record_drives_a_world_file(tmp_path, world_file, capsys):
    bag = tmp_path / "bag"
    args = ["record", "--world", str(world_file), "--duration", "0.5", "--out", str(bag)]
    assert main(args) == 0
    assert f"on {NAME} under nominal" in capsys.readouterr().out
    truths = [m for _, _, m in read_bag(bag, ["/sim/ground_truth"])]
    assert truths and all(t["world"] == NAME for t in truths)


def test_eval_drives_a_world_file_and_draws_it(tmp_path, world_file):
    out = tmp_path / "eval"
    args = ["eval", "--world", str(world_file), "--model", "threshold", "--laps", "1"]
    assert main([*args, "--jobs", "1", "--out", str(out)]) == 0
    run = json.loads((out / "results.json").read_text())["runs"][0]
    assert run["world"] == NAME and run["laps_completed"] == 1
    assert (out / "trajectories.png").stat().st_size > 0
    assert (out / "camera_user_track_threshold_nominal.gif").stat().st_size > 0


@pytest.mark.parametrize(
    "extra",
    [
        ["--world", "no_such_world"],
        ["--world", "missing.yaml"],
        ["--conditions", "nominal,no_such_light"],
        ["--controller", "no_such_controller"],
    ],
)
def test_eval_checks_its_names_before_any_work(tmp_path, capsys, extra):
    out = tmp_path / "eval"
    rc = main(["eval", "--model", "threshold", "--laps", "1", "--out", str(out), *extra])
    assert rc in (1, 2)
    assert extra[1].split(",")[-1] in capsys.readouterr().err
    assert not out.exists()  # failed before the output directory, or any driving


@pytest.mark.parametrize("verb", ["sim", "record"])
def test_sim_and_record_check_the_world_before_writing(tmp_path, capsys, verb):
    out = tmp_path / verb
    assert main([verb, "--world", "no_such_world", "--out", str(out)]) == 2
    assert "unknown world 'no_such_world'" in capsys.readouterr().err
    assert not out.exists()
