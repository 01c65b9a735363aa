"""ROS 2 tests: where they may run, a DDS domain per pytest worker, and node processes.

ROS tests (marker ``ros``) talk over real DDS between processes. They run only inside a
network namespace whose one interface is ``lo`` (``tools/loopback-only``, which ``make test``
uses), so no discovery packet leaves the machine; elsewhere they skip and say why, unless
``EDGEDRIVE_ROS_TESTS=1`` opts in (discovery is still kept to this host by the project's
init helper).
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from edgedrive import messages as m
from edgedrive.types import Image, LaserScan, Twist

OPT_IN = "EDGEDRIVE_ROS_TESTS"
# + the xdist worker's index: workers on one domain would hear each other. Two suites run at
# once on one machine (Fast DDS shared memory crosses network namespaces) need distinct bases.
DOMAIN_BASE = int(os.environ.get("EDGEDRIVE_TEST_DOMAIN_BASE", "40"))


def interfaces() -> list[str]:
    """Network interfaces this process's namespace has (from /proc/net/dev)."""
    lines = Path("/proc/net/dev").read_text().splitlines()[2:]
    return sorted(line.split(":", 1)[0].strip() for line in lines if ":" in line)


def skip_reason() -> str | None:
    """Why ROS tests cannot run here, or None when they can."""
    if importlib.util.find_spec("rclpy") is None:
        return "ROS 2 is not installed (pip install -e '.[ros]', as `make test` does)"
    if interfaces() != ["lo"] and os.environ.get(OPT_IN) != "1":
        return (
            f"not in a loopback-only network namespace (interfaces: {', '.join(interfaces())}); "
            f"run under tools/loopback-only (as `make test` does), or set {OPT_IN}=1"
        )
    return None


def domain_id() -> int:
    """This pytest worker's DDS domain."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return DOMAIN_BASE + int(worker.removeprefix("gw") or 0)


def node_env(**extra: str) -> dict[str, str]:
    """Environment for a node process: this worker's domain, nothing else of the caller's ROS."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    env["ROS_DOMAIN_ID"] = str(domain_id())
    env.update(extra)
    return env


def start_python(code: str, **extra_env: str) -> subprocess.Popen:
    """``python -c code`` as a node process (stdout and stderr captured as text)."""
    return subprocess.Popen(
        [sys.executable, "-c", code],
        env=node_env(**extra_env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def raw_camera_script(frames: int, name: str = "test_camera") -> str:
    """Python for a camera process: once a subscriber matched, ``frames`` blank raw 960x544
    bgr8 frames on ``image_raw`` at 30 Hz (sensor QoS) through edgedrive's ROS context;
    prints ``sent N matched M``."""
    return f"""
import time
from edgedrive.ros.context import ros_context
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
with ros_context() as ctx:
    node = rclpy.create_node({name!r}, context=ctx)
    pub = node.create_publisher(Image, "image_raw", qos_profile_sensor_data)
    end = time.monotonic() + 60  # discovery on a loaded machine: a bound, not a wait
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.05)
    msg = Image(height=544, width=960, encoding="bgr8", step=960 * 3)
    msg.data = bytes(544 * 960 * 3)
    for _ in range({frames}):
        pub.publish(msg)
        time.sleep(1 / 30)
    print("sent", {frames}, "matched", pub.get_subscription_count(), flush=True)
"""


def start_node(name: str, *params: str) -> subprocess.Popen:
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

    def spin_until(
        self,
        pred: Callable[[], object],
        timeout: float = 60.0,
        every: Callable[[], None] | None = None,
        hz: float = 30,
    ) -> object:
        """Spin (calling ``every`` at ``hz``, as :meth:`spin`) until ``pred()`` is true or
        ``timeout`` s have passed; ``pred()``'s last value. The timeout is a bound for a loaded
        machine, not a time the test needs: assert on what it returns."""
        end, next_t = time.monotonic() + timeout, 0.0
        while not (value := pred()) and time.monotonic() < end:
            if every is not None and time.monotonic() >= next_t:
                every()
                next_t = time.monotonic() + 1 / hz
            self.ex.spin_once(timeout_sec=0.005)
        return value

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


def stop_node(proc: subprocess.Popen, sig: int | None = signal.SIGTERM) -> tuple[int, str]:
    """Stop a node (``sig``; None: it was already asked) and wait; (exit code, its output)."""
    if sig is not None and proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def with_harness(test: Callable[[Harness], None]) -> None:
    from edgedrive.ros.context import ros_context

    with ros_context(domain_id=domain_id()) as ctx:
        h = Harness(ctx)
        try:
            test(h)
        finally:
            h.close()
