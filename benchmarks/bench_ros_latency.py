"""Frame -> output latency over DDS between two processes, next to the same work in process.

This process plays the camera: it publishes simulator frames (``image_raw``, or JPEG on
``image_raw/compressed``) at ``--rate`` Hz with best-effort QoS, as a camera driver does
(``--qos reliable`` on both ends for the lock-step simulator's choice), and
times each frame until the node's answer arrives: ``cmd_vel`` from ``line_follower`` (the
one just before the ``line/estimate`` carrying the frame's stamp, so a watchdog's stop is not
an answer) or ``detections`` from ``sign_detector`` (matched by header stamp). The node runs
as its own process (``edgedrive node``), one ONNX Runtime thread. Frames sent and not answered
are drops; the node's own ``/diagnostics`` (frames it received and processed since it
started, warm-up included) say whether a frame was lost on the way or never handled. The
camera builds each raw frame inside the timed span, as a driver does: serialized as
edgedrive's camera node sends it, or as an rclpy message (``--camera-message``). The
baselines, measured in the same run on the same frames: decoding the message, the detector
and (line) the controller, called in this process back to back, and paced at ``--rate`` (a
node's callback runs once a frame period, with cold caches: on these VMs that alone costs
about 3x).

Transport: ``--camera-profile`` and ``--node-profile`` pick each end's Fast DDS settings:
``edgedrive`` (the profile edgedrive's ROS context applies), ``default`` (Fast DDS's defaults:
a foreign camera driver, or ``EDGEDRIVE_DDS_PROFILE=off``) or the path of an XML profile. The
node is started on the benchmark's ``--domain``; no subscriber within ``--discovery-timeout``
s is an error that shows the node's output. Each run prints the settings in force at both
ends, the QoS, the load average, the kernel's UDP counters over the run (datagrams received,
receive-buffer overflows: whether the frames went over UDP or shared memory), frames sent,
received by the node and answered, and median / p95 next to the in-process baseline.

Run it in a network namespace with only loopback (as root), niced on a shared machine::

    tools/loopback-only nice .venv/bin/python benchmarks/bench_ros_latency.py \\
        --node line --model runs/demo/model/model.int8.onnx --rate 30 --seconds 60
    ... --node line --format jpeg ...
    ... --node sign --model runs/demo_signs/detector.onnx --rate 30

Prints medians and p95 (ms) over DDS and in process, their ratio, and the drops.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive import messages as m
from edgedrive.ros.qos import describe_qos


def frames(node: str, n: int) -> list:
    """``n`` simulator frames: the line robot on oval, or the sign robot on the sign course."""
    from edgedrive.sim.expert import PurePursuitExpert
    from edgedrive.sim.simulator import Simulator

    if node == "line":
        sim = Simulator("oval", robot="originbot", camera="originbot_x3")
    else:
        sim = Simulator("signs_route", robot="turtlebot4", camera="turtlebot4_yolo")
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    out = []
    for _ in range(n):
        out.append(obs.image)
        for _ in range(3):
            obs = sim.step(expert.step(obs, obs.stamp))
    return out


def in_process(args: argparse.Namespace, images: list, msgs: list, paced: bool) -> list[float]:
    """ms per frame: decode + detect (+ controller step), the node's work without DDS.

    Back to back, or ``paced`` at ``--rate`` (sleeping until the next frame is due, as a node
    waits between frames): a callback that runs once a frame period starts with cold caches,
    on this VM 3x slower than in a tight loop (docs/ros.md, "Where the time goes")."""
    from edgedrive.perception.preprocess import to_bgr

    if args.node == "line":
        from edgedrive.control.line import load_line_controller
        from edgedrive.ros.nodes.line_follower import LineFollowerNode

        det = LineFollowerNode._detector(args.model, 100.0, 1)
        ctrl = load_line_controller("pursuit")
    else:
        from edgedrive.perception.yolo_onnx import open_sign_detector

        det = open_sign_detector(args.model, threads=1)
    decode = m.image_from_jpeg_msg if args.format == "jpeg" else m.image_from_msg
    times = []
    period = 1.0 / args.rate if paced else 0.0
    next_t = time.perf_counter()
    for k in range(max(args.baseline_frames, len(msgs))):
        msg = msgs[k % len(msgs)]
        if period:
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        t0 = time.perf_counter()
        img = decode(msg)
        if args.node == "line":
            ctrl.step(det.detect(img), img.stamp)
        else:
            det.detect(to_bgr(img.data, img.encoding))
        times.append(1000 * (time.perf_counter() - t0))
    return times[len(msgs) // 4 :]  # the first calls warm caches up


PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def apply_profile(env: dict[str, str] | os._Environ, choice: str) -> None:
    """Set ``env`` for one end's transport: ``edgedrive``, ``default`` or an XML file."""
    from edgedrive.ros.context import APPLIED_VAR, SWITCH_VAR

    for var in (*PROFILE_ENV, APPLIED_VAR, SWITCH_VAR):
        env.pop(var, None)
    if choice == "default":
        env[SWITCH_VAR] = "off"
    elif choice != "edgedrive":
        env[PROFILE_ENV[0]] = str(Path(choice).resolve())


