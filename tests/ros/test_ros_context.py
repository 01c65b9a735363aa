"""The project's one ROS 2 init helper: discovery kept on this host; two processes talk over DDS."""

from __future__ import annotations

import os
import socket
import sys
import time

import pytest

from edgedrive.ros.context import (
    RANGE_VAR,
    RosUnavailableError,
    describe_discovery,
    discovery_environment,
    import_rclpy,
)
from ros_support import domain_id, interfaces, start_python


def test_discovery_is_kept_on_this_host_unless_the_user_chose_a_range():
    env: dict[str, str] = {}
    assert discovery_environment(env) == {RANGE_VAR: "LOCALHOST"}
    assert env[RANGE_VAR] == "LOCALHOST"
    for user in (
        {RANGE_VAR: "SUBNET"},
        {"ROS_STATIC_PEERS": "192.168.1.5"},
        {"ROS_LOCALHOST_ONLY": "0"},
        {"ROS_DISCOVERY_SERVER": "127.0.0.1:11811"},  # a TurtleBot 4's discovery server
    ):
        env = dict(user)
        assert discovery_environment(env) == {}
        assert env == user  # the user's choice stands, nothing added


@pytest.mark.parametrize("distro", ["humble", "Humble", "foxy"])
def test_humble_has_no_discovery_range_so_localhost_only_is_set(distro):
    env = {"ROS_DISTRO": distro}
    assert discovery_environment(env) == {"ROS_LOCALHOST_ONLY": "1"}
    assert RANGE_VAR not in env  # it would do nothing there, silently
    assert describe_discovery(env).endswith("this host only")
    env = {"ROS_DISTRO": "jazzy"}
    assert discovery_environment(env) == {RANGE_VAR: "LOCALHOST"}


@pytest.mark.parametrize(
    ("env", "said"),
    [
        ({RANGE_VAR: "LOCALHOST"}, "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: this host only"),
        ({RANGE_VAR: "SUBNET"}, "the local subnet"),
        ({RANGE_VAR: "OFF", "ROS_STATIC_PEERS": "10.0.0.2"}, "off: only ROS_STATIC_PEERS"),
        ({"ROS_DISCOVERY_SERVER": "10.0.0.2:11811"}, "a Fast DDS discovery server"),
        ({}, "Fast DDS's default (every interface, multicast)"),
    ],
)
def test_the_discovery_in_force_is_said_in_words(env, said):
    assert said in describe_discovery(env)


def test_missing_rclpy_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "rclpy", None)  # import rclpy now raises ImportError
    with pytest.raises(RosUnavailableError, match=r"edgedrive\[ros\]"):
        import_rclpy()


def test_the_suite_runs_in_a_loopback_only_namespace():
    """Under tools/loopback-only (make test), the only interface is lo, and it is up."""
    if os.environ.get("EDGEDRIVE_LOOPBACK_ONLY") != "1":
        pytest.skip("not started through tools/loopback-only")
    assert interfaces() == ["lo"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # lo is up: a datagram to itself
        s.bind(("127.0.0.1", 0))
        s.settimeout(2)
        s.sendto(b"ping", s.getsockname())
        assert s.recv(4) == b"ping"


PUBLISHER = """
import time
from edgedrive.ros.context import ros_context
from std_msgs.msg import String
import os
with ros_context(domain_id=int(os.environ["ROS_DOMAIN_ID"])) as ctx:
    import rclpy
    node = rclpy.create_node("edgedrive_test_pub", context=ctx)
    pub = node.create_publisher(String, "edgedrive_test/chat", 10)
    print(os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"), flush=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 20:
        pub.publish(String(data="hello"))
        time.sleep(0.05)
"""


@pytest.mark.ros
def test_two_processes_talk_over_dds():
    from std_msgs.msg import String

    from edgedrive.ros.context import ros_context

    proc = start_python(PUBLISHER)
    got: list[str] = []
    try:
        with ros_context(domain_id=domain_id()) as ctx:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor

            node = rclpy.create_node("edgedrive_test_sub", context=ctx)
            node.create_subscription(
                String, "edgedrive_test/chat", lambda m: got.append(m.data), 10
            )
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            t0 = time.monotonic()
            while not got and time.monotonic() - t0 < 15 and proc.poll() is None:
                ex.spin_once(timeout_sec=0.1)
            ex.shutdown()
            node.destroy_node()
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=10)
    assert got and got[0] == "hello", f"nothing received; publisher said: {err[-2000:]}"
    assert out.splitlines()[0] == "LOCALHOST"  # the helper set the range in the node process
