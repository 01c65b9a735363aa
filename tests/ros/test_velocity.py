"""The one velocity type choice, hazards as a stop source, the newest-frame mailbox, the line
follower's frames from any camera, and the robot profiles: ROS-free checks."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from edgedrive.config import ConfigError
from edgedrive.control.collision import HazardStop, parse_hazard_types
from edgedrive.errors import UserError
from edgedrive.ros.latest import LatestSlot
from edgedrive.ros.velocity import (
    VelocityType,
    car_to_twist,
    mismatch_warning,
    mismatched_listeners,
    parse_velocity_type,
    resolve_cmd_type,
    twist_to_car,
)
from edgedrive.types import CarCommand, Image, Twist

T, S, C = VelocityType.TWIST, VelocityType.TWIST_STAMPED, VelocityType.CAR


def test_velocity_type_values_and_old_spellings():
    assert [str(k) for k in VelocityType] == ["twist", "twist_stamped", "car"]
    for text, kind in [
        ("twist", T),
        ("TWIST_STAMPED", S),
        ("stamped", S),
        ("geometry_msgs/msg/TwistStamped", S),
        ("geometry_msgs/Twist", T),
        ("edgedrive_msgs/msg/CarCommand", C),
        ("car", C),
    ]:
        assert parse_velocity_type(text, "x") is kind, text
    with pytest.raises(UserError, match=r"pilot: parameter cmd_type must be one of twist, "
                       r"twist_stamped, car, got 'ackermann'"):  # fmt: skip
        parse_velocity_type("ackermann", "pilot: parameter cmd_type")
    with pytest.raises(UserError, match="must be one of twist, twist_stamped, got 'car'"):
        parse_velocity_type("car", "diff_driver: parameter cmd_type", (T, S))


def test_cmd_type_wins_and_the_old_names_are_aliases():
    assert resolve_cmd_type("n", {}, T) is T
    assert resolve_cmd_type("n", {"cmd_type": "", "output": "car"}, T) is C  # pilot's output
    assert resolve_cmd_type("n", {"cmd_type": "", "car": True}, T) is C  # teleop's car
    assert resolve_cmd_type("n", {"cmd_type": "twist_stamped", "car": False}, T) is S
    with pytest.raises(UserError, match="n: cmd_type: twist_stamped, car: car disagree"):
        resolve_cmd_type("n", {"cmd_type": "twist_stamped", "car": True}, T)


def test_conversions_between_twist_and_car():
    assert car_to_twist(CarCommand(0.5, -1.0), 0.3, 2.0) == Twist(-0.3, 1.0)
    assert twist_to_car(Twist(0.15, -1.0), 0.3, 2.0) == CarCommand(-0.5, 0.5)
    assert twist_to_car(Twist(3.0, 9.0), 0.3, 2.0) == CarCommand(1.0, 1.0)  # clipped
    nan = twist_to_car(Twist(math.nan, 0.0), 0.3, 2.0)
    assert math.isnan(nan.throttle)  # kept for the consumer to refuse and count


def test_a_mismatch_is_a_listener_that_takes_only_another_type():
    subs = [
        ("/create3", "geometry_msgs/msg/TwistStamped"),
        ("/recorder", "geometry_msgs/msg/Twist"),
        ("/diff_driver", "geometry_msgs/msg/Twist"),
        ("/diff_driver", "geometry_msgs/msg/TwistStamped"),  # switches to what it finds
    ]
    others = mismatched_listeners("geometry_msgs/msg/Twist", subs)
    assert others == {"/create3": ["geometry_msgs/msg/TwistStamped"]}
    line = mismatch_warning("/cmd_vel", "geometry_msgs/msg/Twist", others)
    assert "TYPE MISMATCH on /cmd_vel" in line and line.endswith("set cmd_type: twist_stamped")
    assert mismatched_listeners("geometry_msgs/msg/TwistStamped", subs[:1]) == {}


def test_hazards_stop_until_the_hold_ends_or_an_all_clear():
    stop = HazardStop(parse_hazard_types("bump,cliff,wheel_drop", "p"), hold_s=0.5)
    assert stop.stop_reason(0.0) is None
    assert stop.update([1], 1.0) is True  # BUMP
    assert stop.stop_reason(1.4) == "hazard: bump"
    assert stop.stop_reason(1.6) is None  # a base that reports only while it lasts
    assert stop.update([4, 2], 2.0) is True
    assert stop.stop_reason(2.1) == "hazard: cliff, wheel_drop"
    assert stop.update([], 2.2) is False and stop.stop_reason(2.2) is None  # all clear
    assert stop.update([0, 3, 5], 3.0) is False  # backup limit, stall, proximity: the base's
    assert stop.stop_reason(3.0) is None
    assert stop.seen == {"bump": 1, "wheel_drop": 1, "cliff": 1, "backup_limit": 1,
                         "stall": 1, "object_proximity": 1}  # fmt: skip
    with pytest.raises(ConfigError, match="p: unknown hazard bumper; choose from"):
        parse_hazard_types("bump,bumper", "p")


def test_the_newest_item_wins_and_each_replaced_one_is_counted():
    slot: LatestSlot[int] = LatestSlot()
    assert slot.put(1) is False
    assert slot.put(2) is True and slot.put(3) is True
    assert slot.take(0.0) == 3 and slot.superseded == 2
    assert slot.take(0.0) is None  # taken once
    got: list[int | None] = []
    waiter = threading.Thread(target=lambda: got.append(slot.take(30.0)))
    waiter.start()
    slot.put(4)
    waiter.join(30.0)
    assert got == [4]
    slot.close()
    assert slot.take(30.0) is None  # closed: returns at once


# --- the line follower's frames from any camera ---------------------------------------------


def _line_frame(w: int, h: int, col: int) -> Image:
    data = np.full((h, w, 3), 200, np.uint8)
    data[:, max(col - 3, 0) : col + 3] = 30
    return Image(stamp=1.0, data=data, encoding="bgr8")


@pytest.mark.parametrize("camera", ["jetbot_224", "oakd_preview", "donkey_160x120"])
def test_a_camera_of_another_size_gives_the_line_in_its_own_pixels(camera):
    from edgedrive.camera import load_camera
    from edgedrive.perception.line import ThresholdLineDetector
    from edgedrive.ros.camera_line import CameraLineDetector, FrameSizeError

    spec = load_camera(camera)
    det = CameraLineDetector(ThresholdLineDetector(threshold=100.0), spec)
    col = spec.width // 3
    est_camera, est_contract = det.detect(_line_frame(spec.width, spec.height, col))
    assert not est_camera.lost
    assert abs(est_camera.x_px - (col - 0.5)) < 1.5  # the line's centre, in camera px
    assert det.top <= est_camera.y_px < det.bottom
    assert abs(est_contract.x_px - (col - 0.5) * 960 / spec.width) < 1.5 * 960 / spec.width
    with pytest.raises(FrameSizeError, match=rf"frame 960x544 px, but camera profile "
                       rf"'{camera}' expects {spec.width}x{spec.height} px"):  # fmt: skip
        det.detect(_line_frame(960, 544, 480))


def test_at_960x544_the_estimate_is_the_detectors_own():
    from edgedrive.camera import load_camera
    from edgedrive.perception.line import ThresholdLineDetector
    from edgedrive.ros.camera_line import CameraLineDetector

    inner = ThresholdLineDetector(threshold=100.0)
    det = CameraLineDetector(inner, load_camera("originbot_x3"))
    frame = _line_frame(960, 544, 300)
    camera, contract = det.detect(frame)
    own = inner.detect(frame.data)
    assert (camera.x_px, camera.y_px, camera.confidence) == (own.x_px, own.y_px, own.confidence)
    assert contract == camera


def test_an_onnx_model_reads_another_cameras_crop_resized_to_its_input(tmp_path):
    """A model whose output is the mean column of dark pixels, as the contract's xn: the
    node's crop and resize for a 224x224 camera give the line's column back."""
    from edgedrive.camera import load_camera
    from edgedrive.perception.line import OnnxLineDetector
    from edgedrive.ros.camera_line import CameraLineDetector

    model = dark_column_line_model(tmp_path / "line.onnx")
    spec = load_camera("jetbot_224")
    det = CameraLineDetector(OnnxLineDetector(model), spec)
    est, _ = det.detect(_line_frame(224, 224, 150))
    assert abs(est.x_px - 149.5) < 3.0, est


@pytest.mark.parametrize(("camera", "robot"), [("jetbot_224", "originbot"),
                                               ("oakd_preview", "turtlebot4")])  # fmt: skip
def test_pursuit_through_the_cameras_profile_follows_the_line(camera, robot):
    """Closed loop in the simulator: the threshold baseline on the camera's own frames and
    the pursuit controller back-projecting through the same profile stay on the oval."""
    from edgedrive.camera import load_camera
    from edgedrive.config import load_yaml
    from edgedrive.control import line as lc
    from edgedrive.perception.line import ThresholdLineDetector
    from edgedrive.ros.camera_line import CameraLineDetector
    from edgedrive.sim.simulator import Simulator

    spec = load_camera(camera)
    sim = Simulator("oval", robot=robot, camera=spec, condition="nominal", seed=0)
    config = lc.parse_line_config(load_yaml(lc.CONFIG_DIR / lc.PROFILES["pursuit"]))
    ctrl = lc.make_line_controller(config.model_copy(update={"camera": camera}))
    det = CameraLineDetector(ThresholdLineDetector(threshold=100.0), spec)
    obs = sim.reset()
    start = obs.truth.progress_m
    worst = 0.0
    for _ in range(int(10 * spec.rate_hz)):  # 10 simulated s
        est, _ = det.detect(obs.image)
        obs = sim.step(ctrl.step(est, obs.stamp))
        worst = max(worst, abs(obs.truth.cross_track_error_m))
    assert worst < 0.05, worst
    assert obs.truth.progress_m - start > 1.5  # m: it drove, not stood on the line


def dark_column_line_model(path, size: int = 56):
    """A line ONNX model (ImageNet input, size x size) whose xn is the mean column of the
    darkness (the negative part of the channel mean), and yn 0: the middle row."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    pos = ((np.arange(size) + 0.5) * 2.0 / size - 1.0).astype(np.float32).reshape(size, 1)
    inits = [
        numpy_helper.from_array(pos, "pos"),
        numpy_helper.from_array(np.ones((size, 1), np.float32), "ones"),
        numpy_helper.from_array(np.zeros((1, 1), np.float32), "zero"),
    ]
    nodes = [
        helper.make_node("ReduceMean", ["input"], ["grey"], axes=[1], keepdims=1),
        helper.make_node("Neg", ["grey"], ["neg"]),
        helper.make_node("Relu", ["neg"], ["dark"]),
        helper.make_node("ReduceMean", ["dark"], ["cols"], axes=[1, 2], keepdims=0),
        helper.make_node("MatMul", ["cols", "pos"], ["num"]),
        helper.make_node("MatMul", ["cols", "ones"], ["den"]),
        helper.make_node("Div", ["num", "den"], ["xn"]),
        helper.make_node("Concat", ["xn", "zero"], ["output"], axis=1),
    ]
    graph = helper.make_graph(
        nodes,
        "line",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 3, size, size])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, [1, 2])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