def start_node(args: argparse.Namespace, env: dict[str, str], log: Path) -> subprocess.Popen:
    """The node under test, on the benchmark's domain, its output into ``log``."""
    name = "line_follower" if args.node == "line" else "sign_detector"
    cmd = [sys.executable, "-m", "edgedrive.cli", "node", name, "--ros-args"]
    cmd += ["-p", f"model:={args.model}", "-p", "threads:=1", "-p", f"image_qos:={args.qos}"]
    if args.node == "line":
        cmd += ["-p", "image_timeout:=5.0"]  # no watchdog stops among the answers
    with open(log, "wb") as out:
        return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)


def udp_counters() -> dict[str, int]:
    """This network namespace's UDP counters (/proc/net/snmp): InDatagrams, RcvbufErrors, ..."""
    lines = [ln.split() for ln in Path("/proc/net/snmp").read_text().splitlines()]
    names, values = [ln for ln in lines if ln and ln[0] == "Udp:"][:2]
    return dict(zip(names[1:], map(int, values[1:]), strict=True))


def node_transport(log: Path) -> str:
    """The transport line the node's ROS context printed, or what it printed instead."""
    text = log.read_text(errors="replace") if log.exists() else ""
    for line in text.splitlines():
        if "DDS transport:" in line:
            return line.split("DDS transport:", 1)[1].strip()
    return "(the node printed no transport line)"


def frame_builder(args: argparse.Namespace, images: list, msgs: list) -> tuple[str, Any]:
    """(what the camera sends, a function of (frame index, stamp s) -> the message to publish).

    Raw frames are built per frame, inside the timed span, as a driver builds them:
    ``--camera-message serialized`` as edgedrive's camera node does (``ros.msgs.image_cdr``),
    ``rclpy`` as a Python driver building rclpy's message. JPEG frames are ``msgs``, encoded
    once (a camera in MJPEG sends its own bytes), restamped."""
    from edgedrive.ros.msgs import image_cdr, rclpy_classes

    classes = rclpy_classes()
    if args.format == "jpeg":

        def restamp(k: int, stamp_s: float) -> Any:
            msg = msgs[k]
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(m.to_ns(stamp_s), 10**9)
            return msg

        return "CompressedImage (JPEG 90)", restamp
    if args.camera_message == "serialized":
        return "serialized Image (the camera node's image_cdr)", lambda k, t: image_cdr(
            dataclasses.replace(images[k], stamp=t)
        )
    return "rclpy Image message", lambda k, t: m.image_to_msg(
        dataclasses.replace(images[k], stamp=t), classes
    )


