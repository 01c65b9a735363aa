"""edgedrive_msgs (built by tools/build-msgs): the types import with the documented fields, their
CDR matches rosbags' for the bag types, and a topic and a service carry them between processes."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from edgedrive.data.bag_messages import typestore
from edgedrive.messages import CAR_COMMAND, CUSTOM_MSGS, GROUND_TRUTH
from ros_support import domain_id, start_python

REPO = Path(__file__).resolve().parents[2]
SOURCES = REPO / "ros_interfaces" / "edgedrive_msgs"

rclpy = pytest.importorskip("rclpy", reason="ROS 2 is not installed (the ros extra)")


@pytest.fixture(scope="module")
def msgs() -> Any:
    from edgedrive.ros.interfaces import import_msgs

    return import_msgs()  # not built: fails, saying to run tools/build-msgs


def test_the_msg_files_are_the_bag_definitions():
    """The .msg files and the text written into bags as MCAP schemas are one definition."""
    for name, text in CUSTOM_MSGS.items():
        assert (SOURCES / "msg" / f"{name.rsplit('/', 1)[1]}.msg").read_text() == text


def test_a_missing_build_says_to_run_build_msgs(monkeypatch):
    from edgedrive.ros.interfaces import InterfacesUnavailableError, import_msgs

    monkeypatch.setitem(sys.modules, "edgedrive_msgs", None)  # import now raises ImportError
    with pytest.raises(InterfacesUnavailableError, match="tools/build-msgs"):
        import_msgs()


def test_the_types_import_with_their_fields(msgs):
    m, srv, action = msgs.msg, msgs.srv, msgs.action
    assert m.SignDetections.get_fields_and_field_types() == {
        "header": "std_msgs/Header",
        "detections": "sequence<edgedrive_msgs/SignDetection>",
    }
    assert m.SignDetection.get_fields_and_field_types() == {
        "class_name": "string",
        "class_id": "int32",
        "score": "float",
        "x_min": "float",
        "y_min": "float",
        "x_max": "float",
        "y_max": "float",
    }
    assert m.Command2D.get_fields_and_field_types() == {
        "header": "std_msgs/Header",
        "x": "double",
        "y": "double",
    }
    assert srv.PredictCommand.Request.get_fields_and_field_types() == {
        "image": "sensor_msgs/CompressedImage"
    }
    assert srv.PredictCommand.Response.get_fields_and_field_types() == {
        "commands": "edgedrive_msgs/Command2D"
    }
    # irobot_create_msgs/action/RotateAngle's fields and default.
    goal = action.RotateAngle.Goal()
    assert goal.get_fields_and_field_types() == {"angle": "float", "max_rotation_speed": "float"}
    assert goal.max_rotation_speed == pytest.approx(1.9)
    assert action.RotateAngle.Result.get_fields_and_field_types() == {
        "pose": "geometry_msgs/PoseStamped"
    }
    assert action.RotateAngle.Feedback.get_fields_and_field_types() == {
        "remaining_angle_travel": "float"
    }


# --- CDR: rclpy (Fast CDR) against rosbags, for the types recorded in bags ----------------------

_SIZES = {"bool": 1, "int8": 1, "uint8": 1, "int32": 4, "uint32": 4, "float32": 4, "float64": 8}


def _padding(msg: Any, typename: str) -> set[int]:
    """Byte offsets of CDR alignment padding in the serialization of ``msg`` (a rosbags message
    of flat fields: primitives, strings and nested messages). Fast CDR leaves these bytes
    uninitialized, rosbags writes zeros; neither carries data."""
    pad: set[int] = set()
    pos = 0  # relative to the end of the 4-byte encapsulation header

    def align(n: int) -> None:
        nonlocal pos
        while pos % n:
            pad.add(4 + pos)
            pos += 1

    def walk(value: Any, name: str) -> None:
        nonlocal pos
        for field, (kind, detail) in typestore().fielddefs[name][1]:
            if kind.name == "NAME":
                walk(getattr(value, field), detail)
            elif detail[0] == "string":
                align(4)
                pos += 4 + len(getattr(value, field).encode()) + 1
            else:
                align(_SIZES[detail[0]])
                pos += _SIZES[detail[0]]

    walk(msg, typename)
    return pad


def _same_bytes_but_padding(ours: bytes, theirs: bytes, pad: set[int]) -> None:
    assert len(ours) == len(theirs)
    assert all(theirs[i] == 0 for i in pad)  # what rosbags writes there
    diff = [i for i in range(len(ours)) if ours[i] != theirs[i] and i not in pad]
    assert not diff, f"bytes differ at {diff}: {ours.hex()} vs {theirs.hex()}"


def _same(a: Any, b: Any) -> bool:
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


HEADERS = [  # frame_id lengths 0..4 give every alignment of what follows
    (0, 0, ""),
    (1, 999_999_999, "m"),
    (1_700_000_000, 5, "map"),
    (2_147_483_647, 123_456_789, "odom"),
    (42, 1, "base_link"),
]


@pytest.mark.parametrize(("sec", "nanosec", "frame"), HEADERS)
def test_car_command_cdr_is_rosbags(msgs, sec, nanosec, frame):
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Header

    store = typestore()
    t = store.types
    values = {"steering": 0.375, "throttle": -1.0}
    theirs_msg = t[CAR_COMMAND](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame
        ),
        **values,
    )
    ours_msg = msgs.msg.CarCommand(
        header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame), **values
    )
    ours = bytes(serialize_message(ours_msg))
    theirs = bytes(store.serialize_cdr(theirs_msg, CAR_COMMAND))
    _same_bytes_but_padding(ours, theirs, _padding(theirs_msg, CAR_COMMAND))
    assert store.deserialize_cdr(ours, CAR_COMMAND) == theirs_msg
    assert deserialize_message(theirs, msgs.msg.CarCommand) == ours_msg


TRUTHS = [
    {
        "x": 1.25,
        "y": -0.5,
        "yaw": math.pi,
        "cross_track_error_m": 0.012,
        "heading_error_rad": -0.1,
        "progress_m": 12.5,
        "lap": 3,
        "line_visible": True,
        "line_x_px": 80.5,
        "line_y_px": 31.0,
        "world": "oval.yaml",
        "condition": "nominal",
    },
    {
        "x": -0.0,
        "y": 1e300,
        "yaw": -1e-300,
        "cross_track_error_m": math.nan,
        "heading_error_rad": math.inf,
        "progress_m": 0.0,
        "lap": -2_147_483_648,
        "line_visible": False,
        "line_x_px": math.nan,
        "line_y_px": math.nan,
        "world": "",
        "condition": "dim_ünïcode",
    },
]


@pytest.mark.parametrize("truth", TRUTHS)
@pytest.mark.parametrize(("sec", "nanosec", "frame"), HEADERS)
def test_ground_truth_cdr_is_rosbags(msgs, truth, sec, nanosec, frame):
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Header

    store = typestore()
    t = store.types
    theirs_msg = t[GROUND_TRUTH](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame
        ),
        **truth,
    )
    ours_msg = msgs.msg.GroundTruth(
        header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame), **truth
    )
    ours = bytes(serialize_message(ours_msg))
    theirs = bytes(store.serialize_cdr(theirs_msg, GROUND_TRUTH))
    _same_bytes_but_padding(ours, theirs, _padding(theirs_msg, GROUND_TRUTH))

    back = store.deserialize_cdr(ours, GROUND_TRUTH)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (
        sec,
        nanosec,
        frame,
    )
    ours_back = deserialize_message(theirs, msgs.msg.GroundTruth)
    assert ours_back.header == ours_msg.header
    for field, value in truth.items():
        assert _same(getattr(back, field), value), field
        assert _same(getattr(ours_back, field), value), field


# --- over DDS, between two processes ------------------------------------------------------------

DETECTIONS_PUBLISHER = """
import os
import time

