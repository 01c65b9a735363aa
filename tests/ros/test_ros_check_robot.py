"""``edgedrive check robot``: what a profile needs of the robot, the verdicts from measured
topics (no ROS), and over DDS against the simulator as the robot, with faults put in: a
missing topic, Twist where the robot takes TwistStamped, stale stamps, a camera at the wrong
size; a healthy run passes, its dry run prints commands and reaches no motor."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from edgedrive.camera import camera_info_fields, load_camera
from edgedrive.config import validate
from edgedrive.ros.check.dry_run import DRY_RUN_NS, DryRunResult, dry_run_profile, dry_run_verdicts
from edgedrive.ros.check.needs import profile_needs
from edgedrive.ros.check.verdicts import RobotCheck, Tolerances, TopicStats, verdict_line
from edgedrive.ros.launch import LaunchProfile, load_profile

IMAGE = "sensor_msgs/msg/Image"
TWIST = "geometry_msgs/msg/Twist"
STAMPED = "geometry_msgs/msg/TwistStamped"

# --- what a profile needs (no ROS) ---------------------------------------------------------


def test_tb4_line_needs_the_oakd_the_lidar_the_hazards_and_a_twist_stamped_base():
    _, profile = load_profile("tb4-line")
    needs = profile_needs(profile)
    published = {e.topic: e.types for e in needs.expected if e.publishes}
    taken = {e.topic: e.types for e in needs.expected if not e.publishes}
    assert published["/oakd/rgb/preview/image_raw"] == (IMAGE,)
    assert published["/scan"] == ("sensor_msgs/msg/LaserScan",)
    assert published["/hazard_detection"] == ("irobot_create_msgs/msg/HazardDetectionVector",)
    # The line follower's commands go to the collision monitor, inside the profile.
    assert "/line_follower/cmd_vel" not in published and "/line_follower/cmd_vel" not in taken
    assert taken == {"/cmd_vel": (STAMPED,)}
    image = next(e for e in needs.expected if e.topic == "/oakd/rgb/preview/image_raw")
    assert image.camera_info == "/oakd/rgb/preview/camera_info"
    assert image.port.camera is not None and image.port.camera.name == "oakd_preview"
    assert image.port.max_gap_s == 0.5  # the profile's image_timeout


def test_a_profile_with_its_own_camera_and_driver_needs_no_robot_topic():
    _, profile = load_profile("donkey-pilot")
    needs = profile_needs(profile)
    assert [e for e in needs.expected if e.topic.startswith("/camera")] == []
    assert needs.motor_topics == ["/cmd_car"]
    assert [(u.node, u.kind) for u in needs.models] == [("pilot", "pilot")]


def test_the_dry_run_profile_leaves_out_the_drivers_and_moves_every_motor_command():
    _, profile = load_profile("donkey-pilot")
    needs = profile_needs(profile)
    run, moved = dry_run_profile(profile, needs)
    assert "car_driver" not in [n.name for n in run.nodes]
    assert moved == {"/cmd_car": f"{DRY_RUN_NS}/cmd_car"}
    pilot = next(n for n in run.nodes if n.name == "pilot")
    assert pilot.remap["cmd_car"] == f"{DRY_RUN_NS}/cmd_car"
    assert [s.topic for s in run.stop_topics] == [f"{DRY_RUN_NS}/cmd_car"]
    _, tb4 = load_profile("tb4-line")
    run, moved = dry_run_profile(tb4, profile_needs(tb4))
    monitor = next(n for n in run.nodes if n.name == "collision_monitor")
    assert monitor.remap["cmd_vel"] == f"{DRY_RUN_NS}/cmd_vel"
    assert monitor.remap["cmd_vel_in"] == "/line_follower/cmd_vel"  # inside: untouched


def test_every_edgedrive_node_has_its_topics_known_to_the_check():
    """A node added without its topics in node_ports would be unknown: the dry run would
    refuse every profile that has it."""
    from edgedrive.ros.check.needs import node_ports
    from edgedrive.ros.launch import NodeSpec
    from edgedrive.ros.nodes import NODES

    for name in NODES:
        spec = NodeSpec(
            name="n", node=name, parameters={"model": "m.onnx"} if name == "pilot" else {}
        )
        assert node_ports(spec) is not None, name


def test_a_node_of_your_own_is_a_fail_naming_it():
    profile = validate(
        LaunchProfile,
        {"nodes": [{"name": "mine", "node": "my_pkg.nodes:Mine"}]},
    )
    needs = profile_needs(profile)
    assert needs.unknown_nodes == ["mine"]
    lines = [v.line() for v in RobotCheck(needs).verdicts({})]
    assert any(line.startswith("FAIL  node mine: its topics are not known") for line in lines)


def test_topic_renames_move_a_profile_topic_and_a_bad_one_names_the_flag():
    from edgedrive.config import ConfigError
    from edgedrive.ros.check.needs import parse_renames, rename_topics

    _, tb4 = load_profile("tb4-line")
    moved = rename_topics(tb4, parse_renames(["/scan:=/robot1/scan"]))
    monitor = next(n for n in moved.nodes if n.name == "collision_monitor")
    assert monitor.remap["scan"] == "/robot1/scan"
    assert "/robot1/scan" in {e.topic for e in profile_needs(moved).expected}
    with pytest.raises(ConfigError, match=r"--topic 'scan=/x': expected /OLD:=/NEW"):
        parse_renames(["scan=/x"])


# --- verdicts from measured stats (no ROS) -------------------------------------------------


def _robot_profile(stop_type: str = "twist_stamped", **line: object) -> LaunchProfile:
    params = {
        "model": "threshold",
        "camera": "jetbot_224",
        "cmd_type": "twist_stamped",
        "image_timeout": 0.5,
        **line,
    }
    return validate(
        LaunchProfile,
        {
            "stop_topics": [{"topic": "/cmd_vel", "type": stop_type}],
            "nodes": [
                {
                    "name": "line_follower",
                    "node": "line_follower",
                    "parameters": params,
                    "remap": {"image_raw": "/camera/image_raw", "cmd_vel": "/cmd_vel"},
                }
            ],
        },
    )


def _healthy_stats(rate_hz: float = 30.0, offset_s: float = -0.02) -> dict[str, TopicStats]:
    spec = load_camera("jetbot_224")
    k = camera_info_fields(spec)["k"]
    times = [i / rate_hz for i in range(40)]
    image = TopicStats(
        "/camera/image_raw",
        publishers=[("/camera", IMAGE)],
        arrivals=times,
        offsets=[offset_s] * 40,
        size=(224, 224),
        encoding="bgr8",
    )
    info = TopicStats(
        "/camera/camera_info",
        publishers=[("/camera", "sensor_msgs/msg/CameraInfo")],
        arrivals=times,
        info=(224.0, 224.0, k[0], k[4], k[2], k[5]),
    )
    cmd = TopicStats("/cmd_vel", subscribers=[("/base", STAMPED)])
    return {s.topic: s for s in (image, info, cmd)}


def _lines(stats: dict[str, TopicStats], **line: object) -> list[str]:
    check = RobotCheck(profile_needs(_robot_profile(**line)), Tolerances())
    return [v.line() for v in check.verdicts(stats)]


def test_healthy_stats_pass_every_check():
    check = RobotCheck(profile_needs(_robot_profile()))
    verdicts = check.verdicts(_healthy_stats())
    assert verdicts and all(v.passed for v in verdicts), [v.line() for v in verdicts]
    assert {v.check for v in verdicts} >= {
        "topic /camera/image_raw",
        "topic /cmd_vel",
        "stamps /camera/image_raw",
        "camera /camera/image_raw",
        "camera_info /camera/camera_info",
    }
    assert verdict_line(verdicts).startswith("VERDICT: PASS")


def test_a_missing_topic_fails_naming_it_and_its_node():
    stats = _healthy_stats()
    del stats["/camera/image_raw"]
    text = "\n".join(_lines(stats))
    assert "FAIL  topic /camera/image_raw (sensor_msgs/Image)" in text
    assert "nobody publishes it (line_follower needs" in text


def test_twist_where_the_robot_takes_twist_stamped_is_a_type_mismatch_with_the_fix():
    text = "\n".join(_lines(_healthy_stats(), cmd_type="twist"))
    assert (
        "FAIL  topic /cmd_vel: TYPE MISMATCH: the profile sends geometry_msgs/Twist, but "
        "/base takes geometry_msgs/TwistStamped"
    ) in text
    assert "-> set cmd_type: twist_stamped on line_follower\n" in text + "\n"


def test_a_stop_topic_of_another_type_than_the_robot_takes_fails():
    """The zero the launcher sends when a node dies must reach the base too."""
    text = "\n".join(_lines(_healthy_stats(), stop_type="twist"))
    assert "PASS  topic /cmd_vel: geometry_msgs/TwistStamped taken by /base" in text
    assert (
        "FAIL  stop topic /cmd_vel: TYPE MISMATCH: the profile sends geometry_msgs/Twist, but "
        "/base takes geometry_msgs/TwistStamped"
    ) in text
    assert "set type: twist_stamped on /cmd_vel in the profile's stop_topics" in text
    assert "stop topic" not in "\n".join(_lines(_healthy_stats()))  # agreeing: no extra line


def test_a_wrongly_typed_publisher_is_a_type_mismatch():
    stats = _healthy_stats()
    stats["/camera/image_raw"].publishers = [("/camera", "sensor_msgs/msg/CompressedImage")]
    text = "\n".join(_lines(stats))
    assert "FAIL  topic /camera/image_raw: TYPE MISMATCH: /camera sends sensor_msgs/Compressed" in (
        text
    )


def test_a_best_effort_camera_read_reliably_is_a_qos_mismatch():
    stats = _healthy_stats()
    stats["/camera/image_raw"].best_effort = ["/camera"]
    assert "PASS  topic /camera/image_raw" in "\n".join(_lines(stats))  # image_qos: sensor
    text = "\n".join(_lines(stats, image_qos="reliable"))
    assert (
        "FAIL  topic /camera/image_raw: QoS MISMATCH: /camera publishes best effort; "
        "line_follower reads it reliably (image_qos: reliable)"
    ) in text
    assert "set image_qos: sensor" in text


def test_stale_and_future_stamps_fail_and_a_small_offset_passes():
    stale = "\n".join(_lines(_healthy_stats(offset_s=-0.8)))
    assert "FAIL  stamps /camera/image_raw: 0.800 s behind" in stale and "chrony" in stale
    ahead = "\n".join(_lines(_healthy_stats(offset_s=0.3)))
    assert "FAIL  stamps /camera/image_raw: 0.300 s ahead" in ahead
    assert "future_tolerance 0.2 s" in ahead
    assert "PASS  stamps /camera/image_raw: -0.400 s" in "\n".join(
        _lines(_healthy_stats(offset_s=-0.4))
    )


def test_frames_that_carry_no_stamp_fail():
    stats = _healthy_stats()
    stats["/camera/image_raw"].offsets = []  # every header stamp was 0
    text = "\n".join(_lines(stats))
    assert "FAIL  stamps /camera/image_raw: none of 40 messages is stamped" in text, text


def test_a_slow_camera_and_a_long_gap_fail_against_the_nodes_needs():
    slow = "\n".join(_lines(_healthy_stats(rate_hz=10.0)))
    assert "FAIL  topic /camera/image_raw: sensor_msgs/Image at 10.0 Hz, below the 15.0 Hz" in slow
    stats = _healthy_stats()
    stats["/camera/image_raw"].arrivals[20:] = [
        t + 0.7 for t in stats["/camera/image_raw"].arrivals[20:]
    ]
    gap = "\n".join(_lines(stats))
    assert "exceeds line_follower's image_timeout 0.5 s" in gap


def test_a_camera_at_the_wrong_size_and_wrong_intrinsics_fail():
    stats = _healthy_stats()
    stats["/camera/image_raw"].size = (320, 240)
    stats["/camera/camera_info"].info = (320.0, 240.0, 160.0, 160.0, 160.0, 120.0)
    text = "\n".join(_lines(stats))
    assert (
        "FAIL  camera /camera/image_raw: frames are 320x240 px; camera profile jetbot_224" in text
    )
    assert "FAIL  camera_info /camera/camera_info: says 320x240 px" in text
    stats = _healthy_stats()
    w, h, fx, fy, cx, cy = stats["/camera/camera_info"].info  # type: ignore[misc]
    stats["/camera/camera_info"].info = (w, h, fx * 1.2, fy, cx, cy)
    text = "\n".join(_lines(stats))
    assert "FAIL  camera_info /camera/camera_info: intrinsics differ" in text and "fx 134.4" in text
    stats["/camera/camera_info"].info = (w, h, 0.0, 0.0, 0.0, 0.0)
    assert "uncalibrated" in "\n".join(_lines(stats))


def test_no_motor_listener_fails():
    stats = _healthy_stats()
    stats["/cmd_vel"].subscribers = []
    assert "FAIL  topic /cmd_vel: nobody takes line_follower's" in "\n".join(_lines(stats))


def test_the_dry_run_verdicts():
    ok = DryRunResult({f"{DRY_RUN_NS}/cmd_vel": ["linear.x +0.100"] * 4}, [], [], [], "")
    assert all(v.passed for v in dry_run_verdicts(ok))
    silent = DryRunResult({f"{DRY_RUN_NS}/cmd_vel": []}, [], [], ["car_driver"], "")
    lines = [v.line() for v in dry_run_verdicts(silent)]
    assert any(line.startswith(f"FAIL  dry run {DRY_RUN_NS}/cmd_vel") for line in lines)
    leak = DryRunResult({f"{DRY_RUN_NS}/cmd_vel": ["x"]}, [], ["/pilot on /cmd_vel"], [], "")
    assert not dry_run_verdicts(leak)[-1].passed
    assert "a bug in the check" in dry_run_verdicts(leak)[-1].fix
    late = DryRunResult({f"{DRY_RUN_NS}/cmd_vel": ["x"]}, [], ["/pilot on /cmd_vel"], [], "",
                        doubled=["/pilot"])  # fmt: skip
    v = dry_run_verdicts(late)[-1]
    assert not v.passed and "/pilot already on the DDS graph beside the dry run's" in v.detail
    assert v.fix.startswith("stop it, then run the check again")


def test_a_model_that_is_missing_fails_its_line(tmp_path):
    from edgedrive.ros.check.needs import ModelUse
    from edgedrive.ros.check.verdicts import model_verdict

    v = model_verdict(ModelUse("pilot", str(tmp_path / "none.onnx"), "pilot"))
    assert not v.passed and "none.onnx" in v.detail and "copy the exported" in v.fix


def test_a_models_self_check_runs_on_this_cpu(tmp_path):
    from edgedrive.ros.check.needs import ModelUse
    from edgedrive.ros.check.verdicts import model_verdict
    from pilot_models import line_pilot

    v = model_verdict(ModelUse("pilot", str(line_pilot(tmp_path / "p.onnx")), "pilot"))
    assert v.passed, v.line()


# --- over DDS, the simulator as the robot ------------------------------------------------


SIMS = {
    # A JetBot-sized robot: 224x224 frames and camera_info on /camera, a base that takes
    # TwistStamped on /cmd_vel (as a Create 3 on Jazzy).
    "jetbot": (
        "camera:=jetbot_224", "cmd_type:=twist_stamped",
        "-r", "image_raw:=/camera/image_raw", "-r", "camera_info:=/camera/camera_info",
    ),
    # A TurtleBot 4: the OAK-D preview's topics, the lidar mounted as front_sector, TwistStamped.
    "tb4": (
        "robot:=turtlebot4", "camera:=oakd_preview", "lidar_mount:=front_sector",
        "cmd_type:=twist_stamped",
        "-r", "image_raw:=/oakd/rgb/preview/image_raw",
        "-r", "camera_info:=/oakd/rgb/preview/camera_info",
    ),
}  # fmt: skip


class SimRobots:
    """The simulator as the robot, in real time, one at a time in this worker's domain (two
    would share /clock and /cmd_vel): :meth:`get` stops another kind before it starts one."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.kind = ""
        self.proc: subprocess.Popen | None = None

    def get(self, kind: str) -> subprocess.Popen:
        from ros_support import node_env

        if self.kind == kind and self.proc is not None and self.proc.poll() is None:
            return self.proc
        self.close()
        args: list[str] = []
        for a in ("lockstep:=false", "wait_for_subscribers:=false", "image_qos:=sensor",
                  *SIMS[kind]):  # fmt: skip
            args += [a] if a == "-r" or a.startswith(("image_raw:", "camera_info:")) else ["-p", a]
        # A file, not a pipe nobody reads: the node never blocks on its log.
        with (self.folder / f"sim_{kind}.log").open("w") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "edgedrive.cli", "node", "sim_bridge", "--ros-args", *args],
                env=node_env(),
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        self.kind = kind
        return self.proc

    def close(self) -> None:
        from ros_support import stop_node

        if self.proc is not None:
            stop_node(self.proc)
        self.proc, self.kind = None, ""


