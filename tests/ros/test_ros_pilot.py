"""The pilot node and the PredictCommand service over DDS, and the pilot launch profile.

The nodes run as their own processes (``edgedrive node ...``) with hand-made ONNX pilots
(tests/pilot_models.py); this process plays the camera, the human's teleop stream and the
service's client.
"""

from __future__ import annotations

import json
import signal
import time

import cv2
import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.types import CarCommand, Twist
from pilot_models import line_pilot, nan_pilot
from ros_pilot_support import line_frame
from ros_support import start_node, stop_node, with_harness

THROTTLE, MAX_LINEAR, MAX_ANGULAR = 0.25, 0.3, 2.0
SLACK_S = 0.15  # DDS and scheduling on a loaded 2-core machine, beyond the node's deadline


def test_the_pilot_profile_loads():
    from edgedrive.ros.launch import load_profile

    name, profile = load_profile("pilot")
    nodes = {n.name: n for n in profile.nodes}
    assert name == "pilot" and set(nodes) == {"sim", "pilot", "collision_monitor"}
    assert nodes["pilot"].parameters["cmd_type"] == "twist"
    assert profile.use_sim_time
    robot = {n.name: n for n in load_profile("donkey-pilot")[1].nodes}
    assert robot["pilot"].parameters["teleop_required"] is True


@pytest.mark.ros
def test_pilot_drives_in_local_follows_the_human_in_user_and_stops_on_every_fault(tmp_path):
    model = line_pilot(tmp_path / "pilot.onnx")
    proc = start_node(
        "pilot",
        f"model:={model}",
        f"throttle:={THROTTLE}",
        f"max_linear:={MAX_LINEAR}",
        f"max_angular:={MAX_ANGULAR}",
    )
    sent: list[bool] = []
    states: list[dict] = []

    def run(h) -> None:
        from geometry_msgs.msg import Twist as TwistMsg
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        from std_msgs.msg import String

        from edgedrive.ros.interfaces import import_msgs
        from edgedrive.ros.qos import command_qos

        msgs = import_msgs().msg
        log: list[tuple[float, Twist]] = []
        h.node.create_subscription(
            TwistMsg,
            "cmd_vel_in",
            lambda c: log.append((time.monotonic(), m.twist_from_msg(c))),
            command_qos(),
        )
        h.node.create_subscription(
            String, "/pilot/state", lambda s: states.append(json.loads(s.data)), command_qos()
        )
        teleop = h.node.create_publisher(msgs.CarCommand, "teleop", command_qos())
        human = CarCommand(steering=-0.5, throttle=0.4)

        def both() -> None:
            h.send_frame(line_frame())
            teleop.publish(m.car_to_msg(h.now(), human, h.classes))

        def last_since(t: float) -> list[Twist]:
            return [c for tt, c in log if tt >= t]

        # Discovery, the E-stop wait, then frames and the human's stream at 30 Hz.
        h.spin_until(lambda: any(c.linear_x > 0 for _, c in log), 60, both)
        h.spin(0.7, both)
        recent = last_since(time.monotonic() - 0.5)
        assert recent, f"no command from the pilot: {log[-3:]}"
        # local: the pilot steers towards the line on the left, at the constant throttle
        assert all(c.linear_x == pytest.approx(THROTTLE * MAX_LINEAR) for c in recent), recent
        assert all(c.angular_z > 0.1 for c in recent), recent

        # The human's stream stops (the page closed, the gamepad unplugged): a stop.
        t_gone = time.monotonic()
        h.spin(1.0, lambda: h.send_frame(line_frame()))
        late = last_since(t_gone + 0.5 + SLACK_S)
        assert late and all(c == Twist(0.0, 0.0) for c in late), late
        assert states[-1]["stop_reason"] == "stale_input"

        # Mode user while running: the human drives (steering -0.5 -> angular -1.0 rad/s).
        params = AsyncParameterClient(h.node, "/pilot")
        assert params.wait_for_services(timeout_sec=10)
        fut = params.set_parameters([Parameter("mode", value="user")])
        assert h.spin_until(fut.done, 30, both) and fut.result().results[0].successful
        h.spin(1.0, both)
        recent = last_since(time.monotonic() - 0.3)
        assert recent and all(
            c == Twist(pytest.approx(0.4 * MAX_LINEAR), pytest.approx(-0.5 * MAX_ANGULAR))
            for c in recent
        ), recent
        bad = params.set_parameters([Parameter("mode", value="autopilot")])
        assert h.spin_until(bad.done, 30, both)
        result = bad.result().results[0]
        assert not result.successful and "local_angle" in result.reason
        assert states[-1]["mode"] == "user"

        # A frame that cannot be read: counted, answered with a stop, no crash.
        # (A command for an earlier frame may still be on its way: from the first zero on.)
        n = len(log)

        def since_first_zero() -> list[Twist]:
            k = next((i for i in range(n, len(log)) if log[i][1] == Twist(0.0, 0.0)), None)
            return [] if k is None else [c for _, c in log[k:]]

        bad = lambda: h.send_raw_frame("bgr8", 120, 160, 480, bytes(100))  # noqa: E731
        assert h.spin_until(lambda: len(since_first_zero()) >= 5, 30.0, bad), log[n:][-3:]
        assert all(c == Twist(0.0, 0.0) for c in since_first_zero()), since_first_zero()

        # The camera dies: the watchdog stops the robot within image_timeout + a period.
        h.spin(0.5, both)
        t_dead = time.monotonic()
        h.spin(0.8, lambda: teleop.publish(m.car_to_msg(h.now(), human, h.classes)))
        zero = next((tt - t_dead for tt, c in log if tt >= t_dead and c == Twist(0, 0)), None)
        assert zero is not None and zero <= 0.25 + 0.05 + SLACK_S, zero

        # SIGTERM while driving: the last word is a stop, the exit clean.
        h.spin(0.5, both)
        proc.send_signal(signal.SIGTERM)
        sent.append(True)
        h.spin(1.5)
        assert log[-1][1] == Twist(0.0, 0.0)

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc, sig=None if sent else signal.SIGTERM)
    assert code == 0, out
    assert "frame dropped (bad_image)" in out


