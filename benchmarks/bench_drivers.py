"""Real latencies of the motor drivers on the file-backed simulated PCA9685 (medians).

* baseline, no ROS: a :class:`CarDriver` in this process ticked every 20 ms by a thread on
  the wall clock; commands at 30 Hz, then silence: silence -> neutral write (s);
* the ``car_driver`` node over DDS (loopback): publish -> pulse written (ms), silence ->
  neutral (s; cmd_timeout 0.25 s, tick 20 ms), SIGTERM -> neutral (ms), and the launcher's
  one-shot ``neutral_for_node`` after a SIGKILL (ms, the call in this process).

Times from the board's write log (``time.monotonic``, system-wide, so the node's writes and
this process's sends share a clock).

    tools/loopback-only .venv/bin/python benchmarks/bench_drivers.py [--runs 10]
"""

from __future__ import annotations

import argparse
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from edgedrive.hardware.motors.calibration import default_calibration, save_calibration, with_values
from edgedrive.hardware.motors.car import CarDriver
from edgedrive.hardware.motors.pca9685 import PCA9685, open_bus
from edgedrive.hardware.motors.sim_board import SimBus, led_writes
from edgedrive.types import CarCommand

ADDR, THROTTLE = 0x40, 0
STOPPED = 370


def neutral_after(board: Path, t: float) -> float | None:
    """Seconds from ``t`` to the first throttle OFF_L write of the stopped pulse after it."""
    sim = SimBus(board)
    try:
        for w in led_writes(sim.writes(), ADDR, THROTTLE):
            if w.t >= t and w.register == 0x06 + 4 * THROTTLE + 2 and w.value == STOPPED & 0xFF:
                return w.t - t
    finally:
        sim.close()
    return None


def write_after(board: Path, t: float, ticks: int) -> float | None:
    sim = SimBus(board)
    try:
        for w in led_writes(sim.writes(), ADDR, THROTTLE):
            if w.t >= t and w.register == 0x06 + 4 * THROTTLE + 2 and w.value == ticks & 0xFF:
                return w.t - t
    finally:
        sim.close()
    return None


def baseline(folder: Path, runs: int) -> list[float]:
    out = []
    for i in range(runs):
        board = folder / f"base{i}.board"
        cal = with_values(default_calibration("car"), [f"board.bus=sim:{board}", "esc.arm_s=0"])
        drv = CarDriver(cal, PCA9685(open_bus(cal.board.bus, ADDR), ADDR), timeout_s=0.25)
        drv.start(time.monotonic())
        stop = threading.Event()
        lock = threading.Lock()

        def ticker(drv: CarDriver, stop: threading.Event, lock: threading.Lock) -> None:
            while not stop.wait(0.02):
                with lock:
                    drv.tick(time.monotonic())

        th = threading.Thread(target=ticker, args=(drv, stop, lock))
        th.start()
        for _ in range(15):
            with lock:
                drv.command(CarCommand(0.0, 0.5), time.monotonic())
            last = time.monotonic()
            time.sleep(1 / 30)
        time.sleep(0.6)
        stop.set()
        th.join()
        drv.close()
        out.append(neutral_after(board, last))
    return out


def ros_runs(folder: Path, runs: int) -> dict[str, list[float]]:
    from edgedrive import messages as m
    from edgedrive.hardware.motors.neutral import neutral_for_node
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.msgs import rclpy_classes
    from edgedrive.ros.qos import command_qos

    board = folder / "node.board"
    cal_path = folder / "car.yaml"
    cal = with_values(default_calibration("car"), [f"board.bus=sim:{board}", "esc.arm_s=0"])
    save_calibration(cal, cal_path)
    SimBus.create(board, [ADDR])
    res: dict[str, list[float]] = {"cmd_to_pulse_ms": [], "quiet_to_neutral_s": []}
    res["sigterm_to_neutral_ms"], res["one_shot_ms"] = [], []
    import rclpy

    with ros_context(domain_id=77) as ctx:
        from rclpy.executors import SingleThreadedExecutor

        classes = rclpy_classes()
        node = rclpy.create_node("bench_drivers", context=ctx)
        pub = node.create_publisher(classes[m.CAR_COMMAND], "cmd_car", command_qos())
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def spin(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.002)

        env = {**__import__("os").environ, "ROS_DOMAIN_ID": "77"}
        for i in range(runs):
            proc = subprocess.Popen(
                [sys.executable, "-m", "edgedrive.cli", "node", "car_driver", "--ros-args",
                 "-p", f"calibration:={cal_path}"],
                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
            # Wait until it drives (discovery), then time: commands, silence, SIGTERM.
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                pub.publish(m.car_to_msg(0.0, CarCommand(0.0, 0.5), classes))
                spin(1 / 30)
                if SimBus(board).pulse(ADDR, THROTTLE) == 435:
                    break
            for k in range(30):
                thr = 0.3 + 0.01 * (k % 10)
                t = time.monotonic()
                pub.publish(m.car_to_msg(0.0, CarCommand(0.0, thr), classes))
                spin(1 / 30)
                last = t  # the last command's publish time
                lat = write_after(board, t, round(STOPPED + thr * 130))
                if lat is not None:
                    res["cmd_to_pulse_ms"].append(1000 * lat)
            spin(0.6)
            res["quiet_to_neutral_s"].append(neutral_after(board, last))
            pub.publish(m.car_to_msg(0.0, CarCommand(0.0, 0.5), classes))
            spin(0.1)
            t = time.monotonic()
            if i % 2 == 0:
                proc.send_signal(signal.SIGTERM)
                proc.wait(timeout=30)
                res["sigterm_to_neutral_ms"].append(1000 * neutral_after(board, t))
            else:
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
                t = time.monotonic()
                neutral_for_node("car_driver", {"calibration": str(cal_path)})
                res["one_shot_ms"].append(1000 * (time.monotonic() - t))
        ex.shutdown()
        node.destroy_node()
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--no-ros", action="store_true", help="the baseline only")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        base = baseline(folder, a.runs)
        print(f"baseline (no ROS) quiet -> neutral: median {statistics.median(base):.3f} s "
              f"(min {min(base):.3f}, max {max(base):.3f}, n {len(base)})")  # fmt: skip
        if a.no_ros:
            return
        for key, vals in ros_runs(folder, a.runs).items():
            vals = [v for v in vals if v is not None]
            if vals:
                print(f"car_driver node {key}: median {statistics.median(vals):.3f} "
                      f"(min {min(vals):.3f}, max {max(vals):.3f}, n {len(vals)})")  # fmt: skip


if __name__ == "__main__":
    main()