@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    from ros_support import skip_reason

    why = skip_reason()
    if why:
        pytest.skip(why)
    robots = SimRobots(tmp_path_factory.mktemp("sims"))
    yield robots
    robots.close()


@pytest.fixture
def sim_robot(sims):
    return sims.get("jetbot")


def _profile_file(tmp_path: Path, use_sim_time: bool = True, **line: object) -> str:
    data = _robot_profile(**line).model_dump()
    data["use_sim_time"] = use_sim_time
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


# The simulator renders on 2 busy cores: a fifth of the camera's 30 Hz is what it holds.
LOADED = Tolerances(rate_fraction=0.2)


def _check(profile: str, **kwargs) -> tuple[int, str]:
    from edgedrive.ros.check.run import check_robot
    from ros_support import domain_id, node_env

    lines: list[str] = []
    kwargs.setdefault("tolerances", LOADED)
    kwargs.setdefault("dry", False)
    kwargs.setdefault("timeout_s", 30.0)  # a bound for a loaded machine: it ends once measured
    code = check_robot(profile, domain_id=domain_id(), env=node_env(), say=lines.append, **kwargs)
    return code, "\n".join(lines)


@pytest.mark.ros
def test_a_healthy_robot_passes_and_its_dry_run_prints_commands(sim_robot, tmp_path):
    code, text = _check(_profile_file(tmp_path), dry=True)
    assert code == 0, text
    assert "PASS  topic /camera/image_raw: sensor_msgs/Image at" in text
    assert "PASS  topic /cmd_vel: geometry_msgs/TwistStamped taken by /sim_bridge" in text
    assert "PASS  camera /camera/image_raw: 224x224 px, as profile jetbot_224" in text
    assert "PASS  camera_info /camera/camera_info: 224x224 px" in text
    assert f"PASS  dry run {DRY_RUN_NS}/cmd_vel:" in text and "linear.x" in text
    assert "PASS  dry run motors off" in text
    assert text.splitlines()[-1].startswith("VERDICT: PASS"), text