@pytest.mark.ros
def test_a_nan_pilot_gives_the_zero_car_command(tmp_path):
    model = nan_pilot(tmp_path / "nan.onnx")
    proc = start_node("pilot", f"model:={model}", "output:=car", "teleop_required:=false")
    got: list[CarCommand] = []

    def run(h) -> None:
        from edgedrive.ros.interfaces import import_msgs
        from edgedrive.ros.qos import command_qos

        msgs = import_msgs().msg
        h.node.create_subscription(
            msgs.CarCommand, "cmd_car", lambda c: got.append(m.car_from_msg(c)), command_qos()
        )
        h.spin_until(lambda: len(got) > 10, 60.0, lambda: h.send_frame(line_frame()))

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert len(got) > 10 and all(c == CarCommand(0.0, 0.0) for c in got), got[-3:]


@pytest.mark.ros
def test_a_car_pilot_with_a_collision_profile_stops_for_an_obstacle_and_a_stale_scan(tmp_path):
    model = line_pilot(tmp_path / "pilot.onnx")
    proc = start_node(
        "pilot",
        f"model:={model}",
        "output:=car",
        "teleop_required:=false",
        f"throttle:={THROTTLE}",
        "collision_profile:=front_sector",
    )
    got: list[tuple[float, CarCommand]] = []

    def run(h) -> None:
        from edgedrive.ros.interfaces import import_msgs
        from edgedrive.ros.qos import command_qos

        msgs = import_msgs().msg
        h.node.create_subscription(
            msgs.CarCommand,
            "cmd_car",
            lambda c: got.append((time.monotonic(), m.car_from_msg(c))),
            command_qos(),
        )
        near = np.full(720, 0.2, np.float32)  # an obstacle 0.2 m away all round

        def since(t: float) -> list[CarCommand]:
            return [c for tt, c in got if tt >= t]

        def clear_road() -> None:
            h.send_frame(line_frame())
            h.send_scan()

        h.spin_until(lambda: any(c.throttle > 0 for _, c in got), 60, clear_road)
        h.spin(0.7, clear_road)
        clear = since(time.monotonic() - 0.5)
        assert clear and all(c.throttle == pytest.approx(THROTTLE) for c in clear), clear[-3:]
        t = time.monotonic()
        h.spin(1.0, lambda: (h.send_frame(line_frame()), h.send_scan(near)))
        blocked = since(t + 0.2)
        assert blocked and all(c == CarCommand(0.0, 0.0) for c in blocked), blocked[-3:]
        h.spin(1.0, lambda: (h.send_frame(line_frame()), h.send_scan()))
        assert since(time.monotonic() - 0.3)[-1].throttle == pytest.approx(THROTTLE)
        t = time.monotonic()
        h.spin(1.2, lambda: h.send_frame(line_frame()))  # the lidar dies: 0.5 s, then stops
        stale = since(t + 0.5 + SLACK_S)
        assert stale and all(c == CarCommand(0.0, 0.0) for c in stale), stale[-3:]

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out


