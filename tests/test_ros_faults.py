"""Faults over DDS: a dead camera or lidar stops the robot, SIGTERM stops it, bad input is counted.

Each node runs as its own process (``edgedrive node ...``); this test process plays the camera,
the lidar and the planner, and listens on ``cmd_vel``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.types import Image, LaserScan, Twist
from ros_support import domain_id, node_env

pytestmark = pytest.mark.ros

IMAGE_TIMEOUT, PERIOD = 0.25, 0.05
# DDS delivery and process scheduling on a loaded 2-core machine, on top of the node's own
# deadline (the timeout plus one watchdog period).
SLACK_S = 0.15


def _node(name: str, *params: str) -> subprocess.Popen:
    args = ["--ros-args"] + [x for p in params for x in ("-p", p)]
    return subprocess.Popen(
        [sys.executable, "-m", "edgedrive.cli", "node", name, *args],
        env=node_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


class Harness:
    """This process's side: publishers for frames, scans and commands; a cmd_vel log."""

    def __init__(self, ctx) -> None:
        import rclpy
        from geometry_msgs.msg import Twist as TwistMsg
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import Image as ImageMsg
        from sensor_msgs.msg import LaserScan as ScanMsg
        from std_msgs.msg import String

        from edgedrive.ros.msgs import rclpy_classes
        from edgedrive.ros.qos import command_qos, sensor_qos

        self.classes = rclpy_classes()
        self.node = rclpy.create_node("edgedrive_fault_harness", context=ctx)
        self.image = self.node.create_publisher(ImageMsg, "image_raw", sensor_qos())
        self.scan = self.node.create_publisher(ScanMsg, "scan", sensor_qos())
        self.cmd_in = self.node.create_publisher(TwistMsg, "cmd_vel_in", command_qos())
        self.log: list[tuple[float, Twist]] = []
        self.states: list[dict] = []
        self.node.create_subscription(TwistMsg, "cmd_vel", self._on_cmd, command_qos())
        self.node.create_subscription(
            String, "/collision_monitor/state", lambda s: self.states.append(json.loads(s.data)), 10
        )
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def _on_cmd(self, msg) -> None:
        self.log.append((time.monotonic(), m.twist_from_msg(msg)))

    def spin(self, seconds: float, every: Callable[[], None] | None = None, hz: float = 30) -> None:
        end, next_t = time.monotonic() + seconds, 0.0
        while time.monotonic() < end:
            if every is not None and time.monotonic() >= next_t:
                every()
                next_t = time.monotonic() + 1 / hz
            self.ex.spin_once(timeout_sec=0.005)

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def send_frame(self, data: np.ndarray | None = None, encoding: str = "bgr8") -> None:
        if data is None:  # a dark line down the middle of a light floor
            data = np.full((544, 960, 3), 200, np.uint8)
            data[:, 470:490] = 30
        msg = m.image_to_msg(Image(stamp=self.now(), data=data, encoding=encoding), self.classes)
        self.image.publish(msg)

    def send_raw_frame(
        self, encoding: str, height: int, width: int, step: int, data: bytes
    ) -> None:
        """A frame whose fields need not agree (a broken camera driver)."""
        msg = self.classes[m.IMAGE](
            header=m.header(self.now(), "camera", self.classes),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=step,
            data=data,
        )
        self.image.publish(msg)

    def send_scan(self, ranges: np.ndarray | None = None) -> None:
        n = 720
        r = np.full(n, 3.0, np.float32) if ranges is None else ranges
        scan = LaserScan(
            stamp=self.now(),
            angle_min=-np.pi,
            angle_max=np.pi - 2 * np.pi / n,
            angle_increment=2 * np.pi / n,
            range_min=0.1,
            range_max=12.0,
            ranges=r,
        )
        self.scan.publish(m.scan_to_msg(scan, self.classes))

    def send_cmd(self) -> None:
        self.cmd_in.publish(m.twist_to_msg(Twist(0.2, 0.0), self.classes))

    def first_zero_after(self, t: float) -> float | None:
        return next((tt - t for tt, c in self.log if tt >= t and c.linear_x == 0.0), None)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _stop(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def _with_harness(test: Callable[[Harness], None]) -> None:
    from edgedrive.ros.context import ros_context

    with ros_context(domain_id=domain_id()) as ctx:
        h = Harness(ctx)
        try:
            test(h)
        finally:
            h.close()


def _moving(h: Harness, since: float) -> bool:
    return any(tt >= since and c.linear_x > 0 for tt, c in h.log)


def test_a_dead_camera_stops_the_robot_then_sigterm_exits_0_with_a_stop():
    proc = _node(
        "line_follower",
        "controller:=pd",
        f"image_timeout:={IMAGE_TIMEOUT}",
        f"watchdog_period:={PERIOD}",
    )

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
        h.spin(1.5)
        assert h.log[-1][1] == Twist(0.0, 0.0)

    try:
        _with_harness(run)
    finally:
        code, out = _stop(proc)
    assert code == 0, out


def test_bad_frames_are_counted_answered_with_a_stop_and_do_not_crash_the_node():
    proc = _node("line_follower", "controller:=pd")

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
        _with_harness(run)
    finally:
        code, out = _stop(proc)
    assert code == 0, out
    assert "frame dropped (bad_image)" in out, out


def test_a_stale_scan_stops_the_robot_and_nan_ranges_never_crash_the_monitor():
    proc = _node("collision_monitor", "profile:=front_sector", f"watchdog_period:={PERIOD}")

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
        _with_harness(run)
    finally:
        code, out = _stop(proc)
    assert code == 0, out