@pytest.mark.ros
def test_faults_each_fail_naming_what_is_wrong(sim_robot, tmp_path):
    profile = _profile_file(tmp_path)
    # A missing topic: the profile's camera remapped to a topic nobody publishes. Nothing can
    # end the wait for a topic that never comes but the timeout: 3 s, as more would not
    # change the verdict.
    code, text = _check(profile, renames=["/camera/image_raw:=/front/image_raw"], timeout_s=3.0)
    assert code == 1 and "FAIL  topic /front/image_raw (sensor_msgs/Image)" in text, text
    assert "nobody publishes it" in text
    # Twist sent where the robot takes TwistStamped.
    code, text = _check(profile, overrides=["line_follower.cmd_type:=twist"])
    assert code == 1, text
    assert (
        "FAIL  topic /cmd_vel: TYPE MISMATCH: the profile sends geometry_msgs/Twist, but " in text
    )
    assert "takes geometry_msgs/TwistStamped" in text
    # The node reading the best-effort camera reliably (it would get no frame at all).
    code, text = _check(profile, overrides=["line_follower.image_qos:=reliable"])
    assert code == 1, text
    assert "FAIL  topic /camera/image_raw: QoS MISMATCH: /sim_bridge publishes best effort" in text
    # A camera at the wrong size for the node's camera profile.
    code, text = _check(profile, overrides=["line_follower.camera:=oakd_preview"])
    assert code == 1 and "FAIL  camera /camera/image_raw: frames are 224x224 px" in text, text
    assert "FAIL  camera_info /camera/camera_info: says 224x224 px" in text
    assert text.splitlines()[-1].startswith("VERDICT: FAIL"), text


