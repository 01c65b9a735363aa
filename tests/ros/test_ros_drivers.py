"""The car and diff driver nodes over DDS, on a file-backed simulated PCA9685 that outlives
them: drive, quiet -> neutral, E-stop, SIGTERM -> neutral, SIGKILL -> the launcher's one-shot."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

from edgedrive import messages as m
from edgedrive.cli import main
from edgedrive.hardware.motors.calibration import MOTOR_CHANNELS
from edgedrive.hardware.motors.sim_board import SimBus
from edgedrive.types import CarCommand, Twist
from ros_support import domain_id, node_env, stop_node

pytestmark = pytest.mark.ros

CAR = 0x40
NEUTRAL = (370, 375)  # throttle ch 0, steering ch 1 (DonkeyCar's defaults)
DRIVING = (500, 418)  # throttle 1.0, steering 0.5 left


def calibration(tmp_path, kind: str, *sets: str):
    board = tmp_path / f"{kind}.board"
    path = tmp_path / f"{kind}.yaml"
    args = ["calibrate", kind, str(path), "--set", f"board.bus=sim:{board}"]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    SimBus.create(board, [CAR if kind == "car" else 0x60])  # powered on, asleep: no pulses yet
    return path, board


def start(node: str, cal_path, *params: str) -> subprocess.Popen:
    args = ["--ros-args", "-p", f"calibration:={cal_path}"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(
        [sys.executable, "-m", "edgedrive.cli", "node", node, *args],
        env=node_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


class Sender:
    """This process's publishers: cmd_car and /estop."""

    def __init__(self, ctx) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Bool

        from edgedrive.ros.estop import estop_qos
        from edgedrive.ros.msgs import rclpy_classes
        from edgedrive.ros.qos import command_qos

        self.classes = rclpy_classes()
        self.node = rclpy.create_node("driver_test_sender", context=ctx)
        self.car = self.node.create_publisher(self.classes[m.CAR_COMMAND], "cmd_car", command_qos())
        self.estop = self.node.create_publisher(Bool, "estop", estop_qos())
        self.bool = Bool
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.last_sent = 0.0

    def send_car(self, cmd: CarCommand) -> None:
        self.car.publish(m.car_to_msg(0.0, cmd, self.classes))
        self.last_sent = time.monotonic()

    def spin_until(
        self, cond: Callable[[], bool], timeout: float, every: Callable[[], None] | None = None
    ) -> bool:
        """Spin (calling ``every`` at 30 Hz) until ``cond()``; False after ``timeout`` s."""
        end, next_t = time.monotonic() + timeout, 0.0
        while time.monotonic() < end:
            if every is not None and time.monotonic() >= next_t:
                every()
                next_t = time.monotonic() + 1 / 30
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.005)
        return cond()

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def with_sender(test: Callable[[Sender], None]) -> None:
    from edgedrive.ros.context import ros_context

    with ros_context(domain_id=domain_id()) as ctx:
        s = Sender(ctx)
        try:
            test(s)
        finally:
            s.close()


def car_pulses(board) -> tuple[int | None, int | None]:
    sim = SimBus(board)
    try:
        return sim.pulse(CAR, 0), sim.pulse(CAR, 1)
    finally:
        sim.close()


def test_car_driver_drives_stops_when_quiet_on_estop_and_on_sigterm(tmp_path):
    cal_path, board = calibration(tmp_path, "car", "esc.arm_s=0.2")
    proc = start("car_driver", cal_path)
    forward = CarCommand(0.5, 1.0)

    def run(s: Sender) -> None:
        drive = lambda: s.send_car(forward)  # noqa: E731
        at = lambda want: lambda: car_pulses(board) == want  # noqa: E731
        assert s.spin_until(at(DRIVING), 60, drive), "the driver never drove"
        last = s.last_sent
        assert s.spin_until(at(NEUTRAL), 10), "no neutral after the commands stopped"
        neutral_at = time.monotonic()
        assert neutral_at - last >= 0.2  # not before cmd_timeout (0.25 s)
        assert s.spin_until(at(DRIVING), 10, drive)
        s.estop.publish(s.bool(data=True))
        assert s.spin_until(at(NEUTRAL), 10), "no neutral on the E-stop"
        s.spin_until(lambda: False, 0.3, drive)  # commands while held move nothing
        assert car_pulses(board) == NEUTRAL
        s.estop.publish(s.bool(data=False))
        assert s.spin_until(at(DRIVING), 10, drive), "no driving after the release"
        proc.send_signal(signal.SIGTERM)
        s.spin_until(lambda: proc.poll() is not None, 20)

    try:
        with_sender(run)
    finally:
        rc, out = stop_node(proc)
    assert rc == 0, out
    assert car_pulses(board) == NEUTRAL, out


