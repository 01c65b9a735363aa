"""The one way edgedrive starts ROS 2: discovery kept on this host unless the user says otherwise,
and a Fast DDS transport that carries camera frames whole.

DDS discovery multicasts on every network interface by default. ``ros_context`` keeps it on
this host before rclpy initializes: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` on Iron and
later (Jazzy, the PyPI wheels), ``ROS_LOCALHOST_ONLY=1`` on Humble and older, which have no
discovery range and would silently ignore it. Not when the user chose how discovery reaches
(``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_STATIC_PEERS``, ``ROS_LOCALHOST_ONLY``, or a Fast
DDS discovery server, ``ROS_DISCOVERY_SERVER``, as a TurtleBot 4 uses): on a real robot they
will, to reach the robot from a PC. It says at start which discovery is in force.

Transport (docs/ros.md, "Camera frames over DDS"): Fast DDS's default shared-memory segment is
512 KB, a third of one 960x544 bgr8 frame, and a writer that runs out of it overwrites
fragments its readers have not taken yet, so best-effort frames were lost between two
processes on one host. ``ros_context`` points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at a profile
of edgedrive's (shared memory with :data:`SHM_SEGMENT_BYTES` segments for processes on one
host, UDPv4 with larger socket buffers for other machines) unless the user configured Fast DDS
themselves, and does nothing under another RMW (CycloneDDS reads ``CYCLONEDDS_URI``).
It reaches only the processes that edgedrive starts and their children.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile
from collections.abc import Iterator, MutableMapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgedrive.errors import UserError

RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
LOCALHOST_ONLY_VAR = "ROS_LOCALHOST_ONLY"
DISCOVERY_SERVER_VAR = "ROS_DISCOVERY_SERVER"
# Any of these set by the user means they chose how far discovery reaches.
USER_RANGE_VARS = (RANGE_VAR, "ROS_STATIC_PEERS", LOCALHOST_ONLY_VAR, DISCOVERY_SERVER_VAR)
#: Distributions (ROS_DISTRO, set by a sourced setup.bash) without ROS_AUTOMATIC_DISCOVERY_RANGE,
#: which came with Iron: there ROS_LOCALHOST_ONLY=1 keeps discovery on the host.
DISTROS_WITHOUT_RANGE = ("humble", "galactic", "foxy", "eloquent", "dashing")
INSTALL_HINT = (
    "pip install 'edgedrive[ros]' (ROS 2 Jazzy wheels from PyPI), or source a ROS 2 Jazzy install"
)

#: Fast DDS 2.x (ROS 2 Jazzy's, the PyPI wheels' 2.14) reads its XML profiles from this file.
PROFILE_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: Fast DDS 3.x's name for the same (ROS 2 Kilted and later); set too, so a newer one finds it.
PROFILE_VAR_V3 = "FASTDDS_DEFAULT_PROFILES_FILE"
#: Fast DDS also loads this file from the working directory, unless SKIP_DEFAULT_XML_FILE=1.
CWD_PROFILE = "DEFAULT_FASTRTPS_PROFILES.xml"
#: Set by the user, any of these means they configured Fast DDS's transports or XML themselves.
USER_FASTDDS_VARS = (
    PROFILE_VAR,
    PROFILE_VAR_V3,
    "FASTDDS_BUILTIN_TRANSPORTS",
    "RMW_FASTRTPS_USE_QOS_FROM_XML",
)
#: ``auto`` (the default): edgedrive's profile; ``udp``: its UDP part alone (a process taking
#: frames from a foreign driver, whose 512 KB shared memory loses them; needs a discovery range
#: other than LOCALHOST, under which Fast DDS adds its default shared memory); ``off``: Fast
#: DDS's defaults (a foreign driver's view of the graph).
SWITCH_VAR = "EDGEDRIVE_DDS_PROFILE"
SWITCH_CHOICES = ("auto", "udp", "off")
#: The profile file edgedrive set, so that its child processes know the profile is its own.
APPLIED_VAR = "EDGEDRIVE_DDS_PROFILE_APPLIED"
FASTDDS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")

#: Shared-memory segment per participant, bytes: about forty 960x544 bgr8 frames (1.5 MB) in
#: flight before a writer overwrites any (Fast DDS's default, 512 KB, holds a third of one).
#: Measured at load 9-11 on 2 cores, 60 Hz: 16 MB lost 271 of 1980 frames to a starved
#: reader, 64 MB 8 of 1380. Pages count only once written: a camera's writer fills its segment
#: over time, other processes hardly touch theirs (Docker: --shm-size above the default 64 MB).
SHM_SEGMENT_BYTES = 64 * 1024 * 1024
#: Descriptors a reader's shared-memory port holds (Fast DDS's default 512); a raw frame is
#: 24 fragments of 64 KB.
SHM_PORT_QUEUE = 1024
#: UDP socket buffers, bytes (the kernel caps them at net.core.rmem_max / wmem_max); two
#: frames of fragments, for traffic between machines.
UDP_BUFFER_BYTES = 4 * 1024 * 1024


class RosUnavailableError(UserError, RuntimeError):
    """rclpy (the ``ros`` extra) is not importable here; the message says how to install it."""


def discovery_environment(env: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Keep discovery on this host in ``env`` (default ``os.environ``) unless the user chose.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, or ``ROS_LOCALHOST_ONLY=1`` where ROS_DISTRO
    names a distribution without discovery ranges (:data:`DISTROS_WITHOUT_RANGE`). Returns the
    variables this call set (empty when the user's choice stands). Child processes started
    with ``env`` inherit the same setting.
    """
    env = os.environ if env is None else env
    if any(env.get(v) for v in USER_RANGE_VARS):
        return {}
    if env.get("ROS_DISTRO", "").strip().lower() in DISTROS_WITHOUT_RANGE:
        env[LOCALHOST_ONLY_VAR] = "1"
        return {LOCALHOST_ONLY_VAR: "1"}
    env[RANGE_VAR] = "LOCALHOST"
    return {RANGE_VAR: "LOCALHOST"}


