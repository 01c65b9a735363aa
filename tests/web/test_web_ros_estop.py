"""The drive page's stop under ``edgedrive drive --ros``: the session tells RosSource whenever
it stops the robot (any reason), which holds it on /estop/web (std_msgs/Bool, transient local)
and, with silent_on_stop, sends nothing on the command topic meanwhile; a real pilot node in
``local`` fed by the page stops when the page goes quiet. Over DDS on loopback; runs only under
tools/loopback-only (tests/ros_support.py)."""

from __future__ import annotations

import json
import time

import pytest

from edgedrive import messages as m
from edgedrive.types import CarCommand
from ros_pilot_support import line_frame, start_local_pilot
from ros_support import domain_id, stop_node, with_harness

pytestmark = pytest.mark.ros

HEARTBEAT_S = 0.3  # the page's mux: a quiet page stops after this (s)
TICK_S = 0.05  # the session's period (RosSource's default, 20 Hz)
SLACK_S = 0.15  # DDS and scheduling on a loaded 2-core machine


class Page:
    """A page driving ``session``: :meth:`beat` ticks the session, and while ``live`` sends
    the page's heartbeat message first (a quiet page only ticks)."""

    def __init__(self, session, throttle: float = 0.4) -> None:
        self.session, self.cid = session, session.connect()
        self.live, self.last_sent = True, -1.0
        self.msg = json.dumps({"throttle": throttle})

    def beat(self) -> None:
        if self.live:
            assert self.session.on_message(self.cid, self.msg) is None
            self.last_sent = time.monotonic()
        self.session.tick()


def _session(cmd_topic: str, *, car: bool = False, silent: bool = False):
    from edgedrive.control.teleop import TeleopMux
    from edgedrive.web.drive_session import DriveSession
    from edgedrive.web.ros_source import RosSource

    src = RosSource(
        "/image_unused", cmd_topic, car=car, silent_on_stop=silent, domain_id=domain_id()
    )
    return DriveSession(src, TeleopMux(heartbeat_timeout_s=HEARTBEAT_S)), src


def _listener(ctx, cmd_topic: str):
    """A node logging (time, value) of /estop/web and (time, linear x) of ``cmd_topic``."""
    import rclpy
    from geometry_msgs.msg import Twist as TwistMsg
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Bool

    from edgedrive.ros.estop import estop_qos
    from edgedrive.ros.qos import command_qos

    node = rclpy.create_node("fake_pilot", context=ctx)
    held: list[tuple[float, bool]] = []
    cmds: list[tuple[float, float]] = []
    node.create_subscription(
        Bool, "/estop/web", lambda b: held.append((time.monotonic(), b.data)), estop_qos()
    )
    node.create_subscription(
        TwistMsg, cmd_topic, lambda t: cmds.append((time.monotonic(), t.linear.x)), command_qos()
    )
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin(seconds: float, every=None, until=None) -> None:
        end, next_t = time.monotonic() + seconds, 0.0
        while time.monotonic() < end and not (until and until()):
            if every is not None and time.monotonic() >= next_t:
                every()
                next_t = time.monotonic() + TICK_S
            ex.spin_once(timeout_sec=0.005)

    return node, held, cmds, spin


def test_the_page_estop_is_held_at_once_and_a_late_joiner_sees_it():
    from std_msgs.msg import Bool

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.estop import estop_qos

    session, src = _session("/cmd_web_unused")
    page = Page(session)
    late: list[bool] = []
    with ros_context(domain_id=domain_id()) as ctx:
        node, held, _, spin = _listener(ctx, "/cmd_web_unused")
        spin(10.0, until=lambda: bool(held))
        assert [v for _, v in held] == [True]  # no page has driven yet: stopped
        spin(0.5, page.beat)
        assert [v for _, v in held] == [True, False]  # a page drives: released
        t0 = time.monotonic()
        assert session.on_message(page.cid, json.dumps({"actions": ["estop"]})) is None
        spin(2.0, until=lambda: len(held) == 3)  # no tick: the message itself holds it
        assert [v for _, v in held] == [True, False, True]
        assert held[2][0] - t0 <= 0.1, held[2][0] - t0
        node.create_subscription(Bool, "/estop/web", lambda b: late.append(b.data), estop_qos())
        spin(10.0, until=lambda: bool(late))
        assert late == [True]  # a node started now sees the held stop
        page.msg = json.dumps({"throttle": 0.4, "actions": ["estop_release"]})
        page.beat()
        page.msg = json.dumps({"throttle": 0.4})
        spin(0.5, page.beat)
        assert [v for _, v in held] == [True, False, True, False]
        session.close()  # the app's exit holds the stop for whoever listens
        spin(2.0, until=lambda: len(held) == 5)
        assert [v for _, v in held][-1] is True and src.estop_pub.sent == 5
        node.destroy_node()