@pytest.mark.ros
def test_stale_stamps_fail_naming_the_topic(sim_robot, tmp_path):
    """The simulator's stamps start at 0: against this machine's clock they are a robot whose
    clock never synced (a Raspberry Pi without NTP)."""
    from ros_support import node_env

    proc = subprocess.run(
        [
            sys.executable, "-m", "edgedrive.cli", "check", "robot",
            _profile_file(tmp_path, use_sim_time=False), "--no-dry-run", "--timeout", "30",
            "--rate-fraction", "0.2",
        ],
        env=node_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "FAIL  stamps /camera/image_raw:" in proc.stdout and " s behind" in proc.stdout
    assert "sync the clocks" in proc.stdout
    assert "PASS  topic /camera/image_raw" in proc.stdout


class _Lagging:
    """A relay that republishes the simulator's frames and camera_info under /late, each
    stamped ``lag_s`` earlier: a robot whose clock is behind this machine's by that much."""

    def __init__(self, lag_s: float) -> None:
        import threading

        from ros_support import domain_id

        self.lag_ns = int(lag_s * 1e9)
        self.ready = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(domain_id(),), daemon=True)
        self.thread.start()

    def _shift(self, pub, msg) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec - self.lag_ns
        if ns <= 0:  # the simulator's clock is not lag_s old yet: a stamp would be 0
            return
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        pub.publish(msg)
        self.ready.set()

    def _run(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo
        from sensor_msgs.msg import Image as ImageMsg

        from edgedrive.ros.context import ros_context
        from edgedrive.ros.qos import sensor_qos

        with ros_context(domain_id=domain) as ctx:
            node = rclpy.create_node("lagging_camera", context=ctx)
            for cls, name in ((ImageMsg, "image_raw"), (CameraInfo, "camera_info")):
                pub = node.create_publisher(cls, f"/late/{name}", sensor_qos())
                node.create_subscription(
                    cls, f"/camera/{name}", lambda msg, p=pub: self._shift(p, msg), sensor_qos()
                )
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            while not self.stop.is_set():
                ex.spin_once(timeout_sec=0.05)
            ex.shutdown()
            node.destroy_node()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)