def _call(h, client, request, timeout_s: float = 5.0):
    """One service call; called again when a response is lost to ROS 2's discovery race."""
    for _ in range(4):
        fut = client.call_async(request)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not fut.done():
            h.ex.spin_once(timeout_sec=0.01)
        if fut.done():
            return fut.result()
    raise AssertionError("no response from the service")


@pytest.mark.ros
def test_predict_command_answers_640x480_jpegs_and_zero_for_garbage(tmp_path):
    model = line_pilot(tmp_path / "pilot.onnx")
    timing = tmp_path / "timing.json"
    proc = start_node(
        "predict_service", f"model:={model}", "throttle:=0.2", f"timing_file:={timing}"
    )
    answers = []

    def run(h) -> None:
        from edgedrive.ros.interfaces import import_msgs

        srv = import_msgs().srv
        client = h.node.create_client(srv.PredictCommand, "predict_command")
        assert client.wait_for_service(timeout_sec=20), "the service never appeared"
        for left, data in ((True, None), (False, None), (True, b"not a jpeg")):
            req = srv.PredictCommand.Request()
            req.image.header.frame_id = "camera"
            req.image.header.stamp.sec = 7
            req.image.format = "jpeg"
            if data is None:
                _, buf = cv2.imencode(".jpg", line_frame(640, 480, left))
                data = buf.tobytes()
            req.image.data = data
            answers.append(_call(h, client, req).commands)

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc, sig=signal.SIGINT)
    assert code == 0, out
    left, right, garbage = answers
    assert (left.header.frame_id, left.header.stamp.sec) == ("camera", 7)
    assert left.x == pytest.approx(0.2) and left.y > 0.1  # constant throttle; steer left
    assert right.x == pytest.approx(0.2) and right.y < -0.1
    assert (garbage.x, garbage.y) == (0.0, 0.0)
    assert "answered zero (bad_image)" in out
    t = json.loads(timing.read_text())
    assert t["dropped"] == {"bad_image": 1} and len(t["inference_ms"]) >= 2


