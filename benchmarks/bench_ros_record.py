"""The live recorder's CPU share and drops: ``record --ros`` at 960x544x30 plus scan, odom, cmd_vel.

This process plays the robot: ``/image_raw`` (960x544 bgr8, 30 Hz, best effort, as a camera
driver; 30 different simulator frames under ``noisy`` light, in turn), ``/scan`` (720 beams, 10 Hz), ``/odom`` and ``/cmd_vel`` (30 Hz, reliable), for
``--seconds``. Two subscriber processes take them in turn, each measured from /proc over the
same publishing window (its CPU time / wall time: 100 % is one core):

- the baseline: a plain rclpy node with the recorder's raw best-effort subscriptions that only
  counts what arrives (the cost of taking the messages off DDS);
- ``edgedrive record --ros`` with ``--compression`` (zstd by default), whose bag is then
  counted with ``bag_info``.

Drops: messages published minus messages counted (the baseline) or in the bag (the recorder);
the recorder's own count of messages its queue refused is printed too. ``--camera-qos
reliable`` publishes the camera reliable (the recorder then subscribes reliable, as it follows
the publishers' QoS); ``--counter-depth`` sets the baseline's history depth (1: the nodes'
sensor QoS), to tell DDS's losses from the subscriber's. The load average is printed before
and after: other jobs share the CPUs. ``--camera-profile`` picks the camera's Fast DDS
settings: ``edgedrive`` (edgedrive's profile, as its own camera node has), ``default`` (a
foreign driver with ROS 2's defaults) or an XML file; the subscribers always run with
edgedrive's, and the settings in force at each end are printed.

    tools/loopback-only nice .venv/bin/python benchmarks/bench_ros_record.py --seconds 60
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from edgedrive import messages as m
from edgedrive.types import Image, LaserScan, Odometry, Pose2D, Twist

TOPICS = ["/image_raw", "/scan", "/odom", "/cmd_vel"]

COUNTER = """
import json, signal, threading
from collections import Counter
from edgedrive.ros.context import ros_context
from edgedrive.ros.msgs import message_class
import sys
depth, reliable = int(sys.argv[1]), sys.argv[2] == "reliable"
stop = threading.Event()
for s in (signal.SIGINT, signal.SIGTERM):
    signal.signal(s, lambda *_: stop.set())
counts = Counter()
with ros_context(own_signals=True) as ctx:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy
    node = rclpy.create_node("bench_counter", context=ctx)
    kinds = {"/image_raw": "sensor_msgs/msg/Image", "/scan": "sensor_msgs/msg/LaserScan",
             "/odom": "nav_msgs/msg/Odometry", "/cmd_vel": "geometry_msgs/msg/Twist"}
    for topic, kind in kinds.items():
        # As the recorder: reliable where the publisher is (odom, cmd_vel; the camera if asked).
        rel = topic in ("/odom", "/cmd_vel") or (topic == "/image_raw" and reliable)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
            reliability=ReliabilityPolicy.RELIABLE if rel else ReliabilityPolicy.BEST_EFFORT)
        node.create_subscription(message_class(kind), topic,
            lambda data, t=topic: counts.__setitem__(t, counts[t] + 1), qos, raw=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.05)
print(json.dumps(counts), flush=True)
"""


def camera_frames(n: int) -> list[np.ndarray]:
    """``n`` different 960x544 frames of the simulator under ``noisy`` light (sensor noise):
    as compressible as a camera's, and never one frame repeated within zstd's window."""
    from edgedrive.sim.expert import PurePursuitExpert
    from edgedrive.sim.simulator import Simulator

    sim = Simulator("oval", condition="noisy")
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs, out = sim.reset(), []
    for _ in range(n):
        out.append(obs.image.data)
        obs = sim.step(expert.step(obs, obs.stamp))
    return out


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far, s (from /proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def publish(
    proc: subprocess.Popen, seconds: float, domain: int, camera_qos: str, camera_depth: int
) -> tuple[dict[str, int], float]:
    """Publish the robot's topics for ``seconds`` once ``proc`` subscribes to all of them;
    (messages published per topic, ``proc``'s CPU share over that window, 1.0 = one core)."""
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.msgs import image_cdr, rclpy_classes
    from edgedrive.ros.qos import command_qos, image_qos, sensor_qos

    classes = rclpy_classes()
    with ros_context(domain_id=domain) as ctx:
        import rclpy
        from geometry_msgs.msg import Twist as TwistMsg
        from nav_msgs.msg import Odometry as OdomMsg
        from sensor_msgs.msg import Image as ImageMsg
        from sensor_msgs.msg import LaserScan as ScanMsg

        node = rclpy.create_node("bench_robot", context=ctx)
        camera = image_qos(camera_qos)
        camera.depth = camera_depth
        pubs = {
            "/image_raw": node.create_publisher(ImageMsg, "/image_raw", camera),
            "/scan": node.create_publisher(ScanMsg, "/scan", sensor_qos()),
            "/odom": node.create_publisher(OdomMsg, "/odom", command_qos()),
            "/cmd_vel": node.create_publisher(TwistMsg, "/cmd_vel", command_qos()),
        }
        t_end = time.monotonic() + 60
        while any(p.get_subscription_count() == 0 for p in pubs.values()):
            if time.monotonic() > t_end or proc.poll() is not None:
                raise SystemExit("the subscriber never subscribed to every topic")
            time.sleep(0.1)
        time.sleep(1.0)  # the late subscriptions settle
        rng = np.random.default_rng(0)
        pool = camera_frames(30)
        ranges = rng.uniform(0.3, 5.0, 720).astype(np.float32)
        sent = dict.fromkeys(TOPICS, 0)
        c0, w0 = cpu_s(proc.pid), time.monotonic()
        k, period = 0, 1 / 30
        next_t = w0
        while time.monotonic() - w0 < seconds:
            now = time.time()
            frame = pool[k % len(pool)]
            # As edgedrive's camera node sends a raw frame: serialized once.
            pubs["/image_raw"].publish(image_cdr(Image(stamp=now, data=frame, encoding="bgr8")))
            pose = Pose2D(0.01 * k, 0.0, 0.0)
            pubs["/odom"].publish(m.odom_to_msg(Odometry(now, pose, 0.3, 0.0), classes))
            pubs["/cmd_vel"].publish(m.twist_to_msg(Twist(0.3, 0.1), classes))
            sent["/image_raw"] += 1
            sent["/odom"] += 1
            sent["/cmd_vel"] += 1
            if k % 3 == 0:
                scan = LaserScan(now, -np.pi, np.pi - np.pi / 360, np.pi / 360, 0.1, 12.0, ranges)
                pubs["/scan"].publish(m.scan_to_msg(scan, classes))
                sent["/scan"] += 1
            k += 1
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))
        time.sleep(0.5)  # the last messages arrive
        share = (cpu_s(proc.pid) - c0) / (time.monotonic() - w0)
        node.destroy_node()
    return sent, share