@pytest.mark.ros
def test_stamps_seconds_behind_the_clock_fail_and_the_healthy_topic_passes(sim_robot, tmp_path):
    """Frames relayed with stamps 2 s old: the stamp line fails naming the topic and the lag;
    everything else about the topic still passes."""
    lagging = _Lagging(2.0)
    try:
        assert lagging.ready.wait(30)
        code, text = _check(_profile_file(tmp_path), renames=["/camera/image_raw:=/late/image_raw"])
    finally:
        lagging.close()
    assert code == 1, text
    assert "FAIL  stamps /late/image_raw: 2.0" in text and "s behind (median of" in text, text
    assert "PASS  topic /late/image_raw" in text and "PASS  camera /late/image_raw" in text
    assert "PASS  camera_info /late/camera_info" in text


@pytest.mark.ros
def test_tb4_line_passes_against_the_simulated_turtlebot4(sims):
    """The built-in tb4-line profile, the simulator as the TurtleBot 4 and a publisher of the
    Create 3's hazards: every topic, the camera, the stamps and the dry run pass."""
    import rclpy
    from irobot_create_msgs.msg import HazardDetectionVector

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.qos import sensor_qos
    from ros_support import domain_id

    sims.get("tb4")
    with ros_context(domain_id=domain_id()) as ctx:
        node = rclpy.create_node("create3_hazards", context=ctx)
        node.create_publisher(HazardDetectionVector, "/hazard_detection", sensor_qos())
        try:
            code, text = _check("tb4-line", use_sim_time=True, dry=True)
        finally:
            node.destroy_node()
    assert "PASS  topic /oakd/rgb/preview/image_raw: sensor_msgs/Image at" in text, text
    assert "PASS  camera /oakd/rgb/preview/image_raw: 250x250 px, as profile oakd_preview" in text
    assert "PASS  topic /scan: sensor_msgs/LaserScan at" in text
    assert (
        "PASS  topic /hazard_detection: irobot_create_msgs/HazardDetectionVector published" in text
    )
    assert "PASS  topic /cmd_vel: geometry_msgs/TwistStamped taken by /sim_bridge" in text
    assert f"PASS  dry run {DRY_RUN_NS}/cmd_vel:" in text and "(stamped" in text
    assert code == 0, text


