"""Faults over DDS: a dead camera or lidar stops the robot, SIGTERM stops it, bad input is counted.

Each node runs as its own process (``edgedrive node ...``); this test process plays the camera,
the lidar and the planner, and listens on ``cmd_vel``.
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from edgedrive.types import Twist
from ros_support import Harness, start_node, stop_node, with_harness

pytestmark = pytest.mark.ros

IMAGE_TIMEOUT, PERIOD = 0.25, 0.05
# Every wait is a deadline loop that ends as soon as the state it waits for is there: the bound
# is for a loaded 2-core machine (discovery alone can take seconds there), not a time a test
# needs. How soon a node stops is a timing, not a state: the stale-input rule's deadline is
# tested on an injected clock (tests/ros/test_input_watchdog.py); here the delay is printed only.
WAIT_S = 60.0
STEADY = 3  # commands in a row that make a state steady (a stop, say), not one in flight


def _moving(h: Harness, since: float) -> bool:
    return any(tt >= since and c.linear_x > 0 for tt, c in h.log)


def _stopped_since(h: Harness, since: float) -> bool:
    """At least STEADY commands arrived since ``since`` and the last STEADY are zero: a stop
    that holds (a frame still in flight when the input died may be answered before it)."""
    after = [c for tt, c in h.log if tt >= since]
    return len(after) >= STEADY and all(c == Twist(0.0, 0.0) for c in after[-STEADY:])


def _diag_message(diags: list, node: str) -> str:
    """The message of ``node``'s newest status in the /diagnostics messages ``diags``."""
    for arr in reversed(diags):
        for st in arr.status:
            if st.name.endswith(node):
                return st.message
    return ""


def test_a_dead_camera_stops_the_robot_then_sigterm_exits_0_with_a_stop():
    from diagnostic_msgs.msg import DiagnosticArray

    proc = start_node(
        "line_follower",
        "controller:=pd",
        f"image_timeout:={IMAGE_TIMEOUT}",
        f"watchdog_period:={PERIOD}",
    )

    sent: list[bool] = []

    def run(h: Harness) -> None:
        diags: list = []
        h.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
        # Discovery, then frames at 30 Hz until the node drives.
        assert h.spin_until(lambda: _moving(h, 0.0), WAIT_S, h.send_frame), (
            f"no forward command while frames flowed: {h.log[-3:]}"
        )
        t_dead = time.monotonic()  # the camera dies here

        def stale_stop() -> bool:  # the node says why, in its own words
            stale = "no frame for more than" in _diag_message(diags, "line_follower")
            return stale and _stopped_since(h, t_dead)

        assert h.spin_until(stale_stop, WAIT_S), (
            f"no held stop after the frames stopped: {h.log[-3:]}, "
            f"diagnostics {_diag_message(diags, 'line_follower')!r}"
        )
        delay = h.first_zero_after(t_dead)
        print(f"camera dead -> first zero Twist after {delay:.3f} s")
        # Frames again, then SIGTERM: the last word on cmd_vel is a stop, and the exit is clean.
        t_back = time.monotonic()
        assert h.spin_until(lambda: _moving(h, t_back), WAIT_S, h.send_frame), h.log[-3:]
        proc.send_signal(signal.SIGTERM)
        sent.append(True)
        assert h.spin_until(
            lambda: proc.poll() is not None and h.log[-1][1] == Twist(0.0, 0.0), WAIT_S
        ), (proc.poll(), h.log[-3:])

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc, sig=None if sent else signal.SIGTERM)
    assert code == 0, out


def test_bad_frames_are_counted_answered_with_a_stop_and_do_not_crash_the_node():
    proc = start_node("line_follower", "controller:=pd")

    def run(h: Harness) -> None:
        assert h.spin_until(lambda: _moving(h, 0.0), WAIT_S, h.send_frame), h.log[-3:]
        bad = {
            # Fewer bytes than the size says; then an encoding no detector reads.
            "short data": lambda: h.send_raw_frame("bgr8", 544, 960, 2880, bytes(1000)),
            "bayer_rggb8": lambda: h.send_raw_frame("bayer_rggb8", 544, 960, 960, bytes(544 * 960)),
        }
        for what, send_bad in bad.items():
            # Each bad frame counts as one that arrived (no stale-input stop while they come),
            # so the held stop is the node's answer to them.
            t_bad = time.monotonic()
            assert h.spin_until(lambda t=t_bad: _stopped_since(h, t), WAIT_S, send_bad), (
                f"{what}: no held stop: {h.log[-3:]}"
            )
            t_good = time.monotonic()  # good frames again: it drives again
            assert h.spin_until(lambda t=t_good: _moving(h, t), WAIT_S, h.send_frame), (
                f"after {what}: never drove again: {h.log[-3:]}"
            )

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert "frame dropped (bad_image)" in out, out