def describe_discovery(env: MutableMapping[str, str] | None = None) -> str:
    """Which discovery is in force in ``env``, in words (the line printed at start)."""
    env = os.environ if env is None else env
    server = env.get(DISCOVERY_SERVER_VAR)
    if server:
        return (
            f"{DISCOVERY_SERVER_VAR}={server}: a Fast DDS discovery server (this host finds "
            "the others through it)"
        )
    said = [f"{v}={env[v]}" for v in USER_RANGE_VARS if env.get(v)]
    if not said:
        return "Fast DDS's default (every interface, multicast)"
    rng = env.get(RANGE_VAR, "").upper()
    if rng == "LOCALHOST" or (not rng and env.get(LOCALHOST_ONLY_VAR) == "1"):
        reach = "this host only"
    elif rng == "OFF":
        reach = "off: only ROS_STATIC_PEERS" if env.get("ROS_STATIC_PEERS") else "off"
    elif rng in ("SUBNET", "SYSTEM_DEFAULT"):
        reach = "the local subnet (multicast)"
    else:
        reach = "as set"
    return f"{', '.join(said)}: {reach}"


def fastdds_profile_xml(
    shm: bool = True,
    udp: bool = True,
    shm_segment_bytes: int = SHM_SEGMENT_BYTES,
    udp_buffer_bytes: int = UDP_BUFFER_BYTES,
    shm_port_queue: int = SHM_PORT_QUEUE,
) -> str:
    """A Fast DDS 2.x XML profile: the default participant's transports, nothing else.

    ``shm``: shared memory for participants on this host, segments of ``shm_segment_bytes``.
    ``udp``: UDPv4 (discovery and traffic between machines), socket buffers of
    ``udp_buffer_bytes`` (0: the kernel's default). With both, Fast DDS sends to a reader on
    this host through shared memory and to one elsewhere over UDP. QoS stays the rmw's.
    """
    if not (shm or udp):
        raise ValueError("fastdds_profile_xml: at least one of shm and udp")
    descriptors, ids = [], []
    if shm:
        ids.append("edgedrive_shm")
        descriptors.append(
            "      <transport_descriptor>\n"
            "        <transport_id>edgedrive_shm</transport_id>\n"
            "        <type>SHM</type>\n"
            f"        <segment_size>{int(shm_segment_bytes)}</segment_size>\n"
            f"        <port_queue_capacity>{int(shm_port_queue)}</port_queue_capacity>\n"
            "      </transport_descriptor>\n"
        )
    if udp:
        ids.append("edgedrive_udp")
        buffers = (
            f"        <sendBufferSize>{int(udp_buffer_bytes)}</sendBufferSize>\n"
            f"        <receiveBufferSize>{int(udp_buffer_bytes)}</receiveBufferSize>\n"
            if udp_buffer_bytes
            else ""
        )
        descriptors.append(
            "      <transport_descriptor>\n"
            "        <transport_id>edgedrive_udp</transport_id>\n"
            "        <type>UDPv4</type>\n"
            f"{buffers}"
            "      </transport_descriptor>\n"
        )
    transports = "".join(f"          <transport_id>{i}</transport_id>\n" for i in ids)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        "<!-- edgedrive's Fast DDS profile (edgedrive.ros.context): transports only. -->\n"
        '<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
        "  <profiles>\n"
        "    <transport_descriptors>\n"
        f"{''.join(descriptors)}"
        "    </transport_descriptors>\n"
        '    <participant profile_name="edgedrive_participant" is_default_profile="true">\n'
        "      <rtps>\n"
        "        <userTransports>\n"
        f"{transports}"
        "        </userTransports>\n"
        "        <useBuiltinTransports>false</useBuiltinTransports>\n"
        "      </rtps>\n"
        "    </participant>\n"
        "  </profiles>\n"
        "</dds>\n"
    )


