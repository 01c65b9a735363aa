"""The camera node over DDS: file, folder and HTTP MJPEG sources into the line follower, and an
unplugged stream reported in /diagnostics, retried with backoff and recovered.

Each test waits for states (frames seen, a diagnostics message, a command), with deadlines far
beyond what they need; rates are benchmarks/bench_camera.py's.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import pytest

from camera_support import MjpegServer, jpeg, line_image
from edgedrive import messages as m
from ros_support import Harness, start_node, stop_node, with_harness

pytestmark = pytest.mark.ros

DEADLINE_S = 90.0


class Seen:
    """What this process heard from the camera node: frames (stamp, publish time, bytes),
    camera_info stamps, diagnostics of the camera node."""

    def __init__(self, h: Harness, compressed: bool) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import CameraInfo, CompressedImage
        from sensor_msgs.msg import Image as ImageMsg

        from edgedrive.ros.qos import command_qos, image_qos

        self.frames: list[tuple[float, float, bytes | None]] = []
        self.infos: list[float] = []
        self.diags: list = []  # (level, message, {key: value})
        self.follower: list[str] = []  # the line follower's status messages
        qos = image_qos("reliable")
        if compressed:
            h.node.create_subscription(CompressedImage, "image_raw/compressed", self._on_frame, qos)
        else:
            h.node.create_subscription(ImageMsg, "image_raw", self._on_frame, qos)
        h.node.create_subscription(
            CameraInfo, "camera_info", lambda msg: self.infos.append(m.stamp_of(msg.header)), qos
        )
        h.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, command_qos())
        self.compressed = compressed

    def _on_frame(self, msg, info) -> None:
        data = bytes(msg.data) if self.compressed else None
        self.frames.append((m.stamp_of(msg.header), info["source_timestamp"] * 1e-9, data))

    def _on_diag(self, arr) -> None:
        for st in arr.status:
            if st.name.endswith("/camera"):
                level = st.level if isinstance(st.level, int) else ord(st.level)  # a byte field
                self.diags.append((level, st.message, {kv.key: kv.value for kv in st.values}))
            elif st.name.endswith("/line_follower"):
                self.follower.append(st.message)


def _stale_stops(message: str) -> int:
    """The count in a line follower status's "N stale-input stops since start", else 0."""
    found = re.search(r"(\d+) stale-input stops since start", message)
    return int(found.group(1)) if found else 0


def spin_until(h: Harness, done: Callable[[], bool], what: str, seconds: float = DEADLINE_S):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if done():
            return
        h.ex.spin_once(timeout_sec=0.02)
    raise AssertionError(f"timed out after {seconds:g} s waiting for {what}")


def _check_frames(seen: Seen) -> None:
    stamps = [s for s, _, _ in seen.frames]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False)), stamps[:10]
    # Stamped when captured, before the message was sent, not when it was published.
    assert all(stamp <= sent for stamp, sent, _ in seen.frames)
    # camera_info carries its frame's header (a reliable depth-1 reader may miss some of either).
    assert len(set(stamps) & set(seen.infos)) >= len(stamps) // 2, (stamps[:5], seen.infos[:5])


def _run(params: list[str], compressed: bool, check: Callable[[Seen], None] | None = None):
    camera = start_node("camera", *params, "image_qos:=reliable")
    follower = start_node("line_follower", "controller:=pursuit", "image_qos:=reliable")

    def run(h: Harness) -> None:
        seen = Seen(h, compressed)
        spin_until(h, lambda: len(seen.frames) >= 20, "20 frames from the camera node")
        spin_until(h, lambda: any(c.linear_x > 0 for _, c in h.log), "the follower driving")
        _check_frames(seen)
        spin_until(
            h, lambda: any(d[0] == 0 for d in seen.diags), f"an OK status ({seen.diags[-1:]})", 20
        )
        if check is not None:
            check(seen)

    try:
        with_harness(run)
    finally:
        cam_code, cam_out = stop_node(camera)
        fol_code, fol_out = stop_node(follower)
    assert cam_code == 0 and fol_code == 0, f"{cam_out}\n{fol_out}"
    return cam_out