@pytest.mark.ros
@pytest.mark.parametrize("robot", ["originbot", "donkey"])
def test_the_pilot_profile_drives_the_simulator_in_lock_step(tmp_path, robot):
    """`edgedrive up pilot` with the hand-made line pilot: every frame answered through the
    collision monitor, the robot follows the line for 10 simulated s. The Donkey car takes
    the pilot's CarCommand on cmd_car, judged by the pilot's own collision profile."""
    import io
    import threading

    from edgedrive.ros.launch import Launcher, load_profile
    from ros_support import node_env

    _, profile = load_profile("pilot")
    summary = tmp_path / "summary.json"
    if robot == "donkey":  # the collision monitor node speaks Twist: the pilot judges itself
        kept = [n for n in profile.nodes if n.name != "collision_monitor"]
        profile = profile.model_copy(update={"nodes": kept})
    for spec in profile.nodes:
        if spec.name == "pilot":
            spec.parameters.update(model=str(line_pilot(tmp_path / "pilot.onnx")), throttle=0.5)
            if robot == "donkey":
                spec.parameters.update(cmd_type="car", collision_profile="front_sector")
        if spec.name == "sim":
            spec.parameters.update(max_sim_time=10.0, summary_file=str(summary), robot=robot)
    out = io.StringIO()
    launcher = Launcher(profile, env=node_env(), out=out, stop_robot=lambda topic: None)
    stop = threading.Event()
    code: list[int] = []
    thread = threading.Thread(target=lambda: code.append(launcher.run(stop)), daemon=True)
    thread.start()
    t0 = time.monotonic()
    while not summary.exists() and time.monotonic() - t0 < 120 and thread.is_alive():
        time.sleep(0.5)
    stop.set()
    thread.join(timeout=30)
    assert summary.exists(), out.getvalue()
    s = json.loads(summary.read_text())
    assert code == [0], out.getvalue()
    assert s["steps"] == 200 and s["lockstep_timeouts"] == 0, s
    assert s["driven"], s
    if robot == "originbot":  # the hand-made pilot's gains are a differential drive's: the
        # car is only checked for being driven, frame by frame, over cmd_car
        assert s["mean_abs_cross_track_error_m"] < 0.1 and s["collisions"] == 0, s


def _service_in_process(model, *params: str):
    """A PredictServiceNode in this process (no peer needed) and edgedrive_msgs' srv module."""
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.interfaces import import_msgs
    from edgedrive.ros.nodes.predict_service import PredictServiceNode
    from ros_support import domain_id

    args = ["--ros-args", "-p", f"model:={model}", *[x for p in params for x in ("-p", p)]]
    return ros_context(args, domain_id=domain_id()), PredictServiceNode, import_msgs().srv


def _jpeg_request(srv, width: int, height: int):
    req = srv.PredictCommand.Request()
    req.image.format = "jpeg"
    req.image.data = cv2.imencode(".jpg", line_frame(width, height))[1].tobytes()
    return req


@pytest.mark.ros
def test_the_service_answers_zero_for_nan_and_a_refused_size_and_counts_why(tmp_path):
    ctx_manager, cls, srv = _service_in_process(nan_pilot(tmp_path / "nan.onnx"))
    with ctx_manager as ctx:
        node = cls(ctx)
        try:
            ok = node._on_request(_jpeg_request(srv, 320, 240), srv.PredictCommand.Response())
            odd = node._on_request(_jpeg_request(srv, 100, 100), srv.PredictCommand.Response())
            dropped = dict(node.telemetry.dropped)
        finally:
            node.close()
    assert (ok.commands.x, ok.commands.y) == (0.0, 0.0)
    assert (odd.commands.x, odd.commands.y) == (0.0, 0.0)
    assert dropped == {"nonfinite_output": 1, "bad_size": 1}


@pytest.mark.ros
def test_the_service_refuses_the_joystick_policy(tmp_path):
    from edgedrive.errors import UserError

    ctx_manager, cls, _ = _service_in_process(
        line_pilot(tmp_path / "p.onnx"), "throttle_policy:=joystick"
    )
    with ctx_manager as ctx, pytest.raises(UserError, match="no human throttle"):
        cls(ctx)