def test_a_stale_scan_stops_the_robot_and_nan_ranges_never_crash_the_monitor():
    proc = start_node("collision_monitor", "profile:=front_sector", f"watchdog_period:={PERIOD}")

    def run(h: Harness) -> None:
        def both() -> None:
            h.send_scan()
            h.send_cmd()

        assert h.spin_until(lambda: _moving(h, 0.0), WAIT_S, both), (
            f"commands not passed through: {h.log[-3:]}"
        )
        nan = np.full(720, np.nan, np.float32)

        def nan_scans() -> None:
            h.send_scan(nan)
            h.send_cmd()

        # Every range NaN: no point, so nothing to stop for. The monitor's state says when its
        # scan had no point (min_range_m None); from then on every command passes.
        n0 = len(h.states)

        def no_point() -> list[dict]:
            new = h.states[n0:]
            first = next((i for i, st in enumerate(new) if st["min_range_m"] is None), None)
            return [] if first is None else new[first:]

        assert h.spin_until(lambda: len(no_point()) >= 2 * STEADY, WAIT_S, nan_scans), h.states[-1:]
        assert all(
            st["min_range_m"] is None and st["action"] == "none" and st["ratio"] == 1.0
            for st in no_point()
        ), no_point()
        t_nan = time.monotonic()
        assert h.spin_until(lambda: _moving(h, t_nan), WAIT_S, nan_scans), h.log[-3:]
        t_dead = time.monotonic()  # the lidar dies; the planner goes on
        n1 = len(h.states)

        def timed_out() -> bool:
            late = h.states[n1:]
            return bool(late) and late[-1]["action"] == "timeout" and _stopped_since(h, t_dead)

        assert h.spin_until(timed_out, WAIT_S, h.send_cmd), (h.states[-1:], h.log[-3:])
        delay = h.first_zero_after(t_dead)
        print(f"lidar dead -> first zero Twist after {delay:.3f} s (source_timeout_s 0.5)")

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out


def test_sigterm_while_the_camera_still_streams_leaves_the_stop_as_the_last_command():
    """A camera does not stop with the line follower: frames keep coming while the node shuts
    down, and none of them may be answered after its stop."""
    proc = start_node("line_follower", "controller:=pd")
    sent: list[bool] = []

    def run(h: Harness) -> None:
        assert h.spin_until(lambda: _moving(h, 0.0), WAIT_S, h.send_frame, hz=100), h.log[-3:]
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        sent.append(True)
        assert h.spin_until(lambda: proc.poll() is not None, WAIT_S, h.send_frame, hz=100)

        def stop_in() -> int | None:  # index of the first zero since SIGTERM
            return next(
                (i for i, (tt, c) in enumerate(h.log) if tt >= t_term and c == Twist(0.0, 0.0)),
                None,
            )

        assert h.spin_until(lambda: stop_in() is not None, WAIT_S), "no stop after SIGTERM"
        # Commands still in flight from the gone node arrive within a few ms; wait until none
        # has come for 0.5 s (a bound on their delivery, not on the node).
        quiet = {"n": len(h.log), "since": time.monotonic()}

        def settled() -> bool:
            if len(h.log) != quiet["n"]:
                quiet.update(n=len(h.log), since=time.monotonic())
            return time.monotonic() - quiet["since"] >= 0.5

        h.spin_until(settled, 10.0)
        after = [c for _, c in h.log[stop_in() :] if c != Twist(0.0, 0.0)]
        assert after == [], f"{len(after)} commands after the stop, the last {after[-1]}"

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc, sig=None if sent else signal.SIGTERM)
    assert code == 0, out
