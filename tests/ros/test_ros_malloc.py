"""Frame-sized buffers come from glibc's heap in edgedrive's ROS processes, unless the user
chose otherwise."""

from __future__ import annotations

import re

import pytest

from edgedrive.ros import malloc


def test_the_user_s_malloc_settings_win_and_nothing_is_changed(monkeypatch):
    def refuse(*_):
        raise AssertionError("mallopt called despite the user's settings")

    monkeypatch.setattr(malloc.ctypes, "CDLL", refuse)
    env = {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2:glibc.malloc.mmap_threshold=131072"}
    said = malloc.keep_frame_buffers_in_heap(env)
    assert (
        said
        == "memory: the user's malloc settings (GLIBC_TUNABLES=glibc.malloc.mmap_threshold=131072)"
    )
    said = malloc.keep_frame_buffers_in_heap({"MALLOC_TRIM_THRESHOLD_": "0"})
    assert "MALLOC_TRIM_THRESHOLD_=0" in said


def test_tunables_of_other_parts_of_glibc_are_not_a_malloc_choice():
    assert malloc.user_malloc_settings({"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2"}) == []
    assert malloc.user_malloc_settings({}) == []


def test_another_c_library_or_a_refused_mallopt_is_said(monkeypatch):
    monkeypatch.setattr(malloc, "glibc_version", lambda: None)
    assert "not glibc" in malloc.keep_frame_buffers_in_heap({})
    monkeypatch.setattr(malloc, "glibc_version", lambda: "glibc 2.36")

    class Refusing:
        def mallopt(self, *_):
            return 0

    monkeypatch.setattr(malloc.ctypes, "CDLL", lambda _: Refusing())
    assert "glibc 2.36 refused mallopt" in malloc.keep_frame_buffers_in_heap({})


def test_glibc_takes_the_settings(monkeypatch):
    if malloc.glibc_version() is None:
        pytest.skip("not glibc")
    calls = []
    real = malloc.ctypes.CDLL(None)

    class Recording:
        def mallopt(self, param, value):
            calls.append((param, value))
            return real.mallopt(param, value)

    monkeypatch.setattr(malloc.ctypes, "CDLL", lambda _: Recording())
    assert "come from the heap" in malloc.keep_frame_buffers_in_heap({})
    assert calls == [
        (malloc.M_MMAP_THRESHOLD, malloc.MMAP_THRESHOLD_BYTES),
        (malloc.M_TRIM_THRESHOLD, malloc.TRIM_THRESHOLD_BYTES),
    ]


FRAMES = 90
# Counts the page faults of this process while it takes frames: each fresh 1.5 MB buffer is
# 383 pages faulted in.
READER = f"""
import resource, time
from edgedrive.ros.context import ros_context
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
got, marks = [], []
def on_frame(msg):
    got.append(len(msg.data))
    if len(got) in (10, {FRAMES // 2}):
        marks.append((len(got), resource.getrusage(resource.RUSAGE_SELF).ru_minflt))
with ros_context() as ctx:
    node = rclpy.create_node("malloc_reader", context=ctx)
    node.create_subscription(Image, "image_raw", on_frame, qos_profile_sensor_data)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    end = time.monotonic() + 90
    while len(marks) < 2 and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
(n0, f0), (n1, f1) = marks
print("faults per frame", round((f1 - f0) / (n1 - n0)), flush=True)
"""


def _faults_per_frame(**env: str) -> int:
    from ros_support import raw_camera_script, start_python

    reader = start_python(READER, **env)
    camera = start_python(raw_camera_script(FRAMES, "malloc_camera"), **env)
    try:
        out, err = reader.communicate(timeout=180)
        assert reader.returncode == 0, err
    finally:
        reader.kill()
        camera.kill()
        camera.communicate()
    said = re.search(r"faults per frame (\d+)", out)
    assert said, out + err
    return int(said.group(1))


@pytest.mark.ros
def test_a_reader_of_raw_frames_reuses_its_buffers_and_the_user_can_say_otherwise():
    """With edgedrive's settings a raw 960x544 frame costs its reader a few page faults; with
    glibc's default threshold, set by the user, every frame's buffers are fresh pages."""
    if malloc.glibc_version() is None:
        pytest.skip("not glibc")
    pages = 544 * 960 * 3 // 4096
    ours = _faults_per_frame()
    theirs = _faults_per_frame(GLIBC_TUNABLES="glibc.malloc.mmap_threshold=131072")
    assert ours < pages // 4, (ours, theirs)
    assert theirs > pages, (ours, theirs)