# --- the robot profiles ---------------------------------------------------------------------

ROBOT_PROFILES = ("tb4-signs", "tb4-line", "originbot-line", "donkey-pilot", "jetbot-line")


@pytest.mark.parametrize("name", ROBOT_PROFILES)
def test_each_robot_profile_loads_and_names_only_parameters_its_nodes_have(name):
    from edgedrive.ros.launch import load_profile
    from edgedrive.ros.nodes import resolve

    loaded, profile = load_profile(name)
    assert loaded == name
    for spec in profile.nodes:
        unknown = set(spec.parameters) - set(resolve(spec.node).defaults)
        assert not unknown, (spec.name, unknown)


def test_robot_profiles_speak_their_robots_command_type():
    from edgedrive.ros.launch import load_profile

    def types(name: str) -> tuple[dict[str, str], set[str]]:
        profile = load_profile(name)[1]
        stops = {s.topic: s.type for s in profile.stop_topics}
        kinds = {str(n.parameters["cmd_type"]) for n in profile.nodes if "cmd_type" in n.parameters}
        return stops, kinds

    for tb4 in ("tb4-line", "tb4-signs"):
        stops, kinds = types(tb4)
        assert stops == {"/cmd_vel": "twist_stamped"} and kinds == {"twist_stamped"}
        monitor = next(n for n in load_profile(tb4)[1].nodes if n.node == "collision_monitor")
        assert monitor.parameters["hazard_topic"] == "/hazard_detection"
        assert monitor.remap["cmd_vel"] == "/cmd_vel"
    assert types("originbot-line") == ({"/cmd_vel": "twist"}, {"twist"})
    assert types("donkey-pilot") == ({"/cmd_car": "car"}, {"car"})
    assert types("jetbot-line")[0] == {"/cmd_vel": "twist"}


