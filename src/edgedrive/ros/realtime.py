"""Real-time scheduling for a node process, when the user asks for it.

With ``EDGEDRIVE_RT_PRIORITY=N`` (1-99) in its environment, :func:`realtime_scheduling` puts
the calling thread under ``SCHED_FIFO`` at priority N before rclpy starts, so Fast DDS's
threads and the executor, created after it, inherit it: a frame that arrives wakes the node
at once instead of waiting for the scheduler to preempt a busy process (docs/ros.md, "Real-time
priority": beside one CPU hog, frame-to-``cmd_vel`` p95 6.81 -> 4.33 ms). Off by default: a
callback stuck in a loop at ``SCHED_FIFO`` keeps ordinary processes waiting, bounded only by
the kernel's real-time throttling (by default 5 % of each second is left to them).

Setting it needs ``CAP_SYS_NICE`` or an rtprio limit: ``LimitRTPRIO=N`` in a system unit
(``edgedrive up --install-service --system`` writes it when the variable is set), or
``@realtime - rtprio 98`` in ``/etc/security/limits.conf`` for a login shell and user units.
Refused, the process says why and runs at normal priority; it never stops for it.

With ``EDGEDRIVE_CPU_LATENCY_US=N`` (0-10000), :func:`cpu_latency_request` holds a PM QoS
request on ``/dev/cpu_dma_latency`` for the process's life: no CPU of the machine enters an
idle state that takes longer than N us to leave. An idle CPU then wakes for a frame at once,
with its caches warm (docs/ros.md, "Idle states": composed frame-to-``cmd_vel`` p95 3.33 ->
2.53 ms at 0 us). The cost is power: CPUs that would sleep keep polling, so it is off by
default, and a battery robot turns it on for the drive. The request is system-wide while any
process holds it, and the device is root's: without write access the process says so (a udev
rule giving a group write access allows it) and runs on.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Mapping
from typing import Any

from edgedrive.errors import UserError

RT_VAR = "EDGEDRIVE_RT_PRIORITY"
#: SCHED_FIFO's priorities on Linux.
PRIORITY_RANGE = (1, 99)
HOW = (
    "give the process CAP_SYS_NICE or an rtprio limit: LimitRTPRIO= in its system unit, or "
    "'@realtime - rtprio 98' in /etc/security/limits.conf"
)


def _int_var(env: Mapping[str, str], var: str, bounds: tuple[int, int], what: str) -> int | None:
    """Integer variable ``var`` of ``env`` within ``bounds``, None when unset or empty; a
    UserError naming it, and ``what`` was expected, for anything else."""
    text = env.get(var, "").strip()
    if not text:
        return None
    lo, hi = bounds
    try:
        value = int(text)
    except ValueError:
        value = lo - 1
    if not lo <= value <= hi:
        raise UserError(f"{var}={text!r}: expected {what}, an integer {lo}..{hi}")
    return value


def requested_priority(env: Mapping[str, str]) -> int | None:
    """The SCHED_FIFO priority ``EDGEDRIVE_RT_PRIORITY`` asks for, None when unset or empty;
    a UserError naming the variable for anything but an integer in 1..99."""
    return _int_var(env, RT_VAR, PRIORITY_RANGE, "a SCHED_FIFO priority")


def realtime_scheduling(
    env: Mapping[str, str] | None = None,
    set_scheduler: Callable[[int, int, Any], None] | None = None,
) -> str | None:
    """Apply ``EDGEDRIVE_RT_PRIORITY`` to the calling thread; the line to print, or None when
    it is not set. ``set_scheduler`` defaults to ``os.sched_setscheduler`` (tests pass one)."""
    env = os.environ if env is None else env
    prio = requested_priority(env)
    if prio is None:
        return None
    policy = getattr(os, "SCHED_FIFO", None)
    set_scheduler = set_scheduler or getattr(os, "sched_setscheduler", None)
    if policy is None or set_scheduler is None:
        return f"scheduling: {RT_VAR}={prio} ignored, this OS has no SCHED_FIFO; normal priority"
    try:
        set_scheduler(0, policy, os.sched_param(prio))
    except PermissionError:
        return f"scheduling: {RT_VAR}={prio} refused by the kernel ({HOW}); normal priority"
    return f"scheduling: SCHED_FIFO priority {prio} ({RT_VAR}; docs/ros.md, 'Real-time priority')"


LATENCY_VAR = "EDGEDRIVE_CPU_LATENCY_US"
LATENCY_DEVICE = "/dev/cpu_dma_latency"
#: Accepted values, us: 0 (never leave the polling state) up to 10 ms.
LATENCY_RANGE = (0, 10_000)
_held: list[int] = []  # the open request: closing the file ends it


def requested_latency(env: Mapping[str, str]) -> int | None:
    """The CPU wake-up latency (us) ``EDGEDRIVE_CPU_LATENCY_US`` asks for, None when unset or
    empty; a UserError naming the variable for anything but an integer in 0..10000."""
    return _int_var(env, LATENCY_VAR, LATENCY_RANGE, "a wake-up latency in us")


def cpu_latency_request(
    env: Mapping[str, str] | None = None, device: str = LATENCY_DEVICE
) -> str | None:
    """Hold ``EDGEDRIVE_CPU_LATENCY_US``'s PM QoS request until the process ends; the line
    to print, or None when it is not set. ``device``: tests give a file of their own."""
    env = os.environ if env is None else env
    us = requested_latency(env)
    if us is None:
        return None
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as err:
        return (
            f"CPU idle states: {LATENCY_VAR}={us} not applied, {device} cannot be opened "
            f"({err.strerror}; it is root's unless a udev rule gives a group write access); "
            "idle states as the kernel chooses"
        )
    os.write(fd, struct.pack("i", us))  # the kernel reads a native 32-bit integer
    _held.append(fd)
    return (
        f"CPU idle states: none slower than {us} us to leave while this process runs "
        f"({LATENCY_VAR}; docs/ros.md, 'Idle states')"
    )
