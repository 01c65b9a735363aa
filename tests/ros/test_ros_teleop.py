"""The teleop nodes over DDS: the keyboard node fed keys through a pty, the gamepad node
replaying a recorded pad. Each runs as its own process; this one listens."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import termios
import time

import pytest

from edgedrive import messages as m
from edgedrive.types import Twist
from gamepad_support import QUARTER_LEFT_STEERING, recording
from ros_support import domain_id, node_env, stop_node

pytestmark = pytest.mark.ros


class Listener:
    """cmd_vel (Twist), cmd_car (CarCommand), joy and the gamepad's actions, with arrival
    times (monotonic s)."""

    def __init__(self, ctx) -> None:
        import rclpy
        from geometry_msgs.msg import Twist as TwistMsg
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import Joy
        from std_msgs.msg import String

        from edgedrive.ros.msgs import rclpy_classes
        from edgedrive.ros.qos import command_qos

        self.node = rclpy.create_node("teleop_listener", context=ctx)
        self.twists: list[tuple[float, Twist]] = []
        self.cars: list[tuple[float, object]] = []
        self.joys: list[object] = []
        self.actions: list[str] = []
        now = time.monotonic
        self.node.create_subscription(
            TwistMsg, "cmd_vel", lambda x: self.twists.append((now(), m.twist_from_msg(x))),
            command_qos(),
        )  # fmt: skip
        car_cls = rclpy_classes().get(m.CAR_COMMAND)
        if car_cls is not None:
            self.node.create_subscription(
                car_cls, "cmd_car", lambda x: self.cars.append((now(), m.car_from_msg(x))),
                command_qos(),
            )  # fmt: skip
        self.node.create_subscription(Joy, "joy", self.joys.append, command_qos())
        self.node.create_subscription(
            String, "/gamepad/actions", lambda s: self.actions.append(s.data), command_qos()
        )
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def spin(self, seconds: float, until=None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
            if until is not None and until():
                return


def _with_listener(test) -> None:
    from edgedrive.ros.context import ros_context

    with ros_context(domain_id=domain_id()) as ctx:
        listener = Listener(ctx)
        try:
            test(listener)
        finally:
            listener.node.destroy_node()


def _keyboard(*flags: str) -> tuple[subprocess.Popen, int, int]:
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "edgedrive.cli", "teleop", "keyboard", "--ros", *flags],
        stdin=slave,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=node_env(),
        text=True,
    )
    return proc, master, slave


def _close(*fds: int) -> None:
    for fd in fds:
        with contextlib.suppress(OSError):
            os.close(fd)


WAIT_S = 60.0  # a bound for a loaded 2-core machine: every wait ends once its state is there


def _held_until(h: Listener, master: int, key: bytes, pred) -> float | None:
    """A key held down (a repeat per spin) until ``pred()``, or WAIT_S s: when the last repeat
    was written (monotonic s), or None if ``pred()`` never held."""
    end, last = time.monotonic() + WAIT_S, None
    while not pred() and time.monotonic() < end:
        os.write(master, key)
        last = time.monotonic()
        h.spin(0.05, until=pred)
    return last if pred() else None


def _first_zero(log: list[tuple[float, Twist]], since: float) -> float | None:
    """When the first zero Twist since ``since`` arrived (monotonic s), or None."""
    return next((t for t, c in log if t >= since and c == Twist(0.0, 0.0)), None)


def test_keyboard_node_drives_times_out_and_stops_on_sigterm_with_the_terminal_restored():
    proc, master, slave = _keyboard("--rate", "20", "--key-timeout", "0.5")
    before = termios.tcgetattr(slave)[3]

    def run(h: Listener) -> None:
        h.spin(WAIT_S, until=lambda: len(h.twists) > 5)
        assert h.twists, "no Twist from the keyboard node"
        assert termios.tcgetattr(slave)[3] != before  # raw mode
        assert all(t == Twist(0.0, 0.0) for _, t in h.twists), "moved before a key"
        # Held i: forward at the starting speed.
        forward = lambda: h.twists[-1][1] == Twist(0.2, 0.0)  # noqa: E731
        last_key = _held_until(h, master, b"i", forward)
        assert last_key is not None, h.twists[-3:]
        h.spin(WAIT_S, until=lambda: _first_zero(h.twists, last_key) is not None)
        first_zero = _first_zero(h.twists, last_key)
        assert first_zero is not None, "the key timeout never stopped it"
        # The rule's timing (no key for key_timeout s stops) is tested on an injected clock in
        # test_teleop_keyboard.py; over DDS the delay is scheduling's business: printed only.
        print(f"last key -> first zero after {first_zero - last_key:.3f} s (key timeout 0.5)")
        t = time.monotonic()
        os.write(master, b"ql")  # faster, then turn right: it turns, then SIGTERM
        h.spin(
            WAIT_S,
            until=lambda: any(
                tt >= t and c == Twist(0.0, pytest.approx(-1.1)) for tt, c in h.twists
            ),
        )
        assert any(tt >= t and c == Twist(0.0, pytest.approx(-1.1)) for tt, c in h.twists), (
            h.twists[-3:]
        )
        proc.send_signal(signal.SIGTERM)
        h.spin(WAIT_S, until=lambda: proc.poll() is not None and h.twists[-1][1] == Twist(0.0, 0.0))
        assert proc.poll() is not None and h.twists[-1][1] == Twist(0.0, 0.0), h.twists[-3:]

    try:
        _with_listener(run)
        code, out = stop_node(proc, None)
        assert code == 0, out
        assert "u    i    o" in out
        assert termios.tcgetattr(slave)[3] == before, "the terminal was left raw"
    finally:
        proc.kill()
        _close(master, slave)


def test_keyboard_node_car_commands_and_ctrl_c_quits_with_a_stop():
    pytest.importorskip("edgedrive_msgs")
    proc, master, slave = _keyboard("--car", "--rate", "20")

    def run(h: Listener) -> None:
        def last_is(throttle: float, steering: float) -> bool:
            c = h.cars[-1][1] if h.cars else None
            return c is not None and (c.throttle, c.steering) == (
                pytest.approx(throttle),
                pytest.approx(steering),
            )

        h.spin(WAIT_S, until=lambda: len(h.cars) > 5)
        assert h.cars, "no CarCommand from the keyboard node"
        # Held u: forward left, throttle 0.2 (the speed over max_speed 1) and steering 0.5.
        assert _held_until(h, master, b"u", lambda: last_is(0.2, 0.5)) is not None, h.cars[-3:]
        os.write(master, b"\x03")

        def quit_with_a_stop() -> bool:
            return proc.poll() is not None and last_is(0.0, 0.0)

        h.spin(WAIT_S, until=quit_with_a_stop)
        assert quit_with_a_stop(), (proc.poll(), h.cars[-3:])

    try:
        _with_listener(run)
        code, out = stop_node(proc, None)
        assert code == 0, out
    finally:
        proc.kill()
        _close(master, slave)


ESTOP_TOPIC = "/estop/keyboard"  # the keyboard node's default


def _estop_log(h: Listener) -> list[tuple[float, bool]]:
    """(arrival time, value) of the keyboard's E-stop topic, on the listener's node."""
    from std_msgs.msg import Bool

    from edgedrive.ros.estop import estop_qos

    held: list[tuple[float, bool]] = []
    h.node.create_subscription(
        Bool, ESTOP_TOPIC, lambda b: held.append((time.monotonic(), b.data)), estop_qos()
    )
    return held


def _graph(h: Listener) -> str:
    """What the listener's node sees of the DDS graph, for a failure's message."""
    nodes = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in h.node.get_node_names_and_namespaces())
    return f"nodes {nodes}, publishers on {ESTOP_TOPIC}: {h.node.count_publishers(ESTOP_TOPIC)}"


def _hold(h: Listener, master: int, key: bytes, seconds: float, every=None) -> None:
    """A key held down: a repeat every 50 ms for ``seconds`` (``every`` called with each)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        os.write(master, key)
        if every is not None:
            every()
        h.spin(0.05)


