"""The reference robots' conventions over DDS: stamped commands from every node kind, a type
mismatch in /diagnostics, the Create 3's hazards as a stop, the launcher's neutral for a
SIGKILLed driver, and the TurtleBot 4 and JetBot profiles driving the simulator."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.config import validate
from edgedrive.ros.launch import Launcher, LaunchProfile, load_profile
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Pose2D, Twist
from ros_support import domain_id, node_env, stop_node

pytestmark = pytest.mark.ros
DATA = Path(__file__).parents[1] / "data"
STAMPED = "geometry_msgs/msg/TwistStamped"


def start(node: str, *params: str, remap: tuple[str, ...] = (), stdin: int | None = None):
    args = ["--ros-args", *[x for p in params for x in ("-p", p)]]
    args += [x for r in remap for x in ("-r", r)]
    return subprocess.Popen(
        [sys.executable, "-m", "edgedrive.cli", "node", node, *args],
        env=node_env(),
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


class Probe:
    """This process's node: publishers and subscribers made by the tests, and /diagnostics."""

    def __init__(self, ctx) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from edgedrive.ros.msgs import rclpy_classes
        from edgedrive.ros.qos import command_qos

        self.classes = rclpy_classes()
        self.node = rclpy.create_node("robot_probe", context=ctx)
        self.diag: dict[str, object] = {}  # node name -> its newest DiagnosticStatus
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, command_qos())
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            self.diag[st.name] = st

    def values(self, node: str) -> dict[str, str]:
        st = self.diag.get(node)
        return {kv.key: kv.value for kv in st.values} if st is not None else {}

    def pub(self, cls, topic: str, qos=None):
        from edgedrive.ros.qos import command_qos

        return self.node.create_publisher(cls, topic, qos or command_qos())

    def sub(self, cls, topic: str, sink: list, qos=None):
        from edgedrive.ros.qos import command_qos

        self.node.create_subscription(cls, topic, sink.append, qos or command_qos())

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin_until(
        self, pred: Callable[[], object], timeout: float, every: Callable[[], None] | None = None
    ) -> object:
        """Spin (``every`` at 30 Hz) until ``pred()``; its last value (a bound, not a wait)."""
        end, next_t = time.monotonic() + timeout, 0.0
        while not (value := pred()) and time.monotonic() < end:
            if every is not None and time.monotonic() >= next_t:
                every()
                next_t = time.monotonic() + 1 / 30
            self.ex.spin_once(timeout_sec=0.005)
        return value


def with_probe(test: Callable[[Probe], None]) -> None:
    from edgedrive.ros.context import ros_context

    with ros_context(domain_id=domain_id()) as ctx:
        probe = Probe(ctx)
        try:
            test(probe)
        finally:
            probe.ex.shutdown()
            probe.node.destroy_node()


def frame_msg(probe: Probe, data: np.ndarray):
    return m.image_to_msg(Image(stamp=probe.now(), data=data, encoding="bgr8"), probe.classes)