def test_a_car_driver_started_while_the_estop_is_held_never_drives_until_released(tmp_path):
    """Neutral from start (pulses on the board) through 2 s of commands, then the release
    drives. No arming to hide a lost stop. Here it passes even with ``estop_wait:=0`` (3/3):
    the commands are reliable like the stop, so the stop comes first; the wait is for what can
    overtake it, a pilot's best-effort frames (test_ros_pilot)."""
    cal_path, board = calibration(tmp_path, "car", "esc.arm_s=0")  # no arming to hide it
    forward = CarCommand(0.5, 1.0)
    seen: list[tuple[int | None, int | None]] = []
    procs: list[subprocess.Popen] = []

    def run(s: Sender) -> None:
        s.estop.publish(s.bool(data=True))  # held before the driver exists
        procs.append(start("car_driver", cal_path))
        drive = lambda: s.send_car(forward)  # noqa: E731

        def read_board() -> bool:
            seen.append(car_pulses(board))
            return False

        started = lambda: read_board() or seen[-1] == NEUTRAL  # noqa: E731
        assert s.spin_until(started, 60, drive), "the driver never wrote neutral"
        s.spin_until(read_board, 2.0, drive)  # 2 s of commands, the board read at each spin
        assert DRIVING not in seen, seen[-3:]
        s.estop.publish(s.bool(data=False))
        assert s.spin_until(lambda: car_pulses(board) == DRIVING, 10, drive), "no release"

    try:
        with_sender(run)
    finally:
        rc, out = stop_node(procs[0]) if procs else (0, "")
    assert rc == 0, out


def test_car_driver_sigkilled_then_the_one_shot_neutral(tmp_path):
    from edgedrive.hardware.motors.neutral import neutral_for_node

    cal_path, board = calibration(tmp_path, "car", "esc.arm_s=0")
    proc = start("car_driver", cal_path, "cmd_timeout:=30.0")

    def run(s: Sender) -> None:
        drive = lambda: s.send_car(CarCommand(0.5, 1.0))  # noqa: E731
        assert s.spin_until(lambda: car_pulses(board) == DRIVING, 60, drive)

    try:
        with_sender(run)
    finally:
        proc.send_signal(signal.SIGKILL)
        stop_node(proc, None)
    assert car_pulses(board) == DRIVING  # the board holds the dead driver's last pulse
    line = neutral_for_node("car_driver", {"calibration": str(cal_path)})
    assert line and "throttle ch 0 = 370" in line
    assert car_pulses(board) == NEUTRAL


def test_diff_driver_takes_twist_stamped_and_coasts_when_quiet(tmp_path):
    cal_path, board = calibration(
        tmp_path, "diff", "wheel_base_m=0.2", "max_wheel_speed_mps=0.5", "board.address=0x60"
    )
    proc = start("diff_driver", cal_path, "cmd_type:=twist_stamped")
    left_pwm, right_pwm = MOTOR_CHANNELS[1][0], MOTOR_CHANNELS[2][0]

    def duties() -> tuple[int | None, int | None]:
        sim = SimBus(board)
        try:
            return sim.pulse(0x60, left_pwm), sim.pulse(0x60, right_pwm)
        finally:
            sim.close()

    def run(s: Sender) -> None:
        from geometry_msgs.msg import TwistStamped

        from edgedrive.ros.qos import command_qos

        pub = s.node.create_publisher(TwistStamped, "cmd_vel", command_qos())

        def drive() -> None:
            msg = TwistStamped()
            msg.twist = m.twist_to_msg(Twist(0.25, 1.0), s.classes)
            pub.publish(msg)

        # wheels 0.15 and 0.35 m/s: duty 0.3 and 0.7 of 4096 ticks
        assert s.spin_until(lambda: duties() == (1229, 2867), 60, drive), duties()
        assert s.spin_until(lambda: duties() == (0, 0), 10), "no coast after the commands stopped"

    try:
        with_sender(run)
    finally:
        rc, out = stop_node(proc)
    assert rc == 0, out