def test_keyboard_stopped_holds_its_estop_topic_and_in_front_of_a_pilot_sends_nothing():
    """``--topic /kb/teleop``: a pilot's input name, so auto is silent. Every stop (no key yet,
    k, another key, the key timeout, Ctrl-D) is True on /estop/keyboard with nothing on the
    command topic; the keys moving again release it."""
    from geometry_msgs.msg import Twist as TwistMsg

    from edgedrive.ros.qos import command_qos

    proc, master, slave = _keyboard("--topic", "/kb/teleop", "--key-timeout", "0.4")

    def run(h: Listener) -> None:
        held = _estop_log(h)
        cmds: list[tuple[float, Twist]] = []
        h.node.create_subscription(
            TwistMsg, "/kb/teleop", lambda x: cmds.append((time.monotonic(), m.twist_from_msg(x))),
            command_qos(),
        )  # fmt: skip
        h.spin(WAIT_S, until=lambda: bool(held))
        h.spin(0.5)  # a window for a command that must not come: it can only check less
        assert [v for _, v in held] == [True] and cmds == [], (held, cmds)  # no key yet
        for stop_key in (b"k", b" ", None, b"\x04"):  # None: the key timeout
            # Held i until the keyboard drives: the stop released, forward on the topic.
            def driving() -> bool:
                return held[-1][1] is False and bool(cmds) and cmds[-1][1] == Twist(0.2, 0.0)

            last_key = _held_until(h, master, b"i", driving)
            assert last_key is not None, (stop_key, held[-3:], cmds[-3:])
            if stop_key is not None:
                os.write(master, stop_key)
                last_key = time.monotonic()
            h.spin(WAIT_S, until=lambda: held[-1][1] is True)
            assert held[-1][1] is True, (stop_key, held)
            # A tick and DDS after the key (the timeout adds 0.4 s): printed, not asserted.
            print(f"{stop_key!r}: stop held {held[-1][0] - last_key:.3f} s after the last key")
        h.spin(WAIT_S, until=lambda: proc.poll() is not None and len(held) >= 9)
        assert [v for _, v in held] == [True, False] * 4 + [True], held
        # Silent while stopped: never a zero (the moves are 0.2 m/s), so nothing was sent for
        # a stop (by content, not arrival order: two topics can be taken in either order).
        assert all(c != Twist(0.0, 0.0) for _, c in cmds), [c for _, c in cmds][-5:]

    try:
        _with_listener(run)
        code, out = stop_node(proc, None)
        assert code == 0, out
        assert "while stopped and on exit: nothing (on_stop auto)" in out, out
    finally:
        proc.kill()
        _close(master, slave)