def stop(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--compression", choices=["none", "lz4", "zstd"], default="zstd")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "78")))
    ap.add_argument("--camera-qos", choices=["sensor", "reliable"], default="sensor")
    ap.add_argument("--camera-depth", type=int, default=1, help="the camera's history depth")
    ap.add_argument("--counter-depth", type=int, default=1)
    ap.add_argument(
        "--camera-profile",
        default="edgedrive",
        help="the publishers' Fast DDS settings: edgedrive, default (ROS 2's) or an XML file",
    )
    args = ap.parse_args()
    load0 = os.getloadavg()
    from edgedrive.ros.context import (
        APPLIED_VAR,
        PROFILE_VAR,
        PROFILE_VAR_V3,
        RANGE_VAR,
        SWITCH_VAR,
        discovery_environment,
        transport_environment,
    )

    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    env["ROS_DOMAIN_ID"] = str(args.domain)
    for var in (PROFILE_VAR, PROFILE_VAR_V3, APPLIED_VAR, SWITCH_VAR):
        env.pop(var, None)  # the subscribers: edgedrive's own profile
        os.environ.pop(var, None)
    if args.camera_profile == "default":  # a foreign driver: ROS 2's defaults, range SUBNET
        os.environ[SWITCH_VAR] = "off"
        os.environ[RANGE_VAR] = "SUBNET"
    elif args.camera_profile != "edgedrive":
        os.environ[PROFILE_VAR] = str(Path(args.camera_profile).resolve())
    discovery_environment()
    publisher_transport = transport_environment().message
    sub_env = dict(env)
    discovery_environment(sub_env)
    subscriber_transport = transport_environment(sub_env).message
    popen = {"env": env, "stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True}

    counter = [sys.executable, "-c", COUNTER, str(args.counter_depth), args.camera_qos]
    base = subprocess.Popen(counter, **popen)
    sent_b, share_b = publish(base, args.seconds, args.domain, args.camera_qos, args.camera_depth)
    got_b = json.loads(stop(base).strip().splitlines()[-1])

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bag"
        cmd = [sys.executable, "-m", "edgedrive.cli", "record", "--ros", *TOPICS]
        cmd += ["--compression", args.compression, "--out", str(out)]
        rec = subprocess.Popen(cmd, **popen)
        sent_r, share_r = publish(
            rec, args.seconds, args.domain, args.camera_qos, args.camera_depth
        )
        log = stop(rec)
        from edgedrive.data.bag.reader import bag_info

        info = bag_info(out)
        got_r = {t: v["count"] for t, v in info["topics"].items()}
        size_mb = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 1e6
    load1 = os.getloadavg()
    print(
        f"record --ros {' '.join(TOPICS)} ({args.compression}), 960x544 bgr8 at 30 Hz "
        f"({args.camera_qos}, depth {args.camera_depth}), scan 10 Hz, odom and cmd_vel 30 Hz, {args.seconds:g} s, "
        f"{os.cpu_count()} CPUs, load average {load0[0]:.2f} before, {load1[0]:.2f} after"
    )
    print(f"  publishers' transport:  {publisher_transport}")
    print(f"  subscribers' transport: {subscriber_transport}")
    cam = "reliable" if args.camera_qos == "reliable" else "best effort"
    print(
        f"  QoS: camera {cam}, depth {args.camera_depth}; scan best effort, depth 1; odom, "
        f"cmd_vel reliable, depth 10; the recorder follows the publishers, depth 30"
    )
    print(
        f"  baseline (count only, depth {args.counter_depth}): CPU {100 * share_b:.1f} % of a core"
    )
    print(
        f"  recorder:              CPU {100 * share_r:.1f} % of a core "
        f"(x{share_r / share_b:.2f} the baseline), bag {size_mb:.0f} MB"
    )
    for t in TOPICS:
        db, dr = sent_b[t] - got_b.get(t, 0), sent_r[t] - got_r.get(t, 0)
        print(f"  {t:12s} sent {sent_r[t]:5d}: recorder dropped {dr:4d}; baseline dropped {db:4d}")
    for line in log.splitlines():
        if "NOT RECORDED" in line or "DROPPED" in line or line.startswith("recorded "):
            print("  recorder says:", line.strip())


if __name__ == "__main__":
    main()
