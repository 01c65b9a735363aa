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


def test_pilot_robot_profile_puts_the_gamepad_in_front_of_the_pilot():
    from edgedrive.ros.launch import load_profile

    name, profile = load_profile("pilot-robot")  # the older name of donkey-pilot
    assert name == "donkey-pilot" and profile == load_profile("donkey-pilot")[1]
    nodes = {n.name: n for n in profile.nodes}
    pad, pilot = nodes["gamepad"].parameters, nodes["pilot"].parameters
    assert pad["cmd_type"] == "car" and pad["topic"] == "teleop"  # the pilot's human input
    assert pad["silent_on_stop"] is True and pad["pilot_node"] == "pilot"
    assert pad["deadman"] and pad["mode_buttons"]
    assert pilot["cmd_type"] == "car" and pilot["teleop_required"] is True
    assert pilot["mode"] == "local_angle" and 0 < pilot["max_throttle"] <= 1
    # A stop within the heartbeat must be many gamepad ticks long, not one late tick.
    assert pilot["teleop_timeout"] * pad["rate"] >= 10
    assert nodes["pilot"].remap["image_raw"] == "/camera/image_raw"
    # The pad's stop goes straight to the pilot, not only through the lapsing heartbeat.
    assert pad["estop_any_stop"] is True and pad["estop_topic"] in pilot["estop_topics"].split(",")


def test_gamepad_node_controls_override_the_mapping():
    from edgedrive.config import ConfigError
    from edgedrive.control.teleop_input import TeleopAction
    from edgedrive.ros.nodes.gamepad import with_controls
    from edgedrive.teleop.gamepad import load_mapping

    ps3 = load_mapping("ps3")
    assert with_controls(ps3, "", "") == ps3
    m = with_controls(ps3, "lefttrigger", "dpdown, dpleft,dpup")
    assert m.deadman == "lefttrigger"
    assert m.actions["dpdown"] is TeleopAction.MODE_USER
    assert m.actions["dpleft"] is TeleopAction.MODE_LOCAL_ANGLE
    assert m.actions["dpup"] is TeleopAction.MODE_LOCAL
    assert m.actions["rightshoulder"] is TeleopAction.RECORD_START  # the preset's stay
    # Moving the mode buttons drops the old bindings instead of keeping both.
    again = with_controls(m, "", "x,y,a")
    assert set(again.actions) == {"x", "y", "a", "righttrigger", "rightshoulder", "leftshoulder"}
    with pytest.raises(ConfigError, match="rightshoulder"):  # R1 already starts recording
        with_controls(ps3, "rightshoulder", "")
    with pytest.raises(ConfigError, match=r"leftshoulder \(record_stop\) already bound"):
        with_controls(ps3, "", "leftshoulder,dpleft,dpup")  # never a silent rebinding
    with pytest.raises(ConfigError, match="3 controls"):
        with_controls(ps3, "", "dpdown,dpup")
    with pytest.raises(ConfigError, match="deadman"):
        with_controls(ps3, "no_such_button", "")


def test_car_profiles_stop_the_car_with_a_car_command():
    from edgedrive.ros.launch import load_profile

    def stops(name: str) -> dict[str, str]:
        return {s.topic: s.type for s in load_profile(name)[1].stop_topics}

    # Never /teleop: the pilot takes any message there, a zero too, as a live human.
    assert stops("donkey-pilot") == {"/cmd_car": "car"}
    # The differential drive as shipped, and the Donkey car once the sim is switched to it.
    assert stops("pilot") == {"/cmd_vel": "twist", "/cmd_car": "car"}