def test_a_pilot_in_local_fed_by_the_keyboard_stops_when_the_keyboard_stops(tmp_path):
    """``teleop keyboard --ros --car --topic /teleop`` in front of a real pilot node in
    ``local``, its heartbeat (teleop_timeout) set far away: only the keyboard's E-stop topic
    (and its silence) can stop the pilot's own throttle within the test's window."""
    from sensor_msgs.msg import Image as ImageMsg

    from edgedrive.control.teleop import STOP
    from edgedrive.ros.msgs import rclpy_classes
    from edgedrive.ros.qos import sensor_qos
    from edgedrive.types import Image
    from ros_pilot_support import line_frame, start_local_pilot

    pytest.importorskip("edgedrive_msgs")
    pilot = start_local_pilot(tmp_path, ESTOP_TOPIC)
    proc, master, slave = _keyboard("--car", "--topic", "/teleop")

    def run(h: Listener) -> None:
        classes = rclpy_classes()
        cam = h.node.create_publisher(ImageMsg, "image_raw", sensor_qos())
        frame = m.image_to_msg(Image(stamp=0.0, data=line_frame(), encoding="bgr8"), classes)
        held = _estop_log(h)

        def since(t: float) -> list:
            return [c for tt, c in h.cars if tt >= t]

        # The keyboard's held state (transient local) first: each later step reads this topic.
        h.spin(WAIT_S, until=lambda: bool(held))
        assert held, f"nothing on {ESTOP_TOPIC} in {WAIT_S} s; {_graph(h)}"
        start = time.monotonic()  # discovery and the pilot's start
        while time.monotonic() < start + WAIT_S and not any(c.throttle > 0.2 for c in since(start)):
            _hold(h, master, b"i", 0.2, lambda: cam.publish(frame))
        t = time.monotonic()
        _hold(h, master, b"i", 0.5, lambda: cam.publish(frame))
        assert since(t) and all(c.throttle == pytest.approx(0.3) for c in since(t)), since(t)
        os.write(master, b"k")  # the human stops; frames keep coming, the pilot keeps predicting
        t_stop = time.monotonic()
        end = t_stop + 1.0
        while time.monotonic() < end:
            cam.publish(frame)
            h.spin(0.05)
        zero = next((tt for tt, c in h.cars if tt >= t_stop and c == STOP), None)
        assert zero is not None, since(t_stop)[-3:]
        print(f"keyboard k -> pilot's zero: {zero - t_stop:.3f} s (heartbeat 5 s)")
        assert zero - t_stop <= 0.25, zero - t_stop  # a keyboard tick (50 ms) and DDS
        after = since(zero)
        assert len(after) > 10 and all(c == STOP for c in after), after[-3:]
        t = time.monotonic()
        _hold(h, master, b"i", 0.8, lambda: cam.publish(frame))  # keys again: it drives
        back = since(t + 0.3)
        assert back and all(c.throttle == pytest.approx(0.3) for c in back), back[-3:]
        os.write(master, b"\x03")  # Ctrl-C: the keyboard goes, the stop stays held
        t_quit = time.monotonic()
        end = t_quit + 1.0
        while time.monotonic() < end:
            cam.publish(frame)
            h.spin(0.05)
        h.spin(WAIT_S, until=lambda: held[-1][1] is True)
        assert held[-1][1] is True, (held, _graph(h))
        after = since(t_quit + 0.25)
        assert after and all(c == STOP for c in after), after[-3:]

    try:
        _with_listener(run)
        code, out = stop_node(proc, None)
        assert code == 0, out
    finally:
        proc.kill()
        _close(master, slave)
        pcode, pout = stop_node(pilot)
    assert pcode == 0, pout
    assert f"E-stop held by {ESTOP_TOPIC}" in pout, pout