from edgedrive.ros.context import ros_context
from edgedrive.ros.interfaces import import_msgs

m = import_msgs().msg
with ros_context(domain_id=int(os.environ["ROS_DOMAIN_ID"])) as ctx:
    import rclpy

    node = rclpy.create_node("edgedrive_test_detections", context=ctx)
    pub = node.create_publisher(m.SignDetections, "edgedrive_test/detections", 10)
    msg = m.SignDetections()
    msg.header.frame_id = "camera"
    msg.header.stamp.sec = 7
    msg.header.stamp.nanosec = 250_000_000
    msg.detections = [
        m.SignDetection(class_name="left_turn", class_id=1, score=0.875,
                        x_min=10.0, y_min=20.5, x_max=110.0, y_max=140.25),
        m.SignDetection(class_name="stop", class_id=7, score=0.5,
                        x_min=500.0, y_min=0.0, x_max=959.0, y_max=543.0),
    ]
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30:
        pub.publish(msg)
        time.sleep(0.05)
"""


def _spin_until(ctx: Any, node: Any, done: Any, timeout_s: float, proc: Any) -> None:
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t0 = time.monotonic()
    while not done() and time.monotonic() - t0 < timeout_s and proc.poll() is None:
        ex.spin_once(timeout_sec=0.1)
    ex.shutdown()


def _stop(proc: Any) -> str:
    proc.terminate()
    try:
        _, err = proc.communicate(timeout=10)
    except Exception:
        proc.kill()
        _, err = proc.communicate()
    return err[-2000:]


@pytest.mark.ros
def test_sign_detections_cross_processes(msgs):
    from edgedrive.ros.context import ros_context

    proc = start_python(DETECTIONS_PUBLISHER)
    got: list[Any] = []
    try:
        with ros_context(domain_id=domain_id()) as ctx:
            node = rclpy.create_node("edgedrive_test_detections_sub", context=ctx)
            node.create_subscription(
                msgs.msg.SignDetections, "edgedrive_test/detections", got.append, 10
            )
            _spin_until(ctx, node, lambda: got, 20, proc)
            node.destroy_node()
    finally:
        err = _stop(proc)
    assert got, f"no detections received; the publisher said: {err}"
    msg = got[0]
    assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec) == (
        "camera",
        7,
        250_000_000,
    )
    assert [(d.class_name, d.class_id) for d in msg.detections] == [("left_turn", 1), ("stop", 7)]
    first = msg.detections[0]
    assert (first.score, first.x_min, first.y_min, first.x_max, first.y_max) == (
        0.875,
        10.0,
        20.5,
        110.0,
        140.25,
    )


PREDICT_SERVER = """
import os
import time

