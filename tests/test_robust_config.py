"""Hostile world and config files: each is a clear ConfigError (exit 2), quickly and in little
memory, never a traceback, a hang or a silent acceptance (issue 13, parts 4 and 5)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from edgedrive.cli import main
from edgedrive.config import (
    MAX_YAML_BYTES,
    MAX_YAML_DEPTH,
    ConfigError,
    bounded_repr,
    load_yaml,
    validate,
)
from edgedrive.sim.world import MAX_ITEMS, MAX_WAYPOINTS, WorldSpec, load_world

FLOOR = "floor: {size: [4.0, 3.0]}\n"
LINE = "line:\n  waypoints: [[1.4, 0.0], [0.0, 1.0], [-1.4, 0.0], [0.0, -1.0]]\n"
GOOD = "name: t\n" + FLOOR + LINE


def _world(**extra: object) -> dict:
    """A valid world as plain data, with top-level keys replaced or added."""
    base: dict = {
        "name": "t",
        "floor": {"size": [4.0, 3.0]},
        "line": {"waypoints": [[1.4, 0.0], [0.0, 1.0], [-1.4, 0.0], [0.0, -1.0]]},
    }
    base.update(extra)
    return base


def _bomb(levels: int = 9, width: int = 9) -> str:
    """A 'billion laughs' flow sequence: ``levels`` anchors of ``width`` aliases each."""
    parts = ["&a0 [" + ", ".join(["lol"] * width) + "]"]
    for i in range(1, levels):
        parts.append(f"&a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "[" + ", ".join(parts) + "]"


def _load_world_error(path: Path, budget_s: float = 3.0) -> str:
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as e:
        load_world(path)
    assert time.perf_counter() - t0 < budget_s
    return str(e.value)


@pytest.mark.parametrize(
    "text",
    [
        pytest.param(f"name: {_bomb()}\n" + FLOOR + LINE, id="in-name"),
        pytest.param(f"name: t\n{FLOOR}line:\n  waypoints: {_bomb()}\n", id="in-waypoints"),
    ],
)
def test_an_alias_bomb_is_refused_at_load_time(tmp_path, text):
    assert len(text) < 800  # the file was 776 bytes
    p = tmp_path / "w.yaml"
    p.write_text(text)
    msg = _load_world_error(p)
    assert str(p) in msg and "expands to more than" in msg and "aliases" in msg


def test_the_alias_bomb_through_sim_exits_2_quickly(tmp_path, capsys):
    p = tmp_path / "w.yaml"
    p.write_text(f"name: {_bomb()}\n" + FLOOR + LINE)
    t0 = time.perf_counter()
    assert main(["sim", "--world", str(p), "--laps", "1", "--out", str(tmp_path / "o")]) == 2
    assert time.perf_counter() - t0 < 5.0
    err = capsys.readouterr().err
    assert "edgedrive sim: error:" in err and str(p) in err and "aliases" in err
    assert not (tmp_path / "o").exists()


def test_a_value_that_contains_itself_is_refused(tmp_path):
    p = tmp_path / "w.yaml"
    p.write_text("name: &a [*a]\n" + FLOOR + LINE)
    assert "contains itself" in _load_world_error(p)


def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path):
    p = tmp_path / "w.yaml"
    p.write_text("name: " + "[" * 5000 + "]" * 5000 + "\n" + FLOOR + LINE)
    msg = _load_world_error(p)
    assert f"nested more than {MAX_YAML_DEPTH} levels" in msg and "line 1" in msg


def test_an_alias_chain_deeper_than_the_limit_is_refused(tmp_path):
    # Each anchor nests the previous one: shallow as written, deep once expanded.
    chain = ", ".join(["&b0 [1]"] + [f"&b{i} [*b{i - 1}]" for i in range(1, 200)])
    p = tmp_path / "w.yaml"
    p.write_text(f"name: [{chain}]\n" + FLOOR + LINE)
    assert "levels of nesting" in _load_world_error(p)


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path):
    p = tmp_path / "w.yaml"
    p.write_text(GOOD + "# " + "x" * MAX_YAML_BYTES + "\n")
    msg = _load_world_error(p, budget_s=1.0)
    assert "larger than" in msg and str(p) in msg


def test_load_yaml_still_reads_anchors_within_the_limits(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("a: &p [1.0, 2.0]\nb: *p\n")
    assert load_yaml(p) == {"a": [1.0, 2.0], "b": [1.0, 2.0]}


def test_bounded_repr_of_a_shared_billion_item_value_is_quick():
    v: list = ["lol"] * 9
    for _ in range(9):
        v = [v] * 9  # 9**10 items if expanded; shared in memory
    t0 = time.perf_counter()
    text = bounded_repr(v)
    assert time.perf_counter() - t0 < 0.1 and len(text) <= 120
    # The same value in a field: the error message is built from the bounded repr.
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="name: Input should be a valid string") as e:
        validate(WorldSpec, _world(name=v), "w.yaml")
    assert time.perf_counter() - t0 < 1.0 and len(str(e.value)) < 300


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ({"signs": [{"class_name": "stop", "x": 0.5, "y": 0.5, "yaw_deg": math.nan}]}, "yaw_deg"),
        ({"distractors": [{"type": "border", "offset": math.nan}]}, "distractors[0].border.offset"),
        (
            {"obstacles": [{"type": "box", "center": [1, 0], "size": [math.inf, 0.1, 0.1]}]},
            "obstacles[0].box.size[0]",
        ),
        ({"start": {"s": math.inf}}, "start.s"),
        ({"floor": {"size": [4.0, math.nan]}}, "floor.size[1]"),
    ],
)
def test_nan_and_infinity_are_refused(extra, field):
    with pytest.raises(ConfigError) as e:
        validate(WorldSpec, _world(**extra), "w.yaml")
    assert field in str(e.value) and "finite number" in str(e.value)


def test_nan_is_refused_in_a_yaml_file_and_in_other_config_models(tmp_path):
    from edgedrive.data.bag import RecorderConfig

    p = tmp_path / "w.yaml"
    p.write_text(GOOD + "signs: [{class_name: stop, x: 0.5, y: 0.5, yaw_deg: .nan}]\n")
    assert "signs[0].yaw_deg: Input should be a finite number" in _load_world_error(p)
    with pytest.raises(ConfigError, match="max_chunk_interval_s.*finite"):
        validate(RecorderConfig, {"max_chunk_interval_s": math.nan}, "rec")


def test_a_huge_box_is_refused_not_an_overflow_error():
    ob = {"type": "box", "center": [1.0, 0.0], "size": [1e300, 0.1, 0.1]}
    with pytest.raises(ConfigError, match=r"obstacles\[0\].box.size\[0\]: .*less than or equal"):
        validate(WorldSpec, _world(obstacles=[ob]), "w.yaml")


def test_too_many_waypoints_or_signs_are_refused_at_once():
    n = 1_000_000
    wps = [[1.4 * math.cos(2 * math.pi * i / n), math.sin(2 * math.pi * i / n)] for i in range(n)]
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=f"line.waypoints: .*at most {MAX_WAYPOINTS}"):
        validate(WorldSpec, _world(line={"waypoints": wps}), "w.yaml")
    signs = [{"class_name": "stop", "s": 0.001 * i} for i in range(20_000)]
    with pytest.raises(ConfigError, match=f"signs: .*at most {MAX_ITEMS}"):
        validate(WorldSpec, _world(signs=signs), "w.yaml")
    assert time.perf_counter() - t0 < 5.0


def test_a_20000_sign_file_is_refused_quickly(tmp_path):
    p = tmp_path / "w.yaml"
    signs = "".join(f"  - {{class_name: stop, s: {0.0003 * i:.4f}}}\n" for i in range(20_000))
    p.write_text(GOOD + "signs:\n" + signs)
    msg = _load_world_error(p, budget_s=5.0)
    assert "larger than" in msg or f"at most {MAX_ITEMS}" in msg


@pytest.mark.parametrize(
    ("line", "expect"),
    [
        ({"waypoints": [[0.5, 0.0]] * 3}, "line.waypoints[0] and [1] are 0 m apart"),
        ({"closed": False, "waypoints": [[0.5, 0.0], [0.5, 0.0]]}, "0 m apart"),
        ({"closed": False, "waypoints": [[0.0, 0.0], [0.01, 0.0]]}, "0.01 m long; expected 0.1"),
    ],
)
def test_degenerate_lines_are_refused_not_a_zero_division(line, expect):
    with pytest.raises(ConfigError) as e:
        validate(WorldSpec, _world(line=line), "w.yaml")
    assert expect in str(e.value)
    assert "(got {" not in str(e.value)  # a whole section is not quoted back


def test_three_identical_waypoints_through_sim_exit_2(tmp_path, capsys):
    p = tmp_path / "w.yaml"
    p.write_text("name: t\n" + FLOOR + "line:\n  waypoints: [[0.5, 0.0], [0.5, 0.0], [0.5, 0.0]]\n")
    assert main(["sim", "--world", str(p), "--laps", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{p}: line.waypoints[0] and [1] are 0 m apart" in err


@pytest.mark.parametrize(
    ("model", "field", "base"),
    [
        (
            "camera",
            "fx",
            {
                "width": 300,
                "height": 150,
                "fx": 190.0,
                "fy": 190.0,
                "height_m": 0.1,
                "pitch_deg": 10.0,
            },
        ),
        (
            "robot",
            "max_wheel_speed",
            {
                "kind": "diff_drive",
                "name": "r",
                "wheel_separation": 0.1,
                "max_wheel_speed": 0.5,
                "max_linear_accel": 1.0,
                "max_angular_accel": 5.0,
            },
        ),
    ],
)
def test_huge_camera_and_robot_numbers_are_refused(model, field, base):
    from edgedrive.camera import CameraSpec
    from edgedrive.sim.robots import DiffDriveSpec

    cls = CameraSpec if model == "camera" else DiffDriveSpec
    validate(cls, base, "c.yaml")  # the base is valid
    for bad in (1e12, math.inf, math.nan):
        with pytest.raises(ConfigError, match=f"c.yaml: {field}: "):
            validate(cls, {**base, field: bad}, "c.yaml")