def _checked_pilot(path, steering_shift: float = 0.0):
    """``line_pilot`` with self-check reference frames (as `export pilot` stores them), the
    stored steering of frame 1 moved by ``steering_shift`` (an expectation this CPU misses)."""
    import onnx

    from edgedrive.perception import selfcheck
    from edgedrive.perception.pilot import PilotDriver

    line_pilot(path)
    drv = PilotDriver(path, selfcheck="off")
    x = np.stack([drv.preprocess(line_frame(left=left)) for left in (True, False)])
    out = selfcheck.run_frames(drv.session, x)
    out[1, 0] += steering_shift
    ref = selfcheck.Reference(
        x, out, None, 0.05, selfcheck.cpu_description(), kind="pilot", columns=drv.spec.outputs
    )
    proto = onnx.load(str(path))
    props = {p.key: p.value for p in proto.metadata_props}
    props[selfcheck.METADATA_KEY] = selfcheck.encode_reference(ref)
    onnx.helper.set_model_props(proto, props)
    onnx.save(proto, str(path))
    return path


@pytest.mark.ros
def test_a_pilot_failing_its_self_check_never_starts_the_node_or_the_service(tmp_path):
    from edgedrive.perception.selfcheck import SelfCheckError
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.nodes.pilot import PilotNode
    from ros_support import domain_id

    good = _checked_pilot(tmp_path / "good.onnx")
    bad = _checked_pilot(tmp_path / "bad.onnx", steering_shift=0.3)
    ctx_manager, cls, _ = _service_in_process(good)
    with ctx_manager as ctx:  # the reference passes: both start
        for node in (cls(ctx), PilotNode(ctx)):
            assert node.driver.selfcheck.passed and node.driver.selfcheck.identical
            node.close()
    ctx_manager, cls, _ = _service_in_process(bad)
    with ctx_manager as ctx, pytest.raises(SelfCheckError, match="reference frame 1 of 2"):
        cls(ctx)
    args = ["--ros-args", "-p", f"model:={bad}"]
    with (
        ros_context(args, domain_id=domain_id()) as ctx,
        pytest.raises(SelfCheckError, match=r"steering differs .* by 0\.3000"),
    ):
        PilotNode(ctx)
    # As its own process: exit 1 with the reason on its output.
    proc = start_node("pilot", f"model:={bad}")
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1, out
    assert "refusing to drive" in out and "self-check FAILED, the pilot must not drive" in out
    assert str(bad) in out


ESTOP_BOUND_S = 0.1  # E-stop published -> the zero heard here: one callback and two DDS hops


def _estop_harness(h, got: list, states: list) -> tuple:
    """cmd_car and ~/state logs on ``h``; (teleop, {topic: E-stop publisher})."""
    from std_msgs.msg import Bool, String

    from edgedrive.ros.estop import estop_qos
    from edgedrive.ros.interfaces import import_msgs
    from edgedrive.ros.qos import command_qos

    msgs = import_msgs().msg
    h.node.create_subscription(
        msgs.CarCommand,
        "cmd_car",
        lambda c: got.append((time.monotonic(), m.car_from_msg(c))),
        command_qos(),
    )
    h.node.create_subscription(
        String, "/pilot/state", lambda s: states.append(json.loads(s.data)), command_qos()
    )
    teleop = h.node.create_publisher(msgs.CarCommand, "teleop", command_qos())
    estops = {t: h.node.create_publisher(Bool, t, estop_qos()) for t in ("/estop", "/estop/web")}
    return teleop, estops


def _estop_node(model, *extra: str):
    # Heartbeat and camera watchdog far away: within 5 s only the E-stop can give a zero.
    return start_node(
        "pilot",
        f"model:={model}",
        "output:=car",
        "mode:=local",
        "teleop_timeout:=5.0",
        "image_timeout:=5.0",
        "estop_topics:=/estop,/estop/web",
        *extra,
    )