def test_a_folder_of_jpegs_drives_the_line_follower(tmp_path: Path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(12):
        (folder / f"{i:04d}.jpg").write_bytes(jpeg(line_image(col=476 + i)))
    out = _run([f"source:={folder}", "rate:=15.0", "loop:=true"], compressed=False)
    assert "opened image folder: frames 12, fps 15.0, rate_from given" in out


def test_a_video_file_drives_the_line_follower(tmp_path: Path):
    path = tmp_path / "run.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (960, 544))
    for i in range(10):
        w.write(line_image(col=476 + i))
    w.release()
    out = _run([f"source:={path}", "loop:=true"], compressed=False)
    assert "rate_from the file" in out


def test_http_mjpeg_frames_pass_through_to_the_line_follower_byte_for_byte():
    datas = [jpeg(line_image(col=470 + 5 * i)) for i in range(4)]

    def same_bytes(seen: Seen) -> None:
        assert all(data in datas for _, _, data in seen.frames)

    with MjpegServer(datas, interval=1 / 15) as server:
        _run([f"source:={server.url}", "output:=compressed"], compressed=True, check=same_bytes)


def test_an_unplugged_stream_is_reported_retried_with_backoff_and_recovers():
    datas = [jpeg(line_image(col=480))]
    # 60 frames (4 s) before the drop: under load the follower's first frames come late.
    with MjpegServer(datas, interval=1 / 15, drop_first_after=60, refuse=2) as server:
        camera = start_node(
            "camera",
            f"source:={server.url}",
            "output:=compressed",
            "image_qos:=reliable",
            "backoff_initial:=0.3",
            "backoff_max:=2.0",
        )
        follower = start_node("line_follower", "controller:=pursuit", "image_qos:=reliable")

        def run(h: Harness) -> None:
            seen = Seen(h, compressed=True)
            spin_until(h, lambda: any(c.linear_x > 0 for _, c in h.log), "the follower driving")
            spin_until(
                h,
                lambda: any(d[1].startswith("camera lost") for d in seen.diags),
                "/diagnostics saying the camera is lost",
            )
            lost = next(d for d in seen.diags if d[1].startswith("camera lost"))
            assert lost[0] == 1, lost  # WARN
            n_lost = len(seen.frames)
            spin_until(h, lambda: len(seen.frames) >= n_lost + 10, "frames after the reconnect")
            spin_until(
                h,
                lambda: any(d[0] == 0 and d[2].get("reconnects") == "1" for d in seen.diags),
                "an OK status after one reconnect",
            )
            # The follower's watchdog stopped the robot while no frame came, as its own status
            # counts. (Zeros in the command log do not tell: under CI load the follower's
            # first frames, before the drop, came while its speed still ramped from 0.)
            spin_until(
                h,
                lambda: any(_stale_stops(msg) > 0 for msg in seen.follower),
                f"the follower's stale-input stops ({seen.follower[-1:]})",
                20,
            )
            assert any(c.linear_x == 0.0 for _, c in h.log), h.log[-5:]
            assert camera.poll() is None  # the camera node never exited
            _check_frames(seen)

        try:
            with_harness(run)
        finally:
            cam_code, cam_out = stop_node(camera)
            stop_node(follower)
    assert cam_code == 0, cam_out
    assert server.connections >= 4  # the stream, two 503s, the stream again
    assert "the stream ended" in cam_out and "HTTP 503" in cam_out, cam_out
    assert "retrying in 0.3 s" in cam_out and "retrying in 0.6 s" in cam_out, cam_out


@pytest.mark.parametrize(
    "params, expected",
    [
        (["source:=/no/such/folder"], "not a device, stream, folder or file"),
        (["source:=gst:videotestsrc ! appsink"], "has no GStreamer"),
        (["source:=/dev/video0", "backoff_initial:=1e9"], "backoff_initial"),
        (["source:=/dev/video0", "output:=h264"], "output: expected one of raw, compressed"),
    ],
)
def test_a_camera_that_cannot_work_refuses_to_start_with_one_clear_error(params, expected):
    from edgedrive.hardware.cameras.capture import gstreamer_support

    if "gst:" in params[0] and gstreamer_support()[0]:
        pytest.skip("this OpenCV has GStreamer")
    code, out = stop_node(start_node("camera", *params), sig=None)
    assert code != 0 and expected in out, out
    assert "Traceback" not in out, out