def test_the_old_profile_names_are_aliases_and_up_list_says_so():
    from edgedrive.ros.launch import PROFILE_ALIASES, describe, load_profile

    assert PROFILE_ALIASES == {"robot-line": "originbot-line", "pilot-robot": "donkey-pilot"}
    for old, new in PROFILE_ALIASES.items():
        assert load_profile(old) == load_profile(new)
    rows = dict(describe())
    assert rows["robot-line"] == "alias of originbot-line (its older name)"
    assert rows["originbot-line"].endswith("[also: robot-line]")
    assert set(ROBOT_PROFILES) <= set(rows)


def test_the_launcher_writes_neutral_for_each_gone_node_and_an_error_stops_none():
    import io

    from edgedrive.ros.launch import Launcher, LaunchProfile, Running

    profile = LaunchProfile.model_validate(
        {"nodes": [{"name": n, "node": "m:C"} for n in ("a", "b", "c")]}
    )
    asked: list[str] = []

    def neutral(node, parameters):
        asked.append(node)
        if len(asked) == 1:
            raise OSError("no I2C today")
        return "neutral on sim" if len(asked) == 2 else None

    out = io.StringIO()
    launcher = Launcher(profile, out=out, stop_robot=lambda s: [], write_neutral=neutral)
    runs = [Running(spec, proc=None, started=0.0) for spec in profile.nodes]  # type: ignore[arg-type]
    launcher.neutral(runs)
    assert asked == ["m:C"] * 3  # the failure on a did not skip b and c
    text = out.getvalue()
    assert "ERROR: a: neutral not written to its board (OSError: no I2C today)" in text
    assert "[up] b: neutral on sim" in text and "c:" not in text