def write_profile(xml: str, directory: Path | None = None) -> Path:
    """``xml`` in a file named by its content (so processes started together share one),
    under ``directory`` (default: a per-user folder in the temporary directory)."""
    directory = directory or Path(tempfile.gettempdir()) / f"edgedrive-{os.getuid()}"
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"fastdds-{hashlib.sha256(xml.encode()).hexdigest()[:16]}.xml"
    if not path.is_file() or path.read_text() != xml:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(xml)
        tmp.replace(path)  # atomic: a process starting beside this one never reads half a file
    return path


@dataclass(frozen=True)
class TransportChoice:
    """Which DDS transport settings are in force, and who chose them.

    ``source``: ``edgedrive`` (edgedrive's profile), ``user`` (the user's Fast DDS settings),
    ``off`` (EDGEDRIVE_DDS_PROFILE=off: Fast DDS's defaults) or ``other-rmw``.
    ``profile``: the XML file in force, if any.
    """

    source: str
    profile: str | None
    message: str


def transport_environment(
    env: MutableMapping[str, str] | None = None,
    cwd: Path | None = None,
    directory: Path | None = None,
) -> TransportChoice:
    """Point Fast DDS at edgedrive's profile in ``env`` (default ``os.environ``), unless the
    user configured Fast DDS (:data:`USER_FASTDDS_VARS`, or :data:`CWD_PROFILE` in ``cwd``),
    another RMW is selected, or ``EDGEDRIVE_DDS_PROFILE=off``. Child processes started with
    ``env`` inherit the choice. Nothing the user set is changed.
    """
    env = os.environ if env is None else env
    rmw = env.get("RMW_IMPLEMENTATION", "")
    if rmw and rmw not in FASTDDS_RMWS:
        return TransportChoice(
            "other-rmw",
            None,
            f"RMW_IMPLEMENTATION={rmw}: edgedrive's Fast DDS profile does not apply; "
            "that RMW's own settings are in force (CycloneDDS: CYCLONEDDS_URI)",
        )
    switch = env.get(SWITCH_VAR, "").strip().lower() or "auto"
    if switch not in SWITCH_CHOICES:
        raise UserError(
            f"{SWITCH_VAR}={env[SWITCH_VAR]!r}: expected one of {', '.join(SWITCH_CHOICES)}"
        )
    applied = env.pop(APPLIED_VAR, None)
    if applied and env.get(PROFILE_VAR) == applied:
        # Ours, inherited from the edgedrive process that started this one, not the user's:
        # decided again below, so that this process's own EDGEDRIVE_DDS_PROFILE holds.
        for var in (PROFILE_VAR, PROFILE_VAR_V3):
            if env.get(var) == applied:
                del env[var]
    user = [v for v in USER_FASTDDS_VARS if env.get(v)]
    if user:
        profile = env.get(PROFILE_VAR) or env.get(PROFILE_VAR_V3)
        said = ", ".join(f"{v}={env[v]}" for v in user)
        return TransportChoice(
            "user", profile, f"the user's Fast DDS settings ({said}); edgedrive's profile unused"
        )
    cwd_file = (cwd or Path.cwd()) / CWD_PROFILE
    if env.get("SKIP_DEFAULT_XML_FILE") != "1" and cwd_file.is_file():
        return TransportChoice(
            "user",
            str(cwd_file),
            f"the user's {cwd_file} (Fast DDS loads it from the working "
            "directory); edgedrive's profile unused",
        )
    if switch == "off":
        return TransportChoice(
            "off", None, f"{SWITCH_VAR}=off: Fast DDS's defaults (shared memory of 512 KB, UDPv4)"
        )
    path = str(write_profile(fastdds_profile_xml(shm=switch != "udp"), directory))
    env[PROFILE_VAR] = path
    env[PROFILE_VAR_V3] = path
    env[APPLIED_VAR] = path
    return TransportChoice("edgedrive", path, _edgedrive_message(path, switch, env))


