"""edgedrive's Fast DDS transport profile: who chooses it, what it says, and that it carries
1.5 MB camera frames whole between two processes (docs/ros.md, "Camera frames over DDS")."""

from __future__ import annotations

import re
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from edgedrive.errors import UserError
from edgedrive.ros.context import (
    APPLIED_VAR,
    CWD_PROFILE,
    PROFILE_VAR,
    PROFILE_VAR_V3,
    SHM_SEGMENT_BYTES,
    SWITCH_VAR,
    announce,
    fastdds_profile_xml,
    transport_environment,
)

FRAME_BYTES = 960 * 544 * 3  # one raw 960x544 bgr8 frame
NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def _choose(tmp_path: Path, env: dict[str, str]):
    return transport_environment(env, cwd=tmp_path, directory=tmp_path / "profiles")


def test_edgedrive_applies_its_profile_when_the_user_set_nothing(tmp_path):
    env: dict[str, str] = {}
    choice = _choose(tmp_path, env)
    assert choice.source == "edgedrive"
    assert env[PROFILE_VAR] == env[PROFILE_VAR_V3] == env[APPLIED_VAR] == choice.profile
    assert Path(choice.profile).read_text() == fastdds_profile_xml()
    assert choice.profile in choice.message
    assert f"{SHM_SEGMENT_BYTES >> 20} MB segments" in choice.message
    # A child process inherits the environment: the same profile, still named edgedrive's.
    again = _choose(tmp_path, env)
    assert (again.source, again.profile) == ("edgedrive", choice.profile)


@pytest.mark.parametrize(
    "user",
    [
        {PROFILE_VAR: "/robot/fastdds.xml"},
        {PROFILE_VAR_V3: "/robot/fastdds.xml"},
        {"FASTDDS_BUILTIN_TRANSPORTS": "LARGE_DATA"},
        {"RMW_FASTRTPS_USE_QOS_FROM_XML": "1"},
    ],
)
def test_the_users_fast_dds_settings_win(tmp_path, user):
    env = dict(user)
    choice = _choose(tmp_path, env)
    assert choice.source == "user"
    assert env == user  # nothing added, nothing changed
    ((var, value),) = user.items()
    assert f"{var}={value}" in choice.message
    assert not (tmp_path / "profiles").exists()


def test_a_profile_in_the_working_directory_wins_unless_fast_dds_skips_it(tmp_path):
    (tmp_path / CWD_PROFILE).write_text("<dds/>")
    env: dict[str, str] = {}
    choice = _choose(tmp_path, env)
    assert (choice.source, env) == ("user", {})
    assert str(tmp_path / CWD_PROFILE) in choice.message
    env = {"SKIP_DEFAULT_XML_FILE": "1"}
    assert _choose(tmp_path, env).source == "edgedrive"


@pytest.mark.parametrize("rmw", ["rmw_cyclonedds_cpp", "rmw_zenoh_cpp"])
def test_another_rmw_is_left_alone_and_said_so(tmp_path, rmw):
    env = {"RMW_IMPLEMENTATION": rmw}
    choice = _choose(tmp_path, env)
    assert choice.source == "other-rmw" and choice.profile is None
    assert env == {"RMW_IMPLEMENTATION": rmw}
    assert rmw in choice.message and "does not apply" in choice.message


