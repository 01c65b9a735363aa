"""EDGEDRIVE_RT_PRIORITY: a node process under SCHED_FIFO when asked, its DDS threads too; a
refusal is said and the node runs on; the systemd unit carries the limit."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from edgedrive.errors import UserError
from edgedrive.ros.realtime import (
    LATENCY_VAR,
    RT_VAR,
    cpu_latency_request,
    realtime_scheduling,
    requested_latency,
    requested_priority,
)


def test_the_priority_is_an_integer_1_to_99_or_nothing():
    assert requested_priority({}) is None
    assert requested_priority({RT_VAR: " "}) is None
    assert requested_priority({RT_VAR: "10"}) == 10
    for bad in ("0", "100", "high", "5.5"):
        with pytest.raises(UserError, match=f"{RT_VAR}='{bad}': expected a SCHED_FIFO priority"):
            requested_priority({RT_VAR: bad})


def test_the_cpu_latency_is_0_to_10000_us_or_nothing():
    assert requested_latency({}) is None and requested_latency({LATENCY_VAR: ""}) is None
    assert requested_latency({LATENCY_VAR: "0"}) == 0
    assert requested_latency({LATENCY_VAR: "50"}) == 50
    for bad in ("-1", "10001", "low", "2.5"):
        with pytest.raises(UserError, match=f"{LATENCY_VAR}='{bad}': expected a wake-up"):
            requested_latency({LATENCY_VAR: bad})


def test_the_cpu_latency_request_is_written_and_held_and_a_refusal_is_said(tmp_path):
    import struct

    device = tmp_path / "cpu_dma_latency"  # the kernel's device reads what is written
    device.write_bytes(b"")
    assert cpu_latency_request({}, str(device)) is None and device.read_bytes() == b""
    said = cpu_latency_request({LATENCY_VAR: "7"}, str(device))
    assert said.startswith("CPU idle states: none slower than 7 us")
    assert struct.unpack("i", device.read_bytes()) == (7,)
    from edgedrive.ros import realtime

    held = realtime._held[-1]
    os.fstat(held)  # still open: closing it would end the request
    os.close(realtime._held.pop())
    said = cpu_latency_request({LATENCY_VAR: "0"}, str(tmp_path / "none" / "device"))
    assert "not applied" in said and "cannot be opened" in said and "udev rule" in said


def test_unset_changes_nothing():
    def never(*_):
        raise AssertionError("sched_setscheduler called")

    assert realtime_scheduling({}, never) is None


@pytest.mark.skipif(not hasattr(os, "SCHED_FIFO"), reason="no SCHED_FIFO on this OS")
def test_fifo_is_asked_for_the_calling_thread_and_a_refusal_is_said():
    calls = []
    said = realtime_scheduling({RT_VAR: "12"}, lambda *a: calls.append(a))
    ((pid, policy, param),) = calls
    assert (pid, policy, param.sched_priority) == (0, os.SCHED_FIFO, 12)
    assert said.startswith("scheduling: SCHED_FIFO priority 12")

    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    said = realtime_scheduling({RT_VAR: "12"}, refuse)
    assert "refused" in said and "LimitRTPRIO" in said and "normal priority" in said


CHILD = """
import os
from edgedrive.ros.context import ros_context
with ros_context() as ctx:
    import rclpy
    node = rclpy.create_node("rt_probe", context=ctx)
    tids = [int(t) for t in os.listdir("/proc/self/task")]
    fifo = sum(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)
    print("threads", len(tids), "fifo", fifo, flush=True)
    node.destroy_node()
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduling")
def test_a_node_process_and_its_dds_threads_run_fifo():
    pytest.importorskip("rclpy", reason="ROS 2 is not installed (the ros extra)")
    env = {**os.environ, RT_VAR: "3"}
    res = subprocess.run(
        [sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr[-2000:]
    threads, fifo = (int(w) for w in res.stdout.split()[1::2])
    try:  # what this user may do decides which outcome is right
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(3))
        allowed = True
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        allowed = False
    if allowed:
        assert "edgedrive ros: scheduling: SCHED_FIFO priority 3" in res.stderr
        assert threads > 3 and fifo == threads  # rclpy's and Fast DDS's threads inherit it
    else:
        assert "refused by the kernel" in res.stderr and fifo == 0