@pytest.mark.parametrize("silent", [False, True])
def test_a_quiet_page_holds_the_stop_from_a_tick_and_the_silent_option_sends_nothing(silent):
    from edgedrive.ros.context import ros_context

    session, src = _session("/cmd_web", silent=silent)
    page = Page(session)
    with ros_context(domain_id=domain_id()) as ctx:
        node, held, cmds, spin = _listener(ctx, "/cmd_web")
        spin(10.0, page.beat, until=lambda: held and not held[-1][1] and cmds)  # discovery
        spin(0.5, page.beat)
        assert cmds[-1][1] == pytest.approx(0.4 * src.max_speed)
        page.live = False  # the tab goes quiet: ticks go on, no page message arrives
        spin(HEARTBEAT_S + 0.5, page.beat)
        quiet = page.last_sent
        assert held[-1][1] is True, held
        held_after = held[-1][0] - quiet
        assert held_after <= HEARTBEAT_S + TICK_S + SLACK_S, held_after
        assert session.state()["stop_reason"] == "stale_input"
        stopped_at = held[-1][0]
        while_stopped = [v for t, v in cmds if t > stopped_at + SLACK_S]
        if silent:
            assert while_stopped == [] and src.silent_steps >= 5, while_stopped
        else:  # zeros at the tick rate: the stop for a robot with no pilot
            assert len(while_stopped) >= 5 and set(while_stopped) == {0.0}, while_stopped
        page.live = True  # the page comes back
        t_back = time.monotonic()
        spin(0.5, page.beat)
        assert held[-1][1] is False and held[-1][0] - t_back <= TICK_S + SLACK_S, held[-3:]
        assert cmds[-1][1] == pytest.approx(0.4 * src.max_speed)
        n, silent_steps = len(cmds), src.silent_steps
        session.close()
        spin(1.0)
        assert held[-1][1] is True
        if silent:  # nothing on the way out either
            assert len(cmds) == n and src.silent_steps == silent_steps + 1
        else:
            assert cmds[-1][1] == 0.0
        node.destroy_node()


def test_a_pilot_in_local_fed_by_the_page_stops_when_the_page_goes_quiet(tmp_path):
    """The reviewer's case: ``drive --ros --car --cmd-topic /teleop`` in front of a pilot node
    in ``local``; the pilot's own heartbeat (teleop_timeout) is set far away, so only the page
    can stop it within the test's window."""
    from edgedrive.ros.qos import command_qos

    proc = start_local_pilot(tmp_path, "/estop/web")
    session, src = _session("/teleop", car=True, silent=True)
    page = Page(session, throttle=0.0)  # the human's throttle is 0: the pilot's throttle drives
    got: list[tuple[float, CarCommand]] = []

    def run(h) -> None:
        from edgedrive.ros.interfaces import import_msgs

        h.node.create_subscription(
            import_msgs().msg.CarCommand,
            "cmd_car",
            lambda c: got.append((time.monotonic(), m.car_from_msg(c))),
            command_qos(),
        )

        def both() -> None:
            h.send_frame(line_frame())
            page.beat()

        def since(t: float) -> list[CarCommand]:
            return [c for tt, c in got if tt >= t]

        end = time.monotonic() + 15.0  # discovery and the pilot's start
        while time.monotonic() < end and not any(c.throttle > 0.2 for c in since(end - 15.0)):
            h.spin(0.2, both, hz=20)
        t = time.monotonic()
        h.spin(0.5, both, hz=20)
        assert since(t) and all(c.throttle == pytest.approx(0.3) for c in since(t)), since(t)
        page.live = False  # the tab goes quiet; frames keep coming, the pilot keeps predicting
        h.spin(HEARTBEAT_S + 1.0, both, hz=20)
        quiet = page.last_sent
        zero = next((tt for tt, c in got if tt >= quiet and c == CarCommand(0.0, 0.0)), None)
        assert zero is not None, since(quiet)[-3:]
        assert zero - quiet <= HEARTBEAT_S + TICK_S + SLACK_S, zero - quiet
        after = since(zero)
        assert len(after) > 10 and all(c == CarCommand(0.0, 0.0) for c in after), after[-3:]
        print(f"page quiet -> pilot's zero: {zero - quiet:.3f} s (heartbeat {HEARTBEAT_S} s)")
        page.live = True  # back: the pilot drives again
        t = time.monotonic()
        h.spin(0.6, both, hz=20)
        back = since(t + 0.3)
        assert back and all(c.throttle == pytest.approx(0.3) for c in back), back[-3:]

    try:
        with_harness(run)
    finally:
        session.close()
        code, out = stop_node(proc)
    assert code == 0, out
    assert "E-stop held by /estop/web" in out, out