def test_fast_dds_under_its_own_rmw_name_gets_the_profile(tmp_path):
    env = {"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    assert _choose(tmp_path, env).source == "edgedrive"


def test_off_leaves_fast_dds_at_its_defaults_and_a_bad_value_names_the_variable(tmp_path):
    env = {SWITCH_VAR: "off"}
    choice = _choose(tmp_path, env)
    assert (choice.source, env) == ("off", {SWITCH_VAR: "off"})
    with pytest.raises(UserError, match=rf"{SWITCH_VAR}='shm'.*auto, udp, off"):
        _choose(tmp_path, {SWITCH_VAR: "shm"})


def test_a_child_s_own_switch_holds_over_the_profile_it_inherited(tmp_path):
    """An edgedrive process's children inherit its profile variables; a child started with
    EDGEDRIVE_DDS_PROFILE=off (or udp) gets what it asked for, not the parent's profile. A
    foreign-camera test got edgedrive's profile this way, and no frame was lost."""
    parent: dict[str, str] = {}
    first = _choose(tmp_path, parent)
    off = _choose(tmp_path, {**parent, SWITCH_VAR: "off"})
    assert off.source == "off"
    child = {**parent, SWITCH_VAR: "off"}
    _choose(tmp_path, child)
    assert child == {SWITCH_VAR: "off"}
    udp = {**parent, SWITCH_VAR: "udp"}
    choice = _choose(tmp_path, udp)
    assert choice.source == "edgedrive" and choice.profile != first.profile
    assert Path(choice.profile).read_text() == fastdds_profile_xml(shm=False)
    # The user's own file in a child still wins, marker or not.
    mine = {**parent, PROFILE_VAR: "/robot/fastdds.xml"}
    assert _choose(tmp_path, mine).source == "user"


def test_udp_alone_has_no_shared_memory_and_warns_under_localhost(tmp_path):
    env = {SWITCH_VAR: "udp", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    choice = _choose(tmp_path, env)
    types = [t.text for t in ET.parse(choice.profile).getroot().iter(f"{NS}type")]
    assert types == ["UDPv4"]
    assert "LOCALHOST" in choice.message
    env = {SWITCH_VAR: "udp", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert "LOCALHOST" not in _choose(tmp_path, env).message


def _xsd() -> Path | None:
    for base in {Path(sys.prefix), Path(sys.executable).resolve().parent.parent}:
        if (base / "share" / "fastRTPS_profiles.xsd").is_file():
            return base / "share" / "fastRTPS_profiles.xsd"
    return None


def test_the_profile_is_xml_with_elements_fast_dds_declares():
    root = ET.fromstring(fastdds_profile_xml())
    assert root.tag == f"{NS}dds"
    shm = [d for d in root.iter(f"{NS}transport_descriptor") if d.findtext(f"{NS}type") == "SHM"]
    assert len(shm) == 1
    assert int(shm[0].findtext(f"{NS}segment_size")) >= 8 * FRAME_BYTES  # frames in flight
    participant = root.find(f"{NS}profiles/{NS}participant")
    assert participant.get("is_default_profile") == "true"
    used = [t.text for t in participant.iter(f"{NS}transport_id")]
    declared = [d.findtext(f"{NS}transport_id") for d in root.iter(f"{NS}transport_descriptor")]
    assert used == declared == ["edgedrive_shm", "edgedrive_udp"]  # UDP kept for other hosts
    xsd = _xsd()
    if xsd is None:
        pytest.skip("Fast DDS's fastRTPS_profiles.xsd is not in this environment")
    names = set(re.findall(r'<xs:element name="([A-Za-z_]+)"', xsd.read_text()))
    tags = {e.tag.removeprefix(NS) for e in root.iter()}
    assert tags <= names, f"not in Fast DDS's schema: {sorted(tags - names)}"


def test_the_choice_is_announced_once(capsys):
    choice = transport_environment({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"})
    announce(choice)
    announce(choice)
    err = capsys.readouterr().err
    assert err.count("DDS transport:") == 1 and "rmw_cyclonedds_cpp" in err


# --- over DDS ------------------------------------------------------------------------------

SEGMENTS = """
import os
from edgedrive.ros.context import ros_context
with ros_context(domain_id=int(os.environ["ROS_DOMAIN_ID"])) as ctx:
    import rclpy
    from sensor_msgs.msg import Image
    node = rclpy.create_node("edgedrive_test_segments", context=ctx)
    node.create_publisher(Image, "edgedrive_test/segments", 1)
    maps = open("/proc/self/maps").read().split()
    segs = sorted({w for w in maps if w.startswith("/dev/shm/fastrtps_") and "port" not in w})
    print(" ".join(str(os.path.getsize(s)) for s in segs), flush=True)
    node.destroy_node()
"""


@pytest.mark.ros
def test_fast_dds_loads_the_profile_and_makes_segments_of_its_size():
    from ros_support import start_python

    proc = start_python(SEGMENTS)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-2000:]
    assert "XMLPARSER" not in err and "edgedrive's Fast DDS profile" in err
    sizes = [int(x) for x in out.split()]
    assert any(s >= SHM_SEGMENT_BYTES for s in sizes), f"segment sizes {sizes}, stderr {err}"


CAMERA = """
import os, threading
import numpy as np
from edgedrive.ros.context import ros_context
from edgedrive.ros.qos import command_qos, sensor_qos
n, period = N_FRAMES, PERIOD_S
with ros_context(domain_id=int(os.environ["ROS_DOMAIN_ID"])) as ctx:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image
    from std_msgs.msg import Int32
    node = rclpy.create_node("edgedrive_test_camera", context=ctx)
    pub = node.create_publisher(Image, "edgedrive_test/frames", sensor_qos())
    done = node.create_publisher(Int32, "edgedrive_test/sent", command_qos())
    go = threading.Event()
    node.create_subscription(Int32, "edgedrive_test/go", lambda _: go.set(), command_qos())
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    msg = Image(height=544, width=960, encoding="bgr8", step=960 * 3)
    data = np.random.default_rng(0).integers(0, 255, 960 * 544 * 3, np.uint8)
    msg.data = data.tobytes()
    # Warm-up frames until the reader says it hears them (best effort drops the first ones
    # while discovery settles), then n numbered frames.
    while not go.is_set():
        msg.header.frame_id = "warm-up"
        pub.publish(msg)
        ex.spin_once(timeout_sec=0.1)
    for k in range(n):
        msg.header.frame_id = str(k)
        pub.publish(msg)
        ex.spin_once(timeout_sec=period)
    done.publish(Int32(data=n))
    while done.get_subscription_count() and ctx.ok():
        ex.spin_once(timeout_sec=0.1)
"""


@pytest.mark.ros
def test_raw_frames_best_effort_arrive_complete_between_two_edgedrive_processes():
    """60 raw 960x544 frames (1.5 MB, best effort as a camera driver publishes them) all
    arrive: by count, not by rate. Fast DDS's default transport lost a third to a half."""
    from std_msgs.msg import Int32

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.qos import command_qos, sensor_qos
    from ros_support import domain_id, start_python

    n = 60
    cam = start_python(CAMERA.replace("N_FRAMES", str(n)).replace("PERIOD_S", "0.05"))
    frames: list[str] = []
    sizes: set[int] = set()
    sent: list[int] = []
    try:
        with ros_context(domain_id=domain_id()) as ctx:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
            from sensor_msgs.msg import Image

            node = rclpy.create_node("edgedrive_test_frames", context=ctx)
            go = node.create_publisher(Int32, "edgedrive_test/go", command_qos())

            def on_frame(msg: Image) -> None:
                frames.append(msg.header.frame_id)
                sizes.add(len(msg.data))

            # Best effort as the camera, with room for every frame: a reader's history of 1
            # would let a busy test replace a frame before taking it, which is not transport.
            frame_qos = sensor_qos()
            frame_qos.depth = 2 * n
            node.create_subscription(Image, "edgedrive_test/frames", on_frame, frame_qos)
            node.create_subscription(
                Int32, "edgedrive_test/sent", lambda m: sent.append(m.data), command_qos()
            )
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            t_end = time.monotonic() + 120  # a bound for a wedged camera, not a timing
            while not sent and cam.poll() is None and time.monotonic() < t_end:
                if frames and go.get_subscription_count():
                    go.publish(Int32(data=1))
                ex.spin_once(timeout_sec=0.05)
            t_tail = time.monotonic() + 5  # frames still on their way behind the count
            while sum(f != "warm-up" for f in frames) < n and time.monotonic() < t_tail:
                ex.spin_once(timeout_sec=0.05)
            ex.shutdown()
            node.destroy_node()
    finally:
        cam.terminate()
        _, err = cam.communicate(timeout=20)
    assert sent == [n], f"the camera did not finish: {err[-2000:]}"
    numbered = [f for f in frames if f != "warm-up"]
    missing = sorted(set(map(str, range(n))) - set(numbered), key=int)
    assert not missing, f"{len(missing)} of {n} frames lost: {missing}"
    assert sizes == {FRAME_BYTES}
