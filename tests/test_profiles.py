"""Profile names say what a profile is; the older names stay accepted as aliases."""

from __future__ import annotations

import pytest

from edgedrive.camera import CAMERA_ALIASES, CAMERA_PROFILES, load_camera
from edgedrive.control.collision import (
    COLLISION_PROFILE_ALIASES,
    COLLISION_PROFILES,
    load_collision_config,
)
from edgedrive.control.line import PROFILE_ALIASES, PROFILES, load_line_controller
from edgedrive.control.sign_controller import (
    SIGN_PROFILE_ALIASES,
    SIGN_PROFILES,
    load_sign_config,
)
from edgedrive.perception import preprocess as pp
from edgedrive.signs import CONTROLLER_CONFIDENCE


@pytest.mark.parametrize(("old", "new"), sorted(CAMERA_ALIASES.items()))
def test_camera_aliases(old, new):
    assert new in CAMERA_PROFILES
    assert load_camera(old) == load_camera(new)
    assert load_camera(new).name == new


def test_camera_profiles_by_size():
    assert (load_camera("originbot_x3").width, load_camera("originbot_x3").height) == (960, 544)
    assert (load_camera("turtlebot4_yolo").width, load_camera("turtlebot4_yolo").height) == (
        300,
        150,
    )


@pytest.mark.parametrize(("old", "new"), sorted(PROFILE_ALIASES.items()))
def test_line_profile_aliases(old, new):
    assert new in PROFILES
    assert load_line_controller(old).config == load_line_controller(new).config


@pytest.mark.parametrize(("old", "new"), sorted(SIGN_PROFILE_ALIASES.items()))
def test_sign_profile_aliases(old, new):
    assert new in SIGN_PROFILES
    assert load_sign_config(old) == load_sign_config(new)
    assert load_sign_config(new).profile == new
    assert load_sign_config() == load_sign_config(new)


@pytest.mark.parametrize("name", sorted(SIGN_PROFILES))
def test_sign_profiles_act_at_the_operating_confidence(name):
    # YAML cannot name the constant, so this test keeps the profiles on it.
    assert load_sign_config(name).min_confidence == CONTROLLER_CONFIDENCE


@pytest.mark.parametrize(("old", "new"), sorted(COLLISION_PROFILE_ALIASES.items()))
def test_collision_profile_aliases(old, new):
    assert new in COLLISION_PROFILES
    assert load_collision_config(old) == load_collision_config(new)
    assert load_collision_config() == load_collision_config(new)


def test_input_spec_alias():
    assert pp.get_spec("seed") == pp.get_spec("resnet18_224") == pp.RESNET18_224_SPEC
    assert pp.SEED_SPEC is pp.RESNET18_224_SPEC
