import textwrap

import pytest

from edgedrive.config import ConfigError
from edgedrive.sim.conditions import get_condition, load_conditions
from edgedrive.sim.world import BUILTIN_WORLDS, load_world

GOOD = """
name: t
floor: {size: [2.0, 2.0]}
line:
  waypoints: [[0.5, 0.0], [0.0, 0.5], [-0.5, 0.0], [0.0, -0.5]]
"""


def _write(tmp_path, text: str):
    p = tmp_path / "w.yaml"
    p.write_text(textwrap.dedent(text))
    return p


def test_good_world_loads(tmp_path):
    w = load_world(_write(tmp_path, GOOD))
    assert w.line.closed and w.path.length == pytest.approx(3.2, rel=0.1)


@pytest.mark.parametrize("name", BUILTIN_WORLDS)
def test_builtin_worlds_load(name):
    w = load_world(name)
    assert w.name == name and w.path.length > 3.0


def test_figure8_has_tight_turns():
    w = load_world("figure8")
    radius = 1.0 / abs(w.path.curvature).max()
    assert 0.2 < radius < 0.4


@pytest.mark.parametrize(
    ("edit", "expect"),
    [
        (lambda s: s + "colour: [1, 2, 3]\n", ["w.yaml", "colour", "unknown key"]),
        (lambda s: s.replace("size: [2.0, 2.0]", "size: [2.0, wide]"), ["w.yaml", "floor.size[1]"]),
        (
            lambda s: s.replace("line:\n", "line:\n  width: 0.5\n"),
            ["line.width", "less than or equal to 0.1"],
        ),
        (
            lambda s: s.replace("[0.5, 0.0]", "[5.0, 0.0]"),
            ["line.waypoints[0]", "outside the floor"],
        ),
        (
            lambda s: s.replace(
                "floor: {size: [2.0, 2.0]}", "floor: {size: [2.0, 2.0], texture: marble}"
            ),
            ["floor.texture", "plain", "carpet"],
        ),
        (lambda s: s.replace("name: t\n", ""), ["name", "Field required"]),
        (
            lambda s: s + "distractors: [{type: puddle, center: [0, 0]}]\n",
            ["distractors[0]", "patch"],
        ),
        (lambda s: s + "line_color: 3\n", ["line_color", "unknown key"]),
    ],
)
def test_bad_world_errors_name_file_and_field(tmp_path, edit, expect):
    p = _write(tmp_path, edit(textwrap.dedent(GOOD)))
    with pytest.raises(ConfigError) as e:
        load_world(p)
    for word in expect:
        assert word in str(e.value), str(e.value)


def test_not_yaml_and_missing_file(tmp_path):
    p = tmp_path / "w.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_world(p)
    with pytest.raises(ConfigError, match="file not found"):
        load_world(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="oval"):
        load_world("no_such_world")


def test_conditions(tmp_path):
    conds = load_conditions()
    for name in ("nominal", "dim", "bright", "shadows", "warm"):
        assert name in conds
    with pytest.raises(ConfigError, match="nominal"):
        get_condition("foggy")
    p = tmp_path / "c.yaml"
    p.write_text("conditions:\n  foggy: {brightness: [1.2, 0.8]}\n")
    with pytest.raises(ConfigError, match="foggy.*brightness.*above high"):
        load_conditions(p)
    p.write_text("conditions:\n  foggy: {brightnes: 0.8}\n")
    with pytest.raises(ConfigError, match="brightnes: unknown key"):
        load_conditions(p)
    p.write_text("conditions:\n  foggy: {brightness: 0.8, contrast: [0.5, 0.7]}\n")
    assert load_conditions(p)["foggy"].brightness == (0.8, 0.8)