def _edgedrive_message(path: str, switch: str, env: MutableMapping[str, str]) -> str:
    udp = f"UDPv4, {UDP_BUFFER_BYTES >> 20} MB socket buffers"
    if switch == "udp":
        said = f"edgedrive's Fast DDS profile {path} ({SWITCH_VAR}=udp: {udp}, no shared memory"
        if env.get(RANGE_VAR, "LOCALHOST").upper() == "LOCALHOST":
            said += (
                f"; but under {RANGE_VAR}=LOCALHOST Fast DDS adds its default 512 KB shared "
                "memory all the same"
            )
        return said + ")"
    return (
        f"edgedrive's Fast DDS profile {path} (shared memory, {SHM_SEGMENT_BYTES >> 20} MB "
        f"segments, on this host; {udp}, between machines); set {PROFILE_VAR} to use your "
        f"own, or {SWITCH_VAR}=off"
    )


_announced: set[str] = set()


def announce(choice: TransportChoice) -> None:
    """Say on stderr, once per process and choice, which transport settings are in force."""
    announce_line(f"DDS transport: {choice.message}")


def announce_line(text: str) -> None:
    """``edgedrive ros: text`` on stderr, once per process."""
    if text not in _announced:
        _announced.add(text)
        print(f"edgedrive ros: {text}", file=sys.stderr, flush=True)


@functools.cache
def _tidy_shared_memory() -> None:
    """Once per process: remove the Fast DDS segments killed processes left in /dev/shm
    (:mod:`edgedrive.ros.shm`), and say so."""
    from edgedrive.ros.shm import remove_stale_segments

    said = remove_stale_segments().message()
    if said:
        announce_line(said)


@functools.cache
def _frame_buffers_in_heap() -> None:
    """Once per process: frame-sized buffers from glibc's heap (:mod:`edgedrive.ros.malloc`)."""
    from edgedrive.ros.malloc import keep_frame_buffers_in_heap

    announce_line(keep_frame_buffers_in_heap())


@functools.cache
def apply_realtime_scheduling() -> None:
    """Once per process: SCHED_FIFO when ``EDGEDRIVE_RT_PRIORITY`` asks for it, before
    rclpy's threads exist so that they inherit it, and the CPU wake-up latency that
    ``EDGEDRIVE_CPU_LATENCY_US`` asks for (:mod:`edgedrive.ros.realtime`); said on stderr.
    :func:`ros_context` calls it; a process may call it earlier."""
    from edgedrive.ros.realtime import cpu_latency_request, realtime_scheduling

    for said in (realtime_scheduling(), cpu_latency_request()):
        if said:
            announce_line(said)


def import_rclpy() -> Any:
    """``rclpy``, or RosUnavailableError naming what failed and how to install it."""
    try:
        import rclpy
    except ImportError as err:  # also the wheels' missing shared libraries (an ImportError)
        raise RosUnavailableError(f"ROS 2 is not available ({err}); {INSTALL_HINT}") from None
    return rclpy


@contextmanager
def ros_context(
    args: Sequence[str] | None = None,
    domain_id: int | None = None,
    own_signals: bool = False,
) -> Iterator[Any]:
    """An initialized ``rclpy.context.Context`` of its own, shut down on exit.

    ``args``: ROS command-line arguments (``--ros-args -r old:=new -p name:=value
    --params-file f.yaml``). ``domain_id``: the DDS domain (default: ``ROS_DOMAIN_ID`` or 0).
    A context per caller lets tests and tools run several ROS sessions in one process.
    ``own_signals``: the caller handles SIGINT and SIGTERM itself (a node that must publish a
    stop before the context goes down); otherwise rclpy's handlers shut the context down.
    Before the first, the discovery range and the transport profile go into ``os.environ``
    (Fast DDS reads its profile once per process) and the profile in force is printed; glibc
    keeps frame-sized buffers in the heap (:mod:`edgedrive.ros.malloc`) unless
    ``EDGEDRIVE_DDS_PROFILE=off``; ``EDGEDRIVE_RT_PRIORITY`` asks for real-time scheduling
    and ``EDGEDRIVE_CPU_LATENCY_US`` for shallow CPU idle states (:mod:`edgedrive.ros.realtime`).
    """
    discovery_environment()
    announce_line(f"DDS discovery: {describe_discovery()}")
    choice = transport_environment()
    announce(choice)
    if choice.source != "other-rmw":
        _tidy_shared_memory()
    if choice.source != "off":
        _frame_buffers_in_heap()
    apply_realtime_scheduling()
    rclpy = import_rclpy()
    from rclpy.context import Context

    ctx = Context()
    kwargs: dict[str, Any] = {"context": ctx, "args": list(args) if args is not None else None}
    if domain_id is not None:
        kwargs["domain_id"] = domain_id
    if own_signals:
        from rclpy.signals import SignalHandlerOptions

        kwargs["signal_handler_options"] = SignalHandlerOptions.NO
    rclpy.init(**kwargs)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