def line_image(w: int, h: int) -> np.ndarray:
    img = np.full((h, w, 3), 200, np.uint8)
    img[:, w // 2 - max(w // 48, 2) : w // 2 + max(w // 48, 2)] = 30
    return img


def clear_scan(probe: Probe):
    n = 360
    scan = LaserScan(
        stamp=probe.now(),
        angle_min=-np.pi,
        angle_max=np.pi - 2 * np.pi / n,
        angle_increment=2 * np.pi / n,
        range_min=0.1,
        range_max=12.0,
        ranges=np.full(n, 3.0, np.float32),
    )
    return m.scan_to_msg(scan, probe.classes)


def test_a_twist_stamped_robot_gets_stamped_commands_from_every_node_kind(tmp_path):
    """Each node kind with cmd_type twist_stamped, heard by a TwistStamped subscriber (the
    Create 3 on Jazzy): every message is stamped with the node's clock, in base_link."""
    from geometry_msgs.msg import Twist as TwistMsg
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry as OdomMsg
    from sensor_msgs.msg import Image as ImageMsg
    from sensor_msgs.msg import LaserScan as ScanMsg

    from edgedrive.ros.interfaces import import_msgs
    from pilot_models import line_pilot

    msgs = import_msgs().msg
    master, slave = os.openpty()
    stamped = "cmd_type:=twist_stamped"
    procs = {
        "line_follower": start("line_follower", stamped, remap=("cmd_vel:=/out/line",)),
        "collision_monitor": start("collision_monitor", stamped, remap=("cmd_vel:=/out/monitor",)),
        "sign_controller": start("sign_controller", stamped, remap=("cmd_vel_in:=/out/signs",)),
        "pilot": start(
            "pilot",
            f"model:={line_pilot(tmp_path / 'pilot.onnx')}",
            stamped,
            "teleop_required:=false",
            remap=("cmd_vel_in:=/out/pilot", "image_raw:=/donkey/image_raw"),
        ),
        "gamepad": start(
            "gamepad",
            f"replay:={DATA / 'gamepad_ps3.json'}",
            stamped,
            "topic:=/out/gamepad",
        ),
        "teleop_keyboard": start(
            "teleop_keyboard", stamped, "topic:=/out/keyboard", "on_stop:=zero", stdin=slave
        ),
    }
    heard: dict[str, list] = {name: [] for name in procs}
    topics = {
        "line_follower": "/out/line",
        "collision_monitor": "/out/monitor",
        "sign_controller": "/out/signs",
        "pilot": "/out/pilot",
        "gamepad": "/out/gamepad",
        "teleop_keyboard": "/out/keyboard",
    }

    def run(p: Probe) -> None:
        for name, topic in topics.items():
            p.sub(TwistStamped, topic, heard[name])
        from edgedrive.ros.qos import sensor_qos

        image = p.pub(ImageMsg, "image_raw", sensor_qos())
        donkey = p.pub(ImageMsg, "/donkey/image_raw", sensor_qos())
        scan = p.pub(ScanMsg, "scan", sensor_qos())
        cmd_in = p.pub(TwistMsg, "cmd_vel_in")
        detections = p.pub(msgs.SignDetections, "detections")
        odom = p.pub(OdomMsg, "odom")
        big, small = line_image(960, 544), line_image(160, 120)

        def feed() -> None:
            image.publish(frame_msg(p, big))
            donkey.publish(frame_msg(p, small))
            scan.publish(clear_scan(p))
            cmd_in.publish(m.twist_to_msg(Twist(0.1, 0.0), p.classes))
            detections.publish(msgs.SignDetections(header=m.header(p.now(), "camera", p.classes)))
            odom.publish(
                m.odom_to_msg(Odometry(p.now(), Pose2D(0.0, 0.0, 0.0), 0.0, 0.0), p.classes)
            )

        ok = p.spin_until(lambda: all(len(v) >= 3 for v in heard.values()), 120, feed)
        assert ok, {k: len(v) for k, v in heard.items()}
        # The monitor found its input's type by itself, and says so.
        assert p.spin_until(
            lambda: (
                "geometry_msgs/msg/Twist (detected)"
                in p.values("/collision_monitor").get("velocity./cmd_vel_in", "")
            ),
            60,
            feed,
        ), p.values("/collision_monitor")

    try:
        with_probe(run)
    finally:
        outs = {name: stop_node(proc) for name, proc in procs.items()}
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)
    now = time.time()
    for name, got in heard.items():
        frames = {msg.header.frame_id for msg in got}
        stamps = [m.stamp_of(msg.header) for msg in got]
        assert frames == {"base_link"}, (name, frames)
        # The node's clock (wall time here), not zero, and never the future.
        assert all(now - 300 < s <= now + 1 for s in stamps), (name, stamps[:3])
        assert stamps == sorted(stamps), name
        assert outs[name][0] == 0, (name, outs[name][1][-2000:])