def over_dds(
    args: argparse.Namespace, images: list, msgs: list, node_env: dict[str, str], log: Path
) -> dict:
    """``lat`` (ms per answered frame), ``sent``, ``answered`` in the timed window, ``total``
    (frames sent since the first, warm-up included), ``publish`` (ms per frame to build and
    publish it), the node's last /diagnostics (``diag``, since its start: frames received,
    processed, its own latency), the UDP counters' change."""
    from edgedrive.ros.context import ros_context
    from edgedrive.ros.qos import command_qos, image_qos

    with ros_context(domain_id=args.domain) as ctx:
        import rclpy
        from geometry_msgs.msg import Twist
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CompressedImage, Image

        node = rclpy.create_node("bench_camera", context=ctx)
        jpeg = args.format == "jpeg"
        topic = "image_raw/compressed" if jpeg else "image_raw"
        pub = node.create_publisher(CompressedImage if jpeg else Image, topic, image_qos(args.qos))
        sending, build = frame_builder(args, images, msgs)
        sent: dict[int, float] = {}  # stamp ns -> send time
        lat: list[float] = []
        pub_ms: list[float] = []
        timing = [False]

        def answered(stamp_ns: int, t: float) -> None:
            """Frame ``stamp_ns`` was answered at ``t`` (perf_counter s)."""
            if not timing[0]:
                return
            t_sent = sent.pop(stamp_ns, None)
            if t_sent is not None and t >= t_sent:
                lat.append(1000 * (t - t_sent))

        if args.node == "line":
            # A frame's answer is its cmd_vel, known as such by the line/estimate the node
            # publishes right after it with the frame's stamp: a watchdog's stop, sent when
            # frames are lost, has no estimate and answers nothing. rclpy's executor takes
            # ready subscriptions in creation order, so cmd_vel's callback runs first.
            last_cmd = [-1.0]

            def on_cmd(_: Any) -> None:
                last_cmd[0] = time.perf_counter()

            def on_estimate(est: Any) -> None:
                answered(est.header.stamp.sec * 10**9 + est.header.stamp.nanosec, last_cmd[0])

            from geometry_msgs.msg import PointStamped

            node.create_subscription(Twist, "cmd_vel", on_cmd, command_qos())
            node.create_subscription(PointStamped, "line/estimate", on_estimate, command_qos())
        else:
            from edgedrive.ros.interfaces import import_msgs

            det_type = import_msgs().msg.SignDetections
            node.create_subscription(
                det_type,
                "detections",
                lambda d: answered(
                    d.header.stamp.sec * 10**9 + d.header.stamp.nanosec, time.perf_counter()
                ),
                command_qos(),
            )
        from diagnostic_msgs.msg import DiagnosticArray

        node_diag: dict[str, str] = {}

        def on_diag(arr) -> None:
            for st in arr.status:
                if st.name.endswith(("line_follower", "sign_detector")):
                    node_diag.clear()
                    node_diag.update({kv.key: kv.value for kv in st.values})

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        proc = start_node(args, node_env, log)
        try:
            t_end = time.perf_counter() + args.discovery_timeout
            while pub.get_subscription_count() == 0:
                if proc.poll() is not None or time.perf_counter() > t_end:
                    why = (
                        f"exited with {proc.returncode}"
                        if proc.poll() is not None
                        else f"no subscriber on {topic} within {args.discovery_timeout:g} s"
                    )
                    tail = log.read_text(errors="replace")[-3000:]
                    raise SystemExit(
                        f"bench_ros_latency: the node {why} (domain {args.domain}); "
                        f"its output:\n{tail}"
                    )
                ex.spin_once(timeout_sec=0.05)
            udp0 = udp_counters()
            period = 1.0 / args.rate
            k, n_sent = 0, 0
            t0 = time.perf_counter()
            t_timed = t0 + args.warmup
            t_stop = t_timed + args.seconds
            next_t = t0
            while True:
                now = time.perf_counter()
                if now >= t_stop:
                    break
                if now >= next_t:
                    if now >= t_timed and not timing[0]:
                        timing[0] = True
                        sent.clear()
                    # The key is the ns the message carries (the builders take s, a float).
                    stamp_s = time.time_ns() / 1e9
                    ns = m.to_ns(stamp_s)
                    t_send = time.perf_counter()
                    sent[ns] = t_send
                    pub.publish(build(k % len(images), stamp_s))
                    if timing[0]:
                        pub_ms.append(1000 * (time.perf_counter() - t_send))
                    n_sent += timing[0]
                    k += 1
                    next_t += period
                # Wait for an answer until the next frame is due: an answer wakes the wait at
                # once, and polling would take a core from the node under test.
                ex.spin_once(timeout_sec=max(0.0, next_t - time.perf_counter()))
            # Answers on their way, then diagnostics that count every frame (once a second).
            t_drain = time.perf_counter() + 1.2
            while time.perf_counter() < t_drain:
                ex.spin_once(timeout_sec=0.005)
            node_diag.clear()
            t_drain = time.perf_counter() + 3.0
            while not node_diag and time.perf_counter() < t_drain:
                ex.spin_once(timeout_sec=0.05)
            udp1 = udp_counters()
        finally:
            proc.terminate()
            proc.wait(timeout=20)
            ex.shutdown()
            node.destroy_node()
    udp = {k: udp1[k] - udp0[k] for k in udp1}
    return {
        "lat": lat,
        "publish": pub_ms,
        "sending": sending,
        "sent": n_sent,
        "answered": len(lat),
        "total": k,
        "diag": dict(node_diag),
        "udp": udp,
        "qos": describe_qos(image_qos(args.qos)),
    }