def test_stop_topics_take_twist_stamped_and_the_nodes_spellings():
    from edgedrive.ros.launch import StopTopic

    assert StopTopic(topic="/cmd_vel", type="twist_stamped").type == "twist_stamped"
    assert StopTopic(topic="/cmd_vel", type="stamped").type == "twist_stamped"
    with pytest.raises(ValueError, match="type"):
        StopTopic(topic="/cmd_vel", type="ackermann")


@pytest.mark.parametrize(
    "node", ["gamepad", "teleop_keyboard", "sign_controller", "sim_bridge", "camera"]
)
def test_every_number_parameter_of_these_nodes_has_a_range(node):
    """A rate of 1e9 Hz or a max_speed of 1e308 m/s refuses to start the node, named."""
    from edgedrive.ros.nodes import resolve
    from edgedrive.ros.runner import check_parameter, range_of

    cls = resolve(node)
    numbers = {
        k: v
        for k, v in cls.defaults.items()
        if isinstance(v, (int, float)) and not isinstance(v, bool)
    }
    assert numbers, node
    for key, default in numbers.items():
        bound = range_of(key, cls.ranges)
        assert bound is not None, (node, key)
        check_parameter(node, key, default, default, bound)  # the default lies inside
        with pytest.raises(UserError, match=rf"{node}: parameter {key} must be"):
            check_parameter(node, key, default, type(default)(bound.hi * 2 + 1), bound)