@pytest.mark.ros
def test_the_dry_run_is_refused_while_the_profile_already_runs(sim_robot, tmp_path):
    """A line_follower already on the graph (`edgedrive up` running the profile): the dry run
    would start a second one, and the first drives. The check refuses it with a FAIL line."""
    import rclpy

    from edgedrive.ros.context import ros_context
    from ros_support import domain_id, start_node, stop_node

    running = start_node("line_follower", "camera:=jetbot_224")
    try:
        with ros_context(domain_id=domain_id()) as ctx:
            node = rclpy.create_node("graph_watch", context=ctx)
            end = time.monotonic() + 60  # a bound for a loaded machine, not a wait
            while "line_follower" not in node.get_node_names() and time.monotonic() < end:
                time.sleep(0.05)
            seen = "line_follower" in node.get_node_names()
            node.destroy_node()
        assert seen, "the running line_follower never appeared on the graph"
        code, text = _check(_profile_file(tmp_path), dry=True)
    finally:
        stop_node(running)
    assert code == 1, text
    if "dry run: line_follower started" in text:
        # The check's own participant found the running one only after listening: the dry
        # run then sees the name twice and says the same thing, with the stray commands.
        assert (
            "FAIL  dry run motors off: /line_follower on /cmd_vel: /line_follower already on "
            "the DDS graph beside the dry run's" in text
        ), text
    else:
        assert "FAIL  dry run: not run: /line_follower already on the DDS graph" in text, text


@pytest.mark.ros
def test_a_missing_model_fails_its_line_and_the_dry_run_shows_the_node_dying(sim_robot, tmp_path):
    missing = tmp_path / "line.onnx"
    code, text = _check(
        _profile_file(tmp_path), overrides=[f"line_follower.model:={missing}"], dry=True
    )
    assert code == 1, text
    assert f"FAIL  model line_follower: line_follower.model {missing}: no such" in text, text
    assert "FAIL  dry run nodes: line_follower exited with 1" in text
    assert "last lines: [line_follower]" in text and "line.onnx" in text.split("dry run nodes")[1]