def camera_commands(args: argparse.Namespace, folder: Path) -> list[list[str]]:
    """The node processes of ``--camera node`` (camera, then line follower) or ``composed``
    (both in one process): edgedrive's camera node plays ``folder`` at ``--rate``."""
    base = [sys.executable, "-m", "edgedrive.cli", "node"]
    cam = ["-p", f"source:={folder}", "-p", "loop:=true", "-p", f"rate:={float(args.rate)}"]
    cam += ["-p", f"image_qos:={args.qos}"]
    line = ["-p", f"model:={args.model}", "-p", "threads:=1", "-p", f"image_qos:={args.qos}"]
    line += ["-p", "image_timeout:=5.0"]
    if args.camera == "composed":
        return [[*base, "camera+line_follower", "--ros-args", *cam, *line]]
    return [[*base, "camera", "--ros-args", *cam], [*base, "line_follower", "--ros-args", *line]]


def from_camera_node(
    args: argparse.Namespace, images: list, node_env: dict[str, str], tmp: Path
) -> dict:
    """``--camera node|composed``: edgedrive's camera node plays the frames (BMP files, read
    and decoded after the capture stamp, as a driver converts after the exposure), and a
    frame's latency is its ``cmd_vel``'s arrival here minus its capture stamp (both on the
    system clock). The same keys as :func:`over_dds`; ``sent`` is the frames answered inside
    the timed window plus the gaps between their stamps (frames captured and not answered)."""
    import cv2

    from edgedrive.ros.context import ros_context
    from edgedrive.ros.qos import command_qos, image_qos

    folder = tmp / "frames"
    folder.mkdir()
    for k, img in enumerate(images):
        cv2.imwrite(str(folder / f"{k:04d}.bmp"), img.data)
    with ros_context(domain_id=args.domain) as ctx:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, Twist
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import Image

        node = rclpy.create_node("bench_listener", context=ctx)
        window = [float("inf"), float("inf")]  # stamps timed, system clock s
        lat: list[float] = []
        last_cmd = [-1.0]
        listened = [0]
        diags: dict[str, dict[str, str]] = {}

        def on_cmd(_: Any) -> None:
            last_cmd[0] = time.time()

        stamps: list[float] = []

        def on_estimate(est: Any) -> None:
            stamp = m.stamp_of(est.header)
            if window[0] <= stamp < window[1] and last_cmd[0] >= stamp:
                lat.append(1000 * (last_cmd[0] - stamp))
                stamps.append(stamp)

        def on_diag(arr: Any) -> None:
            for st in arr.status:
                diags[st.name] = {kv.key: kv.value for kv in st.values}

        node.create_subscription(Twist, "cmd_vel", on_cmd, command_qos())
        node.create_subscription(PointStamped, "line/estimate", on_estimate, command_qos())
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        if args.image_listener:  # a recorder or viewer on the frames
            node.create_subscription(
                Image, "image_raw", lambda _: listened.__setitem__(0, listened[0] + 1),
                image_qos(args.qos),
            )  # fmt: skip
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        logs = [tmp / f"node{i}.log" for i in range(2)]
        procs = []
        for cmd, log in zip(camera_commands(args, folder), logs, strict=False):
            with open(log, "wb") as out:
                procs.append(subprocess.Popen(cmd, env=node_env, stdout=out, stderr=out))
        try:
            t_end = time.perf_counter() + args.discovery_timeout
            while last_cmd[0] < 0:
                ended = [p.returncode for p in procs if p.poll() is not None]
                if ended or time.perf_counter() > t_end:
                    tail = "\n".join(lg.read_text(errors="replace")[-2000:] for lg in logs
                                     if lg.exists())  # fmt: skip
                    why = (
                        f"a node process exited with {ended[0]}"
                        if ended
                        else f"no cmd_vel from the line follower within {args.discovery_timeout:g} s"
                    )
                    raise SystemExit(
                        f"bench_ros_latency: {why} (domain {args.domain}); its output:\n{tail}"
                    )
                ex.spin_once(timeout_sec=0.05)
            udp0 = udp_counters()
            window[0] = time.time() + args.warmup
            window[1] = window[0] + args.seconds
            while time.time() < window[1] + 1.2:
                ex.spin_once(timeout_sec=0.1)
            diags.clear()  # counts after the window
            t_drain = time.perf_counter() + 3.0
            while len(diags) < 2 and time.perf_counter() < t_drain:
                ex.spin_once(timeout_sec=0.05)
            udp1 = udp_counters()
        finally:
            for proc in procs:
                proc.terminate()
            for proc in procs:
                proc.wait(timeout=20)
            ex.shutdown()
            node.destroy_node()
    camera = next((v for k, v in diags.items() if k.endswith("/camera")), {})
    follower = next((v for k, v in diags.items() if k.endswith("line_follower")), {})
    total = int(camera.get("processed", 0))
    transport = "in process (composed)" if args.camera == "composed" else "over DDS"
    # The camera's frames come one period apart (its pacer's schedule): a gap of k periods
    # between two answered stamps is k - 1 frames with no answer.
    period = 1.0 / args.rate
    stamps.sort()
    missed = sum(max(0, round((b - a) / period) - 1) for a, b in itertools.pairwise(stamps))
    return {
        "lat": lat,
        "publish": [],
        "sending": f"camera node frames ({transport})",
        "sent": len(lat) + missed,
        "answered": len(lat),
        "total": total,
        "diag": follower,
        "listened": listened[0] if args.image_listener else None,
        "udp": {k: udp1[k] - udp0[k] for k in udp1},
        "qos": describe_qos(image_qos(args.qos)),
        "logs": [lg.read_text(errors="replace") for lg in logs if lg.exists()],
    }