def test_a_type_mismatch_is_a_warning_in_diagnostics():
    """A Twist publisher where the robot takes TwistStamped, and a pinned TwistStamped input
    fed a Twist: both nodes' /diagnostics are WARN, naming the topic, the types and the fix."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import Twist as TwistMsg
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import Image as ImageMsg

    from edgedrive.ros.qos import sensor_qos

    line = start("line_follower", remap=("cmd_vel:=/robot/cmd_vel",))  # cmd_type twist
    monitor = start("collision_monitor", "cmd_in_type:=twist_stamped")

    def run(p: Probe) -> None:
        robot: list = []
        p.sub(TwistStamped, "/robot/cmd_vel", robot)  # the Create 3 on Jazzy
        image = p.pub(ImageMsg, "image_raw", sensor_qos())
        planner = p.pub(TwistMsg, "cmd_vel_in")
        frame = line_image(960, 544)

        def feed() -> None:
            image.publish(frame_msg(p, frame))
            planner.publish(m.twist_to_msg(Twist(0.1, 0.0), p.classes))

        def warned(node: str, text: str) -> bool:
            st = p.diag.get(node)
            return st is not None and st.level == DiagnosticStatus.WARN and text in st.message

        # Until discovery names it, the listener is "a subscriber (node not yet known)".
        assert p.spin_until(
            lambda: warned("/line_follower", "/robot_probe listens for"), 90, feed
        ), p.diag.get("/line_follower")
        msg = p.diag["/line_follower"].message
        assert (
            f"this node publishes geometry_msgs/msg/Twist, but /robot_probe listens for {STAMPED}"
            in msg
        )
        assert "set cmd_type: twist_stamped" in msg
        assert not robot  # DDS matched nothing: the commands went nowhere, hence the warning
        assert p.spin_until(
            lambda: warned("/collision_monitor", "TYPE MISMATCH on /cmd_vel_in"), 60, feed
        ), p.diag.get("/collision_monitor")
        msg = p.diag["/collision_monitor"].message
        assert "a publisher sends geometry_msgs/msg/Twist; this node takes " + STAMPED in msg

    try:
        with_probe(run)
    finally:
        for proc in (line, monitor):
            stop_node(proc)


def test_the_create3_hazards_stop_the_robot_through_the_collision_monitor():
    """bump and wheel drop stop every command (at once, and until an all-clear report);
    a backup-limit report does not. Published as irobot_create_msgs/HazardDetectionVector."""
    from geometry_msgs.msg import Twist as TwistMsg
    from irobot_create_msgs.msg import HazardDetection, HazardDetectionVector
    from sensor_msgs.msg import LaserScan as ScanMsg
    from std_msgs.msg import String

    from edgedrive.ros.qos import sensor_qos

    monitor = start("collision_monitor", "hazard_topic:=/hazard_detection", "hazard_hold:=5.0")

    def run(p: Probe) -> None:
        cmds: list = []
        states: list = []
        p.sub(TwistMsg, "cmd_vel", cmds)
        p.node.create_subscription(
            String, "/collision_monitor/state", lambda s: states.append(json.loads(s.data)), 50
        )
        scan = p.pub(ScanMsg, "scan", sensor_qos())
        planner = p.pub(TwistMsg, "cmd_vel_in")
        hazards = p.pub(HazardDetectionVector, "/hazard_detection", sensor_qos())

        def feed() -> None:
            scan.publish(clear_scan(p))
            planner.publish(m.twist_to_msg(Twist(0.2, 0.0), p.classes))

        def report(*types: int) -> None:
            vec = HazardDetectionVector(header=m.header(p.now(), "base_link", p.classes))
            vec.detections = [
                HazardDetection(header=m.header(p.now(), "bump_front_center", p.classes), type=t)
                for t in types
            ]
            hazards.publish(vec)

        driving = lambda: cmds and cmds[-1].linear.x > 0.1  # noqa: E731
        assert p.spin_until(driving, 90, feed), "never drove"
        for kind, name in (
            (HazardDetection.BUMP, "bump"),
            (HazardDetection.WHEEL_DROP, "wheel_drop"),
        ):
            n_states = len(states)

            def stopped_for(name: str = name, n_states: int = n_states) -> bool:
                return any(s["reason"] == f"hazard: {name}" for s in states[n_states:])

            assert p.spin_until(stopped_for, 30, lambda k=kind: (feed(), report(k))), name
            # From the first command judged under the hazard on, every command is a zero,
            # the planner's 0.2 m/s notwithstanding, until the all-clear.
            first = next(
                i
                for i, s in enumerate(states)
                if i >= n_states and s["reason"].startswith("hazard")
            )
            n_cmds = len(cmds)
            # Still reported meanwhile, as the base does while it lasts: a loaded machine can
            # take longer than hazard_hold to collect these, and the hold is not the question.
            p.spin_until(
                lambda n=n_cmds: len(cmds) >= n + 20, 30, lambda k=kind: (feed(), report(k))
            )
            held = [c.linear.x for c in cmds[n_cmds:]]
            assert held and all(x == 0.0 for x in held), (name, held[:5])
            assert all(s["ratio"] == 0.0 for s in states[first:]), name
            assert p.spin_until(driving, 30, lambda: (feed(), report())), "no drive after all-clear"
        # The base's own business: a backup-limit report moves nothing.
        n_states = len(states)
        p.spin_until(lambda: len(states) >= n_states + 20, 30, lambda: (feed(), report(0)))
        assert not any(s["reason"].startswith("hazard") for s in states[n_states:])
        assert driving()
        assert p.spin_until(
            lambda: int(p.values("/collision_monitor").get("count.hazard.bump", "0")) > 0, 30, feed
        ), p.values("/collision_monitor")

    try:
        with_probe(run)
    finally:
        rc, out = stop_node(monitor)
    assert rc == 0, out[-2000:]


def test_the_launcher_writes_neutral_to_a_sigkilled_car_drivers_board(tmp_path):
    from edgedrive.cli import main
    from edgedrive.hardware.motors.sim_board import SimBus

    board = tmp_path / "car.board"
    cal = tmp_path / "car.yaml"
    sets = [f"board.bus=sim:{board}", "esc.arm_s=0"]
    assert main(["calibrate", "car", str(cal), *[x for s in sets for x in ("--set", s)]]) == 0
    SimBus.create(board, [0x40])

    def pulses() -> tuple[int | None, int | None]:
        sim = SimBus(board)
        try:
            return sim.pulse(0x40, 0), sim.pulse(0x40, 1)
        finally:
            sim.close()

    neutral, driving = (370, 375), (500, 418)  # DonkeyCar's defaults; throttle 1, steering 0.5
    profile = validate(
        LaunchProfile,
        {
            "nodes": [
                {
                    "name": "car",
                    "node": "car_driver",
                    "parameters": {"calibration": str(cal), "cmd_timeout": 30.0},
                }
            ],
            "stop_topics": [{"topic": "/cmd_car", "type": "car"}],
            "grace_s": 2.0,
        },
    )
    out = io.StringIO()
    stopped: list = []
    launcher = Launcher(profile, env=node_env(), out=out, stop_robot=stopped.append)
    stop = threading.Event()
    status: list[int] = []
    runner = threading.Thread(target=lambda: status.append(launcher.run(stop)))

    def run(p: Probe) -> None:
        car = p.pub(p.classes[m.CAR_COMMAND], "/cmd_car")
        runner.start()
        drive = lambda: car.publish(m.car_to_msg(0.0, CarCommand(0.5, 1.0), p.classes))  # noqa: E731
        assert p.spin_until(lambda: pulses() == driving, 90, drive), out.getvalue()
        os.kill(launcher.running[0].proc.pid, signal.SIGKILL)  # no stop of its own
        p.spin_until(lambda: not runner.is_alive(), 60)

    try:
        with_probe(run)
    finally:
        stop.set()
        runner.join(timeout=30)
    text = out.getvalue()
    assert status == [1], text
    assert "car exited with -9: stopping the robot" in text
    assert "[up] car: neutral on" in text and "throttle ch 0 = 370" in text, text
    assert pulses() == neutral, text  # the board no longer holds the dead driver's pulse


def _sim_run(profile_name: str, keep: tuple[str, ...], sim: dict, remap: dict, tmp_path) -> dict:
    """The profile's nodes named in ``keep`` with the simulator as the robot (lock-step), for
    5 simulated s; the sim's summary and the distance it drove (m, from /odom)."""
    from nav_msgs.msg import Odometry as OdomMsg

    _, profile = load_profile(profile_name)
    nodes = [n for n in profile.nodes if n.name in keep]
    for n in nodes:
        if "image_qos" in n.parameters:
            n.parameters["image_qos"] = "reliable"  # lock-step: no frame may be lost
        n.parameters.pop("image_timeout", None)
    summary = tmp_path / "summary.json"
    sim_node = {
        "name": "sim",
        "node": "sim_bridge",
        "parameters": {"lockstep": True, "max_sim_time": 5.0, "summary_file": str(summary), **sim},
        "remap": remap,
    }
    data = {
        "nodes": [sim_node, *[n.model_dump() for n in nodes]],
        "stop_topics": [s.model_dump() for s in profile.stop_topics],
        "use_sim_time": True,
        "grace_s": 5.0,
    }
    run_profile = validate(LaunchProfile, data)
    out = io.StringIO()
    launcher = Launcher(run_profile, env=node_env(), out=out, stop_robot=lambda s: [])
    stop = threading.Event()
    status: list[int] = []
    runner = threading.Thread(target=lambda: status.append(launcher.run(stop)))
    poses: list[tuple[float, float]] = []

    def run(p: Probe) -> None:
        p.node.create_subscription(
            OdomMsg,
            "/odom",
            lambda o: poses.append((o.pose.pose.position.x, o.pose.pose.position.y)),
            10,
        )
        runner.start()
        p.spin_until(lambda: summary.exists() or not runner.is_alive(), 240)

    try:
        with_probe(run)
    finally:
        stop.set()
        runner.join(timeout=60)
    assert summary.exists(), out.getvalue()[-4000:]
    assert status == [0], out.getvalue()[-4000:]
    # The simulator's own path length: a probe on /odom can miss a 5-s lock-step run that
    # ends before its subscription is matched (seen on an idle machine: no pose at all).
    result = json.loads(summary.read_text())
    return {**result, "driven_m": result["distance_m"], "poses": len(poses), "log": out.getvalue()}