def _slow_recording(tmp_path):
    """The ps4 script with its moves from 4 s on and at half speed, after DDS discovery."""
    from edgedrive.teleop.events import Recording, save_recording

    rec = recording("ps4")
    events = [e._replace(time=0.0 if e.time == 0 else 4.0 + 2 * e.time) for e in rec.events]
    slow = Recording(rec.name, rec.absinfo, events, rec.ending, rec.meta)
    return save_recording(slow, tmp_path / "ps4_slow.json")


def test_gamepad_node_drives_through_the_mux_and_stops_on_estop_and_disconnect(tmp_path):
    replay = _slow_recording(tmp_path)
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "edgedrive.cli", "node", "gamepad", "--ros-args",
            "-p", "preset:=ps4", "-p", f"replay:={replay}", "-p", "rate:=50.0",
        ],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=node_env(), text=True,
    )  # fmt: skip

    def run(h: Listener) -> None:
        # new_session comes 0.2 s before the disconnect, at 6 s of the replay.
        h.spin(20.0, until=lambda: len(h.actions) >= 2)
        h.spin(1.0)
        assert h.actions == ["record_start", "new_session"], h.actions  # E-stop: the mux's
        moving = [c for _, c in h.twists if c.linear_x > 0]
        assert moving, "never moved"
        # Full throttle x max_speed 0.5 m/s; a quarter left after the deadzone x 1.5 rad/s.
        assert max(c.linear_x for c in moving) == pytest.approx(0.5)
        assert max(c.angular_z for c in moving) == pytest.approx(
            1.5 * QUARTER_LEFT_STEERING, abs=0.03
        )
        # From the E-stop on (before new_session), nothing moves it again.
        i_last_move = max(i for i, (_, c) in enumerate(h.twists) if c.linear_x > 0)
        assert all(c == Twist(0.0, 0.0) for _, c in h.twists[i_last_move + 1 :])
        j = h.joys[-1]
        assert len(j.axes) == 6 and len(j.buttons) == 21
        assert list(j.axes) == [0.0] * 6  # disconnected: centred
        proc.send_signal(signal.SIGTERM)
        h.spin(1.5, until=lambda: proc.poll() is not None)
        h.spin(0.3)
        assert h.twists[-1][1] == Twist(0.0, 0.0)

    try:
        _with_listener(run)
        code, out = stop_node(proc, None)
        assert code == 0, out
        assert "gamepad gone" in out
    finally:
        proc.kill()


