"""`edgedrive up`: profiles validated; nodes started, watched, stopped; a dead node stops the robot."""

from __future__ import annotations

import io
import os
import threading
import time
from pathlib import Path

import pytest

from edgedrive.config import ConfigError, validate
from edgedrive.ros.launch import Launcher, LaunchProfile, StopTopic, load_profile, node_command
from ros_support import domain_id, node_env

TESTS = str(Path(__file__).parents[1])


def _profile(nodes: list[dict], **kw) -> LaunchProfile:
    return LaunchProfile.model_validate({"nodes": nodes, "grace_s": 5.0, **kw})


def test_profile_errors_name_the_field(tmp_path):
    bad = tmp_path / "p.yaml"
    bad.write_text("nodes:\n  - name: a\n    node: x:Y\n    parmeters: {}\n")
    with pytest.raises(ConfigError, match=r"p\.yaml.*parmeters"):
        load_profile(bad)
    bad.write_text("nodes:\n  - {name: a, node: 'x:Y'}\n  - {name: a, node: 'x:Z'}\n")
    with pytest.raises(ConfigError, match="repeated: a"):
        load_profile(bad)
    with pytest.raises(ConfigError, match="no such launch profile"):
        load_profile("no_such_profile")


def test_node_command_carries_name_remaps_and_sim_time(tmp_path):
    spec = _profile([{"name": "lf", "node": "m:C", "remap": {"image_raw": "/cam/image"}}]).nodes[0]
    cmd = node_command(spec, tmp_path / "lf.yaml", use_sim_time=True)
    text = " ".join(cmd)
    assert cmd[1] == "-c" and "del sys.path[0]" in cmd[2]  # the current folder never imports
    assert "node m:C --ros-args -r __node:=lf" in text
    assert "-r image_raw:=/cam/image" in text and "-p use_sim_time:=true" in text


def test_stop_topics_name_their_type_and_stop_topic_stays_one_twist(tmp_path):
    assert _profile([{"name": "a", "node": "m:C"}]).stop_topics == [StopTopic(topic="/cmd_vel")]
    old = _profile([{"name": "a", "node": "m:C"}], stop_topic="/robot/cmd_vel")
    assert old.stop_topics == [StopTopic(topic="/robot/cmd_vel", type="twist")]
    both = _profile(
        [{"name": "a", "node": "m:C"}],
        stop_topics=[{"topic": "/cmd_vel"}, {"topic": "/cmd_car", "type": "car"}],
    )
    assert [(s.topic, s.type) for s in both.stop_topics] == [
        ("/cmd_vel", "twist"),
        ("/cmd_car", "car"),
    ]
    bad = tmp_path / "p.yaml"
    for text, error in [
        ("stop_topics:\n  - {topic: /cmd_car, type: ackermann}\n", r"stop_topics\[0\]\.type"),
        ("stop_topics:\n  - {topic: /cmd_car, kind: car}\n", "kind"),
        ("stop_topics:\n  - {topic: 'cmd car'}\n", r"stop_topics\[0\]\.topic"),
        ("stop_topics: []\n", "stop_topics"),
        ("stop_topics:\n  - {topic: /c}\n  - {topic: /c, type: car}\n", "repeated: /c"),
        ("stop_topic: /a\nstop_topics:\n  - {topic: /b}\n", "not both"),
    ]:
        bad.write_text("nodes:\n  - {name: a, node: 'x:Y'}\n" + text)
        with pytest.raises(ConfigError, match=error):
            load_profile(bad)


def test_a_failed_stop_is_reported_and_the_nodes_still_stopped():
    def broken(stops):
        raise RuntimeError("no DDS today")

    out = io.StringIO()
    launcher = Launcher(_profile([{"name": "a", "node": "m:C"}]), out=out, stop_robot=broken)
    launcher.send_stop("a node ended")  # must not raise: the node stops come after it
    assert "ERROR: the zero command was not sent (RuntimeError: no DDS today)" in out.getvalue()


def test_the_car_zero_is_steering_0_throttle_0_stamped_now():
    pytest.importorskip("rclpy")
    from edgedrive.ros.launch import zero_message

    car = zero_message("car")
    assert (car.steering, car.throttle) == (0.0, 0.0)
    assert car.header.frame_id == "base_link"
    assert abs(car.header.stamp.sec + car.header.stamp.nanosec * 1e-9 - time.time()) < 5
    twist = zero_message("twist")
    assert (twist.linear.x, twist.linear.y, twist.angular.z) == (0.0, 0.0, 0.0)


def _launcher(nodes: list[dict], stopped: list[str]) -> tuple[Launcher, io.StringIO]:
    out = io.StringIO()
    env = node_env(PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]))
    launcher = Launcher(_profile(nodes), env=env, out=out, stop_robot=stopped.append)
    return launcher, out


