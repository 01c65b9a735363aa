"""Fuzz: world, camera, robot and controller YAML through the bounded loader (issue 13, part 6).

Every generated text or file is accepted or refused with a ConfigError naming it, within the
per-input budget; never another exception type. The fixed hostile cases (alias bombs, a value
containing itself, deep nesting, alias chains, the size limit, NaN/inf, huge numbers, degenerate
lines) are explicit regressions in tests/test_robust_config.py and are not repeated here.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from edgedrive.camera import CAMERA_DIR, load_camera
from edgedrive.config import MAX_YAML_BYTES, MAX_YAML_VALUES, load_yaml, load_yaml_text
from edgedrive.control.collision import COLLISION_PROFILES, load_collision_config
from edgedrive.control.line import CONFIG_DIR, PROFILES, load_line_controller
from edgedrive.control.sign_controller import SIGN_PROFILES, load_sign_config
from edgedrive.sim.robots import load_robot
from edgedrive.sim.world import builtin_world_path, load_world
from fuzz_strategies import (
    alias_bomb,
    bounded,
    fuzz_settings,
    mutated,
    mutated_tree,
    yaml_texts,
)

SIM = builtin_world_path("oval").parent.parent
LOADERS = {
    "world": (load_world, [builtin_world_path(n) for n in ("oval", "signs_course")]),
    "camera": (load_camera, sorted(CAMERA_DIR.glob("*.yaml"))),
    "robot": (load_robot, [SIM / "robots" / f"{n}.yaml" for n in ("originbot", "donkey")]),
    "line": (load_line_controller, [CONFIG_DIR / PROFILES[k] for k in sorted(PROFILES)]),
    "collision": (load_collision_config, [Path(p) for p in COLLISION_PROFILES.values()]),
    "signs": (load_sign_config, [Path(p) for p in SIGN_PROFILES.values()]),
}
CASES = [(kind, i) for kind, (_, files) in LOADERS.items() for i in range(len(files))]


@fuzz_settings(150)
@given(text=yaml_texts())
def test_load_yaml_text_accepts_or_raises_config_error(text: str) -> None:
    bounded(lambda: load_yaml_text(text, "fuzz.yaml"))


@fuzz_settings(60)
@given(raw=st.binary(max_size=400))
def test_load_yaml_on_random_bytes(raw: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.yaml"
        p.write_bytes(raw)
        how, msg = bounded(lambda: load_yaml(p))
        if how == "error":
            assert "c.yaml" in msg


@fuzz_settings(40)
@given(bomb=alias_bomb())
def test_alias_expansion_is_bounded_and_refused_fast(bomb: tuple[str, int]) -> None:
    text, leaves = bomb
    t0 = time.perf_counter()
    how, msg = bounded(lambda: load_yaml_text(text, "bomb.yaml"), limit_s=2.0)
    if leaves > MAX_YAML_VALUES:
        assert how == "error" and "alias" in msg, (leaves, how)
    assert time.perf_counter() - t0 < 2.0


def test_an_oversized_text_is_refused_before_parsing() -> None:
    text = "a: [" + "1, " * (MAX_YAML_BYTES // 3 + 10) + "]"
    how, msg = bounded(lambda: load_yaml_text(text, "big.yaml"), limit_s=1.0)
    assert how == "error" and "KiB" in msg


def _load_fuzzed(kind: str, text: str | bytes) -> tuple[str, object]:
    loader, _ = LOADERS[kind]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"{kind}.yaml"
        p.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
        return bounded(lambda: loader(p))


@fuzz_settings(120)
@given(data=st.data(), case=st.sampled_from(CASES))
def test_structurally_mutated_configs(data: st.DataObject, case: tuple[str, int]) -> None:
    kind, i = case
    base = yaml.safe_load(LOADERS[kind][1][i].read_text())
    tree = data.draw(mutated_tree(base))
    _load_fuzzed(kind, yaml.safe_dump(tree, allow_unicode=True))


@fuzz_settings(80)
@given(data=st.data(), case=st.sampled_from(CASES))
def test_byte_mutated_configs(data: st.DataObject, case: tuple[str, int]) -> None:
    kind, i = case
    raw = data.draw(mutated(LOADERS[kind][1][i].read_bytes()))
    _load_fuzzed(kind, raw)


@fuzz_settings(40)
@given(text=yaml_texts(), kind=st.sampled_from(sorted(LOADERS)))
def test_arbitrary_yaml_as_each_config(text: str, kind: str) -> None:
    _load_fuzzed(kind, text)


@pytest.mark.parametrize("text", ["kind: []\n", "kind: {a: 1}\n"])
def test_regression_an_unhashable_line_controller_kind(tmp_path: Path, text: str) -> None:
    p = tmp_path / "line.yaml"
    p.write_text(text)
    how, msg = bounded(lambda: load_line_controller(p))
    assert how == "error" and "kind" in msg


@pytest.mark.parametrize("text", ["\x1f", "a: 1\x00", "name: \x7f", "\ufffe"])
def test_regression_a_control_character_is_a_config_error(text: str) -> None:
    bounded(lambda: load_yaml_text(text, "fuzz.yaml"))


def test_regression_a_world_file_with_a_nul_byte_is_a_config_error(tmp_path: Path) -> None:
    p = tmp_path / "w.yaml"
    p.write_bytes(builtin_world_path("oval").read_bytes() + b"\x00")
    how, msg = bounded(lambda: load_world(p))
    assert how == "error" and "w.yaml" in msg


def test_builtin_configs_load() -> None:
    """The fuzz bases themselves are accepted (otherwise the mutations test nothing)."""
    for kind, (_, files) in LOADERS.items():
        for f in files:
            assert bounded(lambda: LOADERS[kind][0](f))[0] == "ok", (kind, f)  # noqa: B023