DRIVE_T0 = 6.0  # s of the replay before the pad moves: both nodes up and discovered
ESTOP_S = 0.1  # the pad's E-stop to the car's zero, with scheduling slack (measured: ms)


def _driving_script(path):
    """A ps3 pad for the donkey-pilot profile, replay times in s after DRIVE_T0: 0.0 L2 held
    (the deadman) and the right stick fully up; 2.0 d-pad up (local); 4.0 circle (E-stop);
    5.0 d-pad down (user) while stopped; 5.5 start (E-stop released) and the left stick a
    quarter left; 7.5 L2 released; 9.0 the pad disconnects."""
    from edgedrive.teleop import events as e
    from edgedrive.teleop.gamepad import load_mapping

    mp = load_mapping("ps3")
    ax = {name: code for code, name in mp.axes.items()}
    bt = {name: code for code, name in mp.buttons.items()}
    ev: list[e.InputEvent] = []
    EV_ABS = e.EV_ABS

    def at(t: float, *changes: tuple[int, int, int]) -> None:
        t = 0.0 if t < 0 else DRIVE_T0 + t
        ev.extend(e.InputEvent(t, ty, code, value) for ty, code, value in changes)
        ev.append(e.InputEvent(t, e.EV_SYN, 0, 0))

    def press(t: float, *buttons: str) -> None:
        at(t, *((e.EV_KEY, bt[b], 1) for b in buttons))
        at(t + 0.05, *((e.EV_KEY, bt[b], 0) for b in buttons))

    at(-1, *((EV_ABS, ax[a], 128) for a in ("leftx", "lefty", "rightx", "righty")))
    at(0.0, (EV_ABS, ax["lefttrigger"], 255), (EV_ABS, ax["righty"], 0))
    press(2.0, "dpup")
    press(4.0, "b")
    press(5.0, "dpdown")
    at(5.5, (EV_ABS, ax["leftx"], 63))  # a quarter of 0..255 to the left
    press(5.5, "start")
    at(7.5, (EV_ABS, ax["lefttrigger"], 0))
    at(9.0, (EV_ABS, ax["leftx"], 128))
    absinfo = {ax[a]: e.AbsRange(0, 255) for a in ("leftx", "lefty", "rightx", "righty")}
    absinfo[ax["lefttrigger"]] = absinfo[ax["righttrigger"]] = e.AbsRange(0, 255)
    rec = e.Recording("synthetic ps3 pad", absinfo, ev, "disconnect", {"synthetic": True})
    return e.save_recording(rec, path)


def _phases(states: list[dict]) -> list[str]:
    """The pilot's ~/state stream as consecutive phases: "stop", or "mode:throttle"."""
    out: list[str] = []
    for s in states:
        label = "stop" if s["stop_reason"] else f"{s['mode']}:{s['throttle']:.2f}"
        if not out or out[-1] != label:
            out.append(label)
    return out