@pytest.mark.ros
def test_a_dead_node_is_reported_and_the_robot_stopped():
    stopped: list[str] = []
    launcher, out = _launcher(
        [
            {"name": "talker", "node": "ros_test_nodes:Talker", "parameters": {"speed": 0.3}},
            {"name": "crasher", "node": "ros_test_nodes:Crasher", "parameters": {"after_s": 1.0}},
        ],
        stopped,
    )
    t0 = time.monotonic()
    status = launcher.run(threading.Event())
    text = out.getvalue()
    assert status == 1, text
    # Once when the crasher ended, once more after the talker stopped: the last word is ours.
    assert [[s.topic for s in stops] for stops in stopped] == [["/cmd_vel"]] * 2, text
    assert "crasher exited with 1: stopping the robot" in text
    assert "[talker] talker up, speed 0.3" in text  # the parameter file reached the node
    assert "a bug in a callback" in text  # the crash's traceback, prefixed by its node
    codes = {r.spec.name: r.exit_code for r in launcher.running}
    assert codes == {"talker": 0, "crasher": 1}, text  # the talker stopped cleanly on SIGINT
    assert time.monotonic() - t0 < 30


@pytest.mark.ros
def test_stop_asks_every_node_to_stop_and_each_exits_0():
    stopped: list[str] = []
    launcher, out = _launcher([{"name": "talker", "node": "ros_test_nodes:Talker"}], stopped)
    stop = threading.Event()
    threading.Timer(4.0, stop.set).start()
    status = launcher.run(stop)
    assert status == 0 and stopped == [], out.getvalue()
    assert [r.exit_code for r in launcher.running] == [0], out.getvalue()


@pytest.mark.ros
def test_a_vanished_node_gets_zero_car_commands_and_twists_after_a_hung_node():
    """A node SIGKILLed (no stop of its own) while a hung node drives on: zero CarCommands on
    /cmd_car and zero Twists on /cmd_vel reach a subscriber, and the last of each is a zero,
    though the hung node drove on after the first zeros until it was killed."""
    from geometry_msgs.msg import Twist as TwistMsg
    from std_msgs.msg import Empty

    from edgedrive import messages as m
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.msgs import rclpy_classes

    profile = validate(
        LaunchProfile,
        {
            "nodes": [
                {
                    "name": "pusher",
                    "node": "ros_stop_test_nodes:Pusher",
                    "parameters": {"hung": True},
                },
                {
                    "name": "vanisher",
                    "node": "ros_stop_test_nodes:Vanisher",
                    "parameters": {"go": "/vanish"},
                },
            ],
            "stop_topics": [{"topic": "/cmd_car", "type": "car"}, {"topic": "/cmd_vel"}],
            "grace_s": 1.0,
        },
    )
    out = io.StringIO()
    env = node_env(PYTHONPATH=os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]))
    launcher = Launcher(profile, env=env, out=out)  # the real stop, over DDS
    heard: dict[str, list[tuple[float, float]]] = {"car": [], "twist": []}
    with ros_context(domain_id=domain_id()) as ctx:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        node = rclpy.create_node("stop_listener", context=ctx)
        car_cls = rclpy_classes()[m.CAR_COMMAND]
        node.create_subscription(
            car_cls, "/cmd_car", lambda c: heard["car"].append((c.steering, c.throttle)), 100
        )
        node.create_subscription(
            TwistMsg, "/cmd_vel", lambda t: heard["twist"].append((t.linear.x, t.angular.z)), 100
        )
        go = node.create_publisher(Empty, "/vanish", 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        status: list[int] = []
        stop = threading.Event()  # only if the test runs out of time
        runner = threading.Thread(target=lambda: status.append(launcher.run(stop)))
        t0 = time.monotonic()
        runner.start()
        while runner.is_alive() and time.monotonic() - t0 < 40:
            ex.spin_once(timeout_sec=0.02)
            # The vanisher goes once the pusher is heard driving (discovery takes 0.1-2 s).
            if min(len(heard["car"]), len(heard["twist"])) >= 5:
                go.publish(Empty())
        stop.set()
        end = time.monotonic() + 0.5  # what is still in flight
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        node.destroy_node()
    runner.join(timeout=5)
    text = out.getvalue()
    assert status == [1], text
    codes = {r.spec.name: r.exit_code for r in launcher.running}
    assert codes == {"vanisher": -9, "pusher": -9}, text  # both gone without a stop of their own
    assert "pusher did not stop within 1 s: killed" in text
    assert text.count("zero command on /cmd_car (car), /cmd_vel (twist)") == 2, text
    for kind, msgs in heard.items():
        zero = (0.0, 0.0)
        assert msgs and msgs[0] != zero, (kind, msgs[:3], text)  # it was driving
        first = msgs.index(zero)
        assert msgs[-1] == zero and msgs.count(zero) >= 10, (kind, msgs[-12:], text)
        # After the first zeros the hung node drove on: the second stop is what stopped it.
        assert any(c != zero for c in msgs[first:]), (kind, msgs[first:], text)
    assert time.monotonic() - t0 < 30