from edgedrive.ros.context import ros_context
from edgedrive.ros.interfaces import import_msgs

srv = import_msgs().srv
with ros_context(domain_id=int(os.environ["ROS_DOMAIN_ID"])) as ctx:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    def predict(request, response):
        # A stand-in model: throttle from the image size, steering from its format.
        response.commands.header = request.image.header
        response.commands.x = len(request.image.data) / 1000.0
        response.commands.y = -0.25 if request.image.format == "jpeg" else 0.0
        return response

    node = rclpy.create_node("edgedrive_test_predict_server", context=ctx)
    node.create_service(srv.PredictCommand, "edgedrive_test/predict_command", predict)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30:
        ex.spin_once(timeout_sec=0.1)
"""


@pytest.mark.ros
def test_predict_command_service_cross_processes(msgs):
    from edgedrive.ros.context import ros_context

    proc = start_python(PREDICT_SERVER)
    response: list[Any] = []
    try:
        with ros_context(domain_id=domain_id()) as ctx:
            node = rclpy.create_node("edgedrive_test_predict_client", context=ctx)
            client = node.create_client(msgs.srv.PredictCommand, "edgedrive_test/predict_command")
            assert client.wait_for_service(timeout_sec=20), "the service never appeared"
            request = msgs.srv.PredictCommand.Request()
            request.image.header.frame_id = "camera"
            request.image.header.stamp.sec = 3
            request.image.format = "jpeg"
            request.image.data = bytes(range(256)) * 2
            # wait_for_service sees the server's request reader; the server may not have matched
            # the client's response reader yet, and then that response is lost (a DDS discovery
            # race of ROS 2 services): a call without an answer in 5 s is made again.
            for _ in range(4):
                future = client.call_async(request)
                future.add_done_callback(lambda f: response.append(f.result()))
                _spin_until(ctx, node, lambda: response, 5, proc)
                if response:
                    break
            node.destroy_node()
    finally:
        err = _stop(proc)
    assert response, f"no response; the server said: {err}"
    commands = response[0].commands
    assert (commands.header.frame_id, commands.header.stamp.sec) == ("camera", 3)
    assert (commands.x, commands.y) == (0.512, -0.25)


@pytest.mark.parametrize(
    ("encoding", "shape", "dtype"),
    [
        ("bgr8", (544, 960, 3), np.uint8),
        ("mono8", (7, 5), np.uint8),
        ("mono16", (6, 9), np.uint16),
        ("32FC1", (3, 4), np.float32),
        ("nv12", (6, 8), np.uint8),
    ],
)
def test_a_frame_serialized_by_image_cdr_is_rclpys_message(encoding, shape, dtype):
    """The cameras publish frames pre-serialized; rclpy reads back what it would have sent."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image as ImageMsg

    from edgedrive import messages as m
    from edgedrive.ros.msgs import image_cdr, rclpy_classes
    from edgedrive.types import Image

    rng = np.random.default_rng(len(encoding))
    data = (rng.random(shape) * 200).astype(dtype)
    img = Image(stamp=1_700_000_000.123456789, data=data, encoding=encoding, frame_id="cam_opt")
    ours = deserialize_message(image_cdr(img), ImageMsg)
    theirs = deserialize_message(serialize_message(m.image_to_msg(img, rclpy_classes())), ImageMsg)
    assert ours == theirs
    back = m.image_from_msg(ours)
    assert back.encoding == encoding and np.array_equal(back.data, data)
    assert back.stamp == pytest.approx(img.stamp, abs=1e-9) and back.frame_id == "cam_opt"
