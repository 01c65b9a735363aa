"""``--cmd-type {twist,twist_stamped,car}`` on the teleop CLIs and the drive page's ROS source:
the nodes' one velocity type choice (edgedrive.ros.velocity), no other spelling. In-process
checks of what each CLI hands on; over DDS on loopback (tests/ros_support.py; the ``ros`` tests
run only under tools/loopback-only) a TwistStamped subscriber takes the stamped commands, in
``base_link``, of the keyboard, the gamepad and the drive page."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time

import pytest

from edgedrive.cli import main
from edgedrive.errors import UserError
from edgedrive.types import CarCommand
from ros_support import domain_id, node_env, stop_node

VERBS = (
    ["teleop", "keyboard"],
    ["teleop", "gamepad"],
    ["drive", "--ros"],
)
STAMPED_TOPIC = "cmd_vel"  # the teleop nodes' default topic for a Twist type


# -- the flag ------------------------------------------------------------------------------


def test_the_choices_are_the_nodes_velocity_types():
    from edgedrive.cli.teleop import CMD_TYPE_CHOICES
    from edgedrive.ros.velocity import VelocityType

    assert list(CMD_TYPE_CHOICES) == [str(k) for k in VelocityType]
    assert list(CMD_TYPE_CHOICES) == ["twist", "twist_stamped", "car"]


@pytest.mark.parametrize("verb", VERBS, ids=lambda v: "-".join(v))
@pytest.mark.parametrize("bad", ["stamped", "TwistStamped", "geometry_msgs/msg/Twist", ""])
def test_a_value_that_is_not_a_choice_is_refused_by_argparse_naming_the_choices(capsys, verb, bad):
    with pytest.raises(SystemExit) as exit_:
        main([*verb, "--cmd-type", bad])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "argument --cmd-type: invalid choice" in err, err
    assert "(choose from 'twist', 'twist_stamped', 'car')" in err, err


@pytest.mark.parametrize("verb", VERBS, ids=lambda v: "-".join(v))
def test_the_help_shows_the_choices(capsys, verb):
    with pytest.raises(SystemExit):
        main([*verb, "--help"])
    assert "--cmd-type {twist,twist_stamped,car}" in capsys.readouterr().out


class _Handed(Exception):
    """Raised by the stand-ins once they have what the CLI hands on: nothing else runs."""


@pytest.fixture
def node_params(monkeypatch):
    """The ``-p k:=v`` parameters the teleop CLIs hand to their node ({} until run)."""
    import edgedrive.ros.runner as runner

    got: dict[str, str] = {}

    def run_node(factory, argv=(), *args, **kwargs):
        pairs = [argv[i + 1] for i, x in enumerate(argv) if x == "-p"]
        got.update(dict(p.split(":=", 1) for p in pairs))
        raise _Handed

    monkeypatch.setattr(runner, "run_node", run_node)
    return got


def _replay_file(tmp_path, hold_s: float = 0.2):
    """A ps4 pad: centred, then full forward from 0.1 s until ``hold_s`` (replay time)."""
    from edgedrive.teleop.events import EV_ABS, EV_SYN, InputEvent, Recording, save_recording
    from gamepad_support import recording

    rec = recording("ps4")
    first = [e for e in rec.events if e.time <= 0.1]  # centred at 0, full forward at 0.1
    righty = next(e.code for e in first if e.time == 0.1 and e.type == EV_ABS)
    centre = next(e.value for e in first if e.time == 0.0 and e.code == righty)
    last = [InputEvent(hold_s, EV_ABS, righty, centre), InputEvent(hold_s, EV_SYN, 0, 0)]
    held = Recording(rec.name, rec.absinfo, first + last, "end", rec.meta)
    return save_recording(held, tmp_path / "ps4_forward.json")


def _teleop_args(verb: str, tmp_path) -> list[str]:
    if verb == "gamepad":
        return ["teleop", "gamepad", "--ros", "--preset", "ps4", "--replay",
                str(_replay_file(tmp_path))]  # fmt: skip
    return ["teleop", "keyboard", "--ros"]


@pytest.mark.parametrize("verb", ["keyboard", "gamepad"])
@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        ([], "twist"),
        (["--cmd-type", "twist"], "twist"),
        (["--cmd-type", "twist_stamped"], "twist_stamped"),
        (["--cmd-type", "car"], "car"),
        (["--car"], "car"),
        (["--car", "--cmd-type", "car"], "car"),
    ],
)
def test_the_teleop_clis_hand_the_node_its_cmd_type(node_params, tmp_path, verb, flags, expected):
    with pytest.raises(_Handed):
        main([*_teleop_args(verb, tmp_path), *flags])
    assert node_params["cmd_type"] == expected
    assert "car" not in node_params  # one parameter name, not the older one beside it


@pytest.mark.parametrize("verb", ["keyboard", "gamepad"])
@pytest.mark.parametrize("other", ["twist", "twist_stamped"])
def test_car_beside_another_cmd_type_is_refused_naming_both(
    node_params, tmp_path, capsys, verb, other
):
    assert main([*_teleop_args(verb, tmp_path), "--car", "--cmd-type", other]) == 1
    err = capsys.readouterr().err
    assert f"--car and --cmd-type {other} disagree: give --cmd-type only" in err, err
    assert node_params == {}  # no node started


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        ([], None),
        (["--cmd-type", "twist_stamped"], "twist_stamped"),
        (["--cmd-type", "car"], "car"),
        (["--car"], "car"),
    ],
)
def test_drive_hands_its_ros_source_the_cmd_type(monkeypatch, flags, expected):
    import edgedrive.web.ros_source as ros_source

    got: dict = {}

    def source(*args, **kwargs):
        got.update(kwargs)
        raise _Handed

    monkeypatch.setattr(ros_source, "RosSource", source)
    with pytest.raises(_Handed):
        main(["drive", "--ros", "--port", "1", *flags])
    assert got["cmd_type"] == (expected or "twist")
    assert "car" not in got


def test_the_ros_source_refuses_a_bad_cmd_type_or_car_beside_another_before_ros():
    from edgedrive.web.ros_source import RosSource

    with pytest.raises(UserError, match=r"drive: parameter cmd_type must be one of twist, "):
        RosSource("/img", "/cmd", cmd_type="bogus", domain_id=domain_id())
    with pytest.raises(UserError, match=r"cmd_type: twist, car: car disagree"):
        RosSource("/img", "/cmd", cmd_type="twist", car=True, domain_id=domain_id())


# -- over DDS ------------------------------------------------------------------------------


class Listener:
    """A node logging (arrival monotonic s, message) of ``kind``'s type on ``topic``."""

    def __init__(self, ctx, topic: str, kind: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from edgedrive.ros.qos import command_qos
        from edgedrive.ros.velocity import parse_velocity_type
        from edgedrive.ros.velocity_io import message_class

        self.node = rclpy.create_node("cmd_type_listener", context=ctx)
        self.msgs: list[tuple[float, object]] = []
        cls = message_class(parse_velocity_type(kind, "test"))
        self.node.create_subscription(
            cls, topic, lambda x: self.msgs.append((time.monotonic(), x)), command_qos()
        )
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def spin_until(self, pred, timeout: float = 60.0, every=None) -> bool:
        """Spin until ``pred()`` (calling ``every`` between spins) or ``timeout`` s, a bound
        for a loaded machine; ``pred()``'s last value."""
        end = time.monotonic() + timeout
        while not (value := pred()) and time.monotonic() < end:
            if every is not None:
                every()
            self.ex.spin_once(timeout_sec=0.01)
        return bool(value)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


@contextlib.contextmanager
def _listening(topic: str = STAMPED_TOPIC, kind: str = "twist_stamped"):
    from edgedrive.ros.context import ros_context

    with ros_context(domain_id=domain_id()) as ctx:
        s = Listener(ctx, topic, kind)
        try:
            yield s
        finally:
            s.close()


def _assert_stamped_in_base_link(msgs, since_wall: float) -> None:
    """Every message in base_link, stamped with a clock that reads this machine's time (the
    node's clock, not a zero stamp), in order."""
    stamps = [x.header.stamp.sec + x.header.stamp.nanosec * 1e-9 for _, x in msgs]
    assert {x.header.frame_id for _, x in msgs} == {"base_link"}
    assert all(since_wall - 1.0 <= s <= time.time() + 1.0 for s in stamps), stamps[:3]
    assert stamps == sorted(stamps)


@pytest.mark.ros
def test_keyboard_cmd_type_twist_stamped_reaches_a_twist_stamped_subscriber():
    t0 = time.time()
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "edgedrive.cli", "teleop", "keyboard", "--ros",
         "--cmd-type", "twist_stamped", "--rate", "20"],
        stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=node_env(), text=True,
    )  # fmt: skip
    try:
        with _listening() as s:
            assert s.spin_until(lambda: len(s.msgs) >= 3), "no TwistStamped from the keyboard"
            assert all(x.twist.linear.x == 0.0 for _, x in s.msgs)  # no key yet
            n = len(s.msgs)
            # i held (a repeat per spin): forward at the starting speed, 0.2 m/s.
            assert s.spin_until(
                lambda: any(x.twist.linear.x > 0 for _, x in s.msgs[n:]),
                every=lambda: os.write(master, b"i"),
            ), "i never moved it"
            moving = [x for _, x in s.msgs if x.twist.linear.x > 0]
            assert moving[0].twist.linear.x == pytest.approx(0.2)
            assert moving[0].twist.angular.z == 0.0
            _assert_stamped_in_base_link(s.msgs, t0)
        code, out = stop_node(proc)
        assert code == 0, out
        assert "twist_stamped commands on cmd_vel" in out, out
    finally:
        proc.kill()
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@pytest.mark.ros
def test_gamepad_cmd_type_twist_stamped_reaches_a_twist_stamped_subscriber(tmp_path):
    # Full forward held for 600 s of replay time (it runs at 1 period per tick): whenever
    # discovery ends, the moving command is still being sent.
    replay = _replay_file(tmp_path, hold_s=600.0)
    t0 = time.time()
    proc = subprocess.Popen(
        [sys.executable, "-m", "edgedrive.cli", "teleop", "gamepad", "--ros", "--preset", "ps4",
         "--replay", str(replay), "--cmd-type", "twist_stamped", "--rate", "50"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=node_env(), text=True,
    )  # fmt: skip
    try:
        with _listening() as s:
            assert s.spin_until(lambda: any(x.twist.linear.x > 0 for _, x in s.msgs)), (
                "no moving TwistStamped from the gamepad"
            )
            moving = [x for _, x in s.msgs if x.twist.linear.x > 0]
            assert moving[0].twist.linear.x == pytest.approx(0.5)  # full throttle x max_speed
            proc.send_signal(signal.SIGTERM)
            assert s.spin_until(lambda: proc.poll() is not None, timeout=30.0)
            s.spin_until(lambda: False, timeout=0.3)  # the last messages still in flight
            assert s.msgs[-1][1].twist.linear.x == 0.0  # its stop, stamped too
            _assert_stamped_in_base_link(s.msgs, t0)
        code, out = stop_node(proc, None)
        assert code == 0, out
    finally:
        proc.kill()


@pytest.mark.ros
@pytest.mark.parametrize("cmd_type", ["twist_stamped", "car"])
def test_the_drive_pages_ros_source_publishes_its_cmd_type(cmd_type):
    from edgedrive.web.ros_source import RosSource

    if cmd_type == "car":
        pytest.importorskip("edgedrive_msgs")
    topic = f"/cmd_type_drive_{cmd_type}"
    cmd = CarCommand(steering=0.5, throttle=0.4)
    t0 = time.time()
    src = RosSource(
        "/image_unused", topic, cmd_type=cmd_type, max_speed=0.3, max_turn=1.5,
        estop_topic=None, domain_id=domain_id(),
    )  # fmt: skip
    try:
        with _listening(topic, cmd_type) as s:
            assert s.spin_until(lambda: bool(s.msgs), every=lambda: src.step(cmd)), (
                f"no {cmd_type} command from the drive page's source"
            )
            x = s.msgs[-1][1]
            if cmd_type == "car":
                assert (x.steering, x.throttle) == (pytest.approx(0.5), pytest.approx(0.4))
            else:  # throttle x max_speed m/s, steering x max_turn rad/s
                assert (x.twist.linear.x, x.twist.angular.z) == (
                    pytest.approx(0.4 * 0.3),
                    pytest.approx(0.5 * 1.5),
                )
            _assert_stamped_in_base_link(s.msgs, t0)
    finally:
        src.close()