def _p95(xs: list[float]) -> float:
    return float(np.percentile(xs, 95)) if xs else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--node", choices=["line", "sign"], default="line")
    ap.add_argument("--model", default=None, help="ONNX file, or threshold (line)")
    ap.add_argument("--format", choices=["raw", "jpeg"], default="raw")
    ap.add_argument(
        "--qos", choices=["sensor", "reliable"], default="sensor", help="the frames' QoS"
    )
    ap.add_argument("--rate", type=float, default=30.0, help="frames per s")
    ap.add_argument("--seconds", type=float, default=60.0, help="timed window, s")
    ap.add_argument("--warmup", type=float, default=3.0, help="s of frames before timing")
    ap.add_argument("--baseline-frames", type=int, default=300)
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "77")))
    ap.add_argument(
        "--discovery-timeout",
        type=float,
        default=30.0,
        help="s to wait for the node's subscription",
    )
    ap.add_argument(
        "--camera-profile",
        default="edgedrive",
        help="this camera's Fast DDS settings: edgedrive, default (a foreign driver's) or an XML",
    )
    ap.add_argument(
        "--node-profile", default="edgedrive", help="the node's: edgedrive, default or an XML"
    )
    ap.add_argument(
        "--camera-range",
        choices=["LOCALHOST", "SUBNET"],
        default=None,
        help="the camera's ROS_AUTOMATIC_DISCOVERY_RANGE (default: SUBNET, ROS 2's own, with "
        "--camera-profile default, else LOCALHOST as edgedrive sets it); under LOCALHOST Fast "
        "DDS always adds its default shared memory",
    )
    ap.add_argument("--node-range", choices=["LOCALHOST", "SUBNET"], default="LOCALHOST")
    ap.add_argument(
        "--camera-message",
        choices=["serialized", "rclpy"],
        default=None,
        help="how the camera builds a raw frame: serialized (edgedrive's camera node, "
        "ros.msgs.image_cdr) or rclpy (an rclpy Image message); default: serialized with "
        "--camera-profile edgedrive, else rclpy",
    )
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="SCHED_FIFO at this priority for the camera, the node and the in-process "
        "baselines (EDGEDRIVE_RT_PRIORITY; docs/ros.md, 'Real-time priority'; default: the "
        "caller's environment, for the camera and the node)",
    )
    ap.add_argument(
        "--camera",
        choices=["bench", "node", "composed"],
        default="bench",
        help="who sends the frames: bench (this process, timed from before each frame is "
        "built), node (edgedrive's camera node as its own process, playing them from files) "
        "or composed (camera and line follower in one process, the frames handed over with "
        "no DDS); node and composed are timed from each frame's capture stamp",
    )
    ap.add_argument(
        "--image-listener",
        action="store_true",
        help="with --camera node|composed: also subscribe to image_raw here, as a recorder or "
        "viewer would, so the camera serializes and publishes every frame",
    )
    ap.add_argument(
        "--cpu-latency-us",
        type=int,
        default=None,
        help="hold the machine's CPUs to idle states at most this many us to leave, for the "
        "whole run: the camera, the node and the baselines (EDGEDRIVE_CPU_LATENCY_US; "
        "docs/ros.md, 'Idle states'; default: the caller's environment, for the camera and "
        "the node)",
    )
    args = ap.parse_args()
    if args.camera != "bench" and (args.node != "line" or args.format != "raw"):
        ap.error("--camera node|composed: with --node line and --format raw")
    if args.image_listener and args.camera == "bench":
        ap.error("--image-listener goes with --camera node or composed")
    from edgedrive.errors import UserError
    from edgedrive.ros.realtime import LATENCY_VAR, RT_VAR

    for var, value in ((RT_VAR, args.rt_priority), (LATENCY_VAR, args.cpu_latency_us)):
        if value is not None:
            os.environ[var] = str(value)
    if args.rt_priority is not None or args.cpu_latency_us is not None:
        from edgedrive.ros.context import apply_realtime_scheduling

        # Now, so that the in-process baselines run at the node's priority and idle states;
        # a value out of range is the variable's own error.
        try:
            apply_realtime_scheduling()
        except UserError as err:
            ap.error(str(err))
    if args.camera_message is None:
        args.camera_message = "serialized" if args.camera_profile == "edgedrive" else "rclpy"
    if args.model is None:
        args.model = (
            "runs/demo/model/model.int8.onnx"
            if args.node == "line"
            else "runs/demo_signs/detector.onnx"
        )
    if args.model != "threshold" and not os.path.isfile(args.model):
        sys.exit(f"--model {args.model}: no such file (make demo / edgedrive demo signs make one)")
    images = frames(args.node, 60)
    from edgedrive.ros.msgs import rclpy_classes

    classes = rclpy_classes()
    if args.format == "jpeg":
        msgs = [m.image_to_jpeg_msg(img, 90, classes) for img in images]
    else:
        msgs = [m.image_to_msg(img, classes) for img in images]
    from edgedrive.ros.context import discovery_environment, transport_environment

    # The node's environment: the benchmark's domain (a node on another domain never
    # matches), no other ROS_* of the caller's, and its own transport choice.
    node_env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    node_env["ROS_DOMAIN_ID"] = str(args.domain)
    node_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = args.node_range
    apply_profile(node_env, args.node_profile)
    apply_profile(os.environ, args.camera_profile)
    if args.camera_range is None:
        args.camera_range = "SUBNET" if args.camera_profile == "default" else "LOCALHOST"
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = args.camera_range
    discovery_environment()
    camera_transport = transport_environment().message
    load0 = os.getloadavg()
    base = in_process(args, images, msgs, paced=False)
    paced = in_process(args, images, msgs, paced=True)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "node.log"
        if args.camera == "bench":
            run = over_dds(args, images, msgs, node_env, log)
        else:
            run = from_camera_node(args, images, node_env, Path(tmp))
            log.write_text(run["logs"][-1])
        node_said = node_transport(log)
    load1 = os.getloadavg()
    lat, n_sent, n_got, diag = run["lat"], run["sent"], run["answered"], run["diag"]
    h, w = images[0].data.shape[:2]
    print(
        f"{args.node} node, {args.model}, {w}x{h} {args.format} at {args.rate:g} Hz for "
        f"{args.seconds:g} s, {args.qos} QoS ({run['qos']}), pid {os.getpid()}, "
        f"{os.cpu_count()} CPUs, load average {load0[0]:.2f} before, {load1[0]:.2f} after"
    )
    rt = os.environ.get(RT_VAR) or "off (normal priority)"
    if args.camera == "bench":
        print(f"  camera transport: {camera_transport}; discovery range {args.camera_range}")
    else:
        where = "in the line follower's process" if args.camera == "composed" else "own process"
        print(f"  camera: edgedrive's camera node ({where}), from capture stamp to cmd_vel here")
        if run["listened"] is not None:
            print(f"  image_raw listener here (a recorder's place): got {run['listened']} frames")
    print(f"  node transport:   {node_said}; discovery range {args.node_range}")
    print(f"  EDGEDRIVE_RT_PRIORITY (camera, node; baselines with --rt-priority): {rt}")
    idle = os.environ.get(LATENCY_VAR) or "off (the kernel's idle states)"
    print(f"  EDGEDRIVE_CPU_LATENCY_US (the whole machine while it is held): {idle}")
    print(f"  in process: median {statistics.median(base):.2f} ms, p95 {_p95(base):.2f} ms")
    print(
        f"  in process, paced at {args.rate:g} Hz: median {statistics.median(paced):.2f} ms, "
        f"p95 {_p95(paced):.2f} ms"
    )
    if lat:
        label = "composed:  " if args.camera == "composed" else "over DDS:  "
        print(
            f"  {label} median {statistics.median(lat):.2f} ms, p95 {_p95(lat):.2f} ms "
            f"(x{statistics.median(lat) / statistics.median(base):.2f} median, "
            f"x{_p95(lat) / _p95(base):.2f} p95; p95 {_p95(lat) - _p95(base):+.2f} ms on the "
            f"in-process one, {_p95(lat) - _p95(paced):+.2f} ms on the paced one)"
        )
        pm = run["publish"]
        if pm:
            print(
                f"  the camera sends a {run['sending']}: building and publishing it median "
                f"{statistics.median(pm):.2f} ms, p95 {_p95(pm):.2f} ms (inside the figures above)"
            )
    sent_what = "sent" if args.camera == "bench" else "captured (answered + gaps)"
    print(
        f"  timed window: frames {sent_what} {n_sent}, answered {n_got}, "
        f"unanswered {n_sent - n_got}"
    )
    if diag:
        got = int(diag.get("received", 0))
        drops = {k: v for k, v in diag.items() if k.startswith("dropped.")}
        if args.camera == "bench":
            lost = f"(lost before its callback {run['total'] - got})"
        else:  # two nodes' /diagnostics, read up to a second apart: no difference taken
            lost = "(counts from the two nodes' /diagnostics, up to 1 s apart)"
        print(
            f"  all frames (warm-up included): sent {run['total']}, the node received {got} "
            f"{lost}, processed {diag.get('processed')}, {drops or 'no drops'}; its own work "
            f"p95 {diag.get('latency_ms_p95')} ms"
        )
    else:
        print("  the node published no /diagnostics after the run")
    udp = run["udp"]
    print(
        f"  UDP over the run: {udp['InDatagrams']} datagrams received, {udp['RcvbufErrors']} "
        f"dropped for a full receive buffer, {udp['InErrors']} errors; sent {udp['OutDatagrams']}, "
        f"{udp['SndbufErrors']} refused for a full send buffer"
    )


if __name__ == "__main__":
    main()