def test_tb4_line_drives_the_simulated_turtlebot4_with_stamped_commands(tmp_path):
    result = _sim_run(
        "tb4-line",
        ("line_follower", "collision_monitor"),
        {
            "robot": "turtlebot4",
            "camera": "oakd_preview",
            "lidar_mount": "front_sector",
            "cmd_type": "twist_stamped",
        },
        {"image_raw": "/oakd/rgb/preview/image_raw", "scan": "/scan", "cmd_vel": "/cmd_vel"},
        tmp_path,
    )
    assert result["driven"] and result["driven_m"] > 0.3, result
    assert result["max_abs_cross_track_error_m"] < 0.1, result
    assert result["lockstep_timeouts"] <= 3, result


def test_jetbot_line_drives_the_simulator_through_the_224px_camera(tmp_path):
    result = _sim_run(
        "jetbot-line",
        ("line_follower",),
        {"robot": "originbot", "camera": "jetbot_224"},
        {"image_raw": "/camera/image_raw", "cmd_vel": "/cmd_vel"},
        tmp_path,
    )
    assert result["driven"] and result["driven_m"] > 0.3, result
    assert result["max_abs_cross_track_error_m"] < 0.1, result


def test_the_sign_detector_works_on_the_newest_frame_and_counts_the_rest(tmp_path):
    """While a detection runs, three frames arrive: two are replaced before the worker looks
    at them (dropped.superseded in /diagnostics' counts), the newest is the next one
    detected. The worker is held on an event, so this is the order, not a race."""
    from sensor_msgs.msg import Image as ImageMsg

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.nodes.sign_detector import SignDetectorNode
    from ultralytics_models import edgedrive_model

    detector = edgedrive_model(tmp_path / "signs.onnx")
    with ros_context(["--ros-args", "-p", f"model:={detector}"], domain_id=domain_id()) as ctx:
        node = SignDetectorNode(ctx)
        seen: list[int] = []
        started, release = threading.Event(), threading.Event()

        def slow_detect(header, decode, reason, t0) -> None:  # a detection that takes its time
            seen.append(header.stamp.sec)
            started.set()
            release.wait(30)

        node._detect = slow_detect
        try:

            def frame(sec: int) -> ImageMsg:
                msg = ImageMsg(encoding="bgr8", height=150, width=300, step=900)
                msg.header.stamp.sec = sec
                return msg

            node._on_image(frame(1))
            assert started.wait(30)  # the worker holds frame 1
            for sec in (2, 3, 4):
                node._on_image(frame(sec))
            release.set()
            end = time.monotonic() + 30
            while seen != [1, 4] and time.monotonic() < end:
                time.sleep(0.005)
            assert seen == [1, 4]
            assert dict(node.telemetry.dropped) == {"superseded": 2}
            assert node.telemetry.received == 4
        finally:
            release.set()
            node.close()