def test_donkey_pilot_profile_gamepad_takes_over_and_stops_the_car(tmp_path):
    """The shipped donkey-pilot profile under `edgedrive up`'s launcher, with the pad replayed
    and a hand-made pilot: the deadman, the mode buttons, E-stop and a disconnect, as the
    pilot's mux and cmd_car see them."""
    import threading

    from edgedrive.control.teleop import STOP
    from edgedrive.ros.launch import Launcher, load_profile
    from pilot_models import line_pilot

    pytest.importorskip("edgedrive_msgs")
    _, profile = load_profile("donkey-pilot")
    # The camera and the car's board are this test's: frames from here, cmd_car heard here.
    kept = [n for n in profile.nodes if n.node not in ("camera", "car_driver")]
    profile = profile.model_copy(update={"nodes": kept})
    nodes = {n.name: n for n in profile.nodes}
    nodes["gamepad"].parameters["replay"] = str(_driving_script(tmp_path / "pad.json"))
    nodes["pilot"].parameters["model"] = str(line_pilot(tmp_path / "pilot.onnx", throttle=0.3))
    camera = nodes["pilot"].remap["image_raw"]
    timeout = float(nodes["pilot"].parameters["teleop_timeout"])
    out = io.StringIO()
    stopped: list[str] = []
    launcher = Launcher(profile, env=node_env(), out=out, stop_robot=stopped.append)
    stop = threading.Event()
    status: list[int] = []
    runner = threading.Thread(target=lambda: status.append(launcher.run(stop)))

    def run(h: Listener) -> None:
        from sensor_msgs.msg import Image as ImageMsg
        from sensor_msgs.msg import Joy
        from std_msgs.msg import Bool, String

        from edgedrive.ros.estop import estop_qos
        from edgedrive.ros.msgs import rclpy_classes
        from edgedrive.ros.qos import command_qos, sensor_qos
        from edgedrive.types import Image
        from ros_pilot_support import line_frame

        classes = rclpy_classes()
        states: list[dict] = []
        joys: list[tuple[float, object]] = []
        held: list[bool] = []
        h.node.create_subscription(
            Bool, "/estop/gamepad", lambda b: held.append(b.data), estop_qos()
        )
        h.node.create_subscription(
            String, "/pilot/state", lambda s: states.append(json.loads(s.data)), command_qos()
        )
        h.node.create_subscription(
            Joy, "/joy", lambda j: joys.append((time.monotonic(), j)), command_qos()
        )
        cam = h.node.create_publisher(ImageMsg, camera, sensor_qos())
        frame = line_frame()
        next_t = 0.0
        runner.start()
        end = time.monotonic() + 60.0
        while time.monotonic() < end and runner.is_alive() and "gamepad gone" not in out.getvalue():
            if time.monotonic() >= next_t:  # the camera at 20 Hz
                cam.publish(m.image_to_msg(Image(stamp=0.0, data=frame, encoding="bgr8"), classes))
                next_t = time.monotonic() + 0.05
            h.ex.spin_once(timeout_sec=0.005)
        h.spin(1.0)
        phases = _phases(states)
        expected = ["stop", "local_angle:0.50", "local:0.30", "stop", "user:0.50", "stop"]
        assert phases == expected, (phases, out.getvalue()[-4000:])
        user = [s for s in states if s["mode"] == "user" and not s["stop_reason"]]
        assert all(s["steering"] == pytest.approx(QUARTER_LEFT_STEERING, abs=0.03) for s in user)
        driving = [s for s in states if s["mode"] == "local_angle" and not s["stop_reason"]]
        assert all(s["steering"] > 0.1 for s in driving), "the pilot steers to the line's side"
        # E-stop (circle, canonical button 1) and the released deadman (L2, axis 4) go out on
        # /estop/gamepad in the tick that reads them, before its joy message: the car's first
        # zero command comes at once (within 0.1 s of the joy message, either side), not when
        # the pilot's heartbeat (teleop_timeout) lapses.
        assert held == [True, False, True, False, True], held  # start, L2, circle, start, L2
        for pressed in (lambda j: j.buttons[1] == 1, lambda j: j.axes[4] == 0.0):
            t_event = next(t for t, j in joys if pressed(j) and t > _first_drive_time(h))
            zero = next(t for t, c in h.cars if t > t_event - ESTOP_S and c == STOP)
            print(f"pad stop (joy) -> zero cmd_car: {1e3 * (zero - t_event):.1f} ms")
            assert abs(zero - t_event) <= ESTOP_S < timeout, (zero - t_event, timeout)
        assert h.cars[-1][1] == STOP
        stop.set()
        runner.join(timeout=30)

    try:
        _with_listener(run)
    finally:
        stop.set()
        runner.join(timeout=30)
    text = out.getvalue()
    assert status == [0] and stopped == [], text
    assert [r.exit_code for r in launcher.running] == [0, 0], text
    assert "mode local: set on pilot" in text and "mode user: set on pilot" in text, text


def _first_drive_time(h: Listener) -> float:
    return next(t for t, c in h.cars if c.throttle > 0)