@pytest.mark.ros
def test_estop_stops_the_pilot_at_once_in_every_mode_holds_and_releases(tmp_path):
    from std_msgs.msg import Bool

    model = line_pilot(tmp_path / "pilot.onnx", throttle=0.3)
    proc = _estop_node(model)
    got: list[tuple[float, CarCommand]] = []
    states: list[dict] = []
    latencies: list[float] = []
    human = CarCommand(steering=-0.5, throttle=0.4)

    def run(h) -> None:
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        teleop, estops = _estop_harness(h, got, states)

        def hum() -> None:
            teleop.publish(m.car_to_msg(h.now(), human, h.classes))

        def both() -> None:
            h.send_frame(line_frame())
            hum()

        def since(t: float) -> list[CarCommand]:
            return [c for tt, c in got if tt >= t]

        h.spin_until(lambda: any(c.throttle > 0.2 for _, c in got), 60, both)  # discovery
        params = AsyncParameterClient(h.node, "/pilot")
        assert params.wait_for_services(timeout_sec=10)
        for mode in ("local", "local_angle", "user", "local", "local"):
            fut = params.set_parameters([Parameter("mode", value=mode)])
            assert h.spin_until(fut.done, 30, both) and fut.result().results[0].successful
            t = time.monotonic()
            h.spin(0.5, both)
            driving = since(t + 0.2)
            assert driving and all(c.throttle > 0.2 for c in driving), (mode, driving[-3:])
            h.spin(0.15, hum)  # no frame from here on: the pilot has no reason to publish
            t0 = time.monotonic()
            estops["/estop"].publish(Bool(data=True))
            h.spin(1.0, hum, hz=50)
            zero = [tt for tt, c in got if tt >= t0 and c == CarCommand(0.0, 0.0)]
            assert zero, (mode, since(t0))
            latencies.append(zero[0] - t0)
            # The human keeps sending, frames keep coming: stopped until released.
            t = time.monotonic()
            h.spin(0.5, both)
            held = since(t0)
            assert len(held) > 5 and all(c == CarCommand(0.0, 0.0) for c in held), held
            assert states[-1]["stop_reason"] == "estop" and states[-1]["estop_by"] == ["/estop"]
            estops["/estop"].publish(Bool(data=False))
        # Two holders: one release does not lift the other's stop.
        h.spin(0.5, both)
        estops["/estop"].publish(Bool(data=True))
        estops["/estop/web"].publish(Bool(data=True))
        h.spin(0.2, both)
        estops["/estop"].publish(Bool(data=False))
        t = time.monotonic()
        h.spin(0.5, both)
        assert all(c == CarCommand(0.0, 0.0) for c in since(t)), since(t)
        assert states[-1]["estop_by"] == ["/estop/web"]
        estops["/estop/web"].publish(Bool(data=False))
        t = time.monotonic()
        h.spin(0.5, both)
        assert since(t)[-1].throttle == pytest.approx(0.3)
        assert states[-1]["estops"] == 7

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert "E-stop held by /estop (1 since start)" in out, out
    print(f"E-stop -> zero over DDS, ms: {[round(1e3 * x, 1) for x in latencies]}")
    assert max(latencies) <= ESTOP_BOUND_S, latencies


@pytest.mark.ros
def test_a_pilot_started_while_the_estop_is_held_never_drives_until_released(tmp_path):
    from std_msgs.msg import Bool

    model = line_pilot(tmp_path / "pilot.onnx", throttle=0.3)
    got: list[tuple[float, CarCommand]] = []
    states: list[dict] = []
    procs = []

    def run(h) -> None:
        teleop, estops = _estop_harness(h, got, states)
        estops["/estop/web"].publish(Bool(data=True))  # held before the pilot exists
        procs.append(_estop_node(model))

        def both() -> None:
            h.send_frame(line_frame())
            teleop.publish(m.car_to_msg(h.now(), CarCommand(0.0, 0.4), h.classes))

        h.spin(7.0, both)
        assert len(got) > 20 and all(c == CarCommand(0.0, 0.0) for _, c in got), got[-3:]
        assert states[-1]["estop_by"] == ["/estop/web"]
        estops["/estop/web"].publish(Bool(data=False))
        t = time.monotonic()
        h.spin(0.6, both)
        after = [c for tt, c in got if tt >= t + 0.2]
        assert after and all(c.throttle == pytest.approx(0.3) for c in after), after[-3:]

    try:
        with_harness(run)
    finally:
        code, out = stop_node(procs[0]) if procs else (0, "")
    assert code == 0, out
