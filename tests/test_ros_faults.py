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
# DDS delivery and process scheduling on a loaded 2-core machine, on top of the node's own
# deadline (the timeout plus one watchdog period).
SLACK_S = 0.15


def _moving(h: Harness, since: float) -> bool:
    return any(tt >= since and c.linear_x > 0 for tt, c in h.log)


def test_a_dead_camera_stops_the_robot_then_sigterm_exits_0_with_a_stop():
    proc = start_node(
        "line_follower",
        "controller:=pd",
        f"image_timeout:={IMAGE_TIMEOUT}",
        f"watchdog_period:={PERIOD}",
    )

    sent: list[bool] = []

    def run(h: Harness) -> None:
        h.spin(6.0, h.send_frame)  # discovery, then frames at 30 Hz
        t_moving = time.monotonic() - 1.0
        assert _moving(h, t_moving), f"no forward command while frames flowed: {h.log[-3:]}"
        t_dead = time.monotonic()  # the camera dies here
        h.spin(1.0)
        delay = h.first_zero_after(t_dead)
        assert delay is not None, "no zero Twist after the frames stopped"
        assert delay <= IMAGE_TIMEOUT + PERIOD + SLACK_S, f"first zero after {delay:.3f} s"
        print(f"camera dead -> first zero Twist after {delay:.3f} s")
        # Frames again, then SIGTERM: the last word on cmd_vel is a stop, and the exit is clean.
        h.spin(2.0, h.send_frame)
        assert _moving(h, time.monotonic() - 0.5)
        proc.send_signal(signal.SIGTERM)
        sent.append(True)
        h.spin(1.5)
        assert h.log[-1][1] == Twist(0.0, 0.0)

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc, sig=None if sent else signal.SIGTERM)
    assert code == 0, out


def test_bad_frames_are_counted_answered_with_a_stop_and_do_not_crash_the_node():
    proc = start_node("line_follower", "controller:=pd")

    def run(h: Harness) -> None:
        h.spin(5.0, h.send_frame)
        # Fewer bytes than the size says; then an encoding no detector reads.
        h.spin(0.5, lambda: h.send_raw_frame("bgr8", 544, 960, 2880, bytes(1000)))
        h.spin(0.5, lambda: h.send_raw_frame("bayer_rggb8", 544, 960, 960, bytes(544 * 960)))
        t = time.monotonic()
        h.spin(0.3)
        assert not _moving(h, t)
        h.spin(2.0, h.send_frame)  # good frames again: it drives again
        assert _moving(h, time.monotonic() - 0.5)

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

        h.spin(6.0, both)
        assert _moving(h, time.monotonic() - 1.0), f"commands not passed through: {h.log[-3:]}"
        nan = np.full(720, np.nan, np.float32)

        def nan_scans() -> None:
            h.send_scan(nan)
            h.send_cmd()

        h.spin(1.0, nan_scans)  # every range NaN: no point, so nothing to stop for
        assert _moving(h, time.monotonic() - 0.3)
        t_dead = time.monotonic()  # the lidar dies; the planner goes on
        h.spin(1.5, h.send_cmd)
        timeout = 0.5  # front_sector's source_timeout_s
        delay = h.first_zero_after(t_dead)
        assert delay is not None and delay <= timeout + PERIOD + SLACK_S + 1 / 30, delay
        print(f"lidar dead -> first zero Twist after {delay:.3f} s")
        assert not _moving(h, t_dead + timeout + PERIOD + SLACK_S + 1 / 30)
        assert h.states and h.states[-1]["action"] == "timeout", h.states[-1:]

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