def test_a_frame_that_fits_no_profile_is_refused_naming_the_size_expected():
    """The line follower given the JetBot's camera and sent 960x544 frames: each one is
    counted (dropped.wrong_size) and answered with a zero, and /diagnostics says why."""
    from geometry_msgs.msg import Twist as TwistMsg
    from sensor_msgs.msg import Image as ImageMsg

    from edgedrive.ros.qos import sensor_qos

    line = start("line_follower", "camera:=jetbot_224")

    def run(p: Probe) -> None:
        cmds: list = []
        p.sub(TwistMsg, "cmd_vel", cmds)
        image = p.pub(ImageMsg, "image_raw", sensor_qos())

        def refused() -> bool:
            st = p.diag.get("/line_follower")
            return st is not None and "camera profile jetbot_224 expects 224x224 px" in st.message

        # Larger than the profile: refused from the header, before decoding; smaller: after.
        for size, reason in (((960, 544), "too_large"), ((160, 120), "wrong_size")):
            frame = line_image(*size)
            feed = lambda f=frame: image.publish(frame_msg(p, f))  # noqa: E731

            def counted(reason: str = reason) -> bool:
                return int(p.values("/line_follower").get(f"dropped.{reason}", "0")) > 0

            assert p.spin_until(lambda c=counted: refused() and c(), 90, feed), p.values(
                "/line_follower"
            )
        assert cmds and all(c.linear.x == 0.0 and c.angular.z == 0.0 for c in cmds)

    try:
        with_probe(run)
    finally:
        rc, out = stop_node(line)
    assert rc == 0, out[-2000:]
    # The log is throttled to one line per 2 s: the first refusal's is there.
    assert "frame dropped (too_large): " in out and "expected at most 224x224 px" in out
