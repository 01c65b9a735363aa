"""Camera sources without ROS: files, folders, HTTP MJPEG, fake V4L2 and picamera2 devices, the
pump's reconnects, the V4L2 ioctls of ``camera list``, and ``camera test``.

The fakes behave as the devices do: the V4L2 capture refuses formats it lacks, rounds sizes
to its modes and gives MJPEG as raw JPEG bytes with CONVERT_RGB off, as OpenCV's V4L2 backend
does; the ioctl fake answers as a UVC driver (EINVAL at the end of every enumeration). Times
come from fake clocks or from what a fake device says, never from sleeps.
"""

from __future__ import annotations

import errno
import struct
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import cv2
import numpy as np
import pytest

from camera_support import MjpegServer, jpeg, line_image
from edgedrive.config import ConfigError
from edgedrive.hardware.cameras import (
    Backoff,
    BadFrame,
    CameraPump,
    Frame,
    FrameSource,
    SourceLost,
    SourceOptions,
    jpeg_size,
    open_source,
    source_kind,
)
from edgedrive.hardware.cameras import devices as v4l2dev
from edgedrive.hardware.cameras.capture import V4L2Source, fourcc_code, gstreamer_support
from edgedrive.hardware.cameras.mjpeg import HttpMjpegSource
from edgedrive.hardware.cameras.picamera import Picamera2Source
from edgedrive.hardware.cameras.replay import ImageFolderSource, Pacer, VideoFileSource


class FakeClock:
    """A clock (s) that only moves when slept on."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.slept.append(dt)
        self.t += dt


# --- JPEG header, pacing, parsing ----------------------------------------------------------


@pytest.mark.parametrize("size", [(960, 544), (160, 120), (1, 1), (4096, 17)])
def test_jpeg_size_reads_the_frame_header_without_decoding(size):
    w, h = size
    assert jpeg_size(jpeg(np.zeros((h, w, 3), np.uint8))) == (w, h)


@pytest.mark.parametrize("data", [b"", b"\xff\xd8", b"GIF89a....", b"\xff\xd8\xff\xe0\x00\x10JFIF"])
def test_jpeg_size_refuses_what_is_not_a_whole_jpeg_header(data):
    with pytest.raises(BadFrame) as err:
        jpeg_size(data)
    assert err.value.reason == "bad_jpeg"


def test_pacer_keeps_its_schedule_and_restarts_when_far_behind():
    clock = FakeClock()
    p = Pacer(clock, clock.sleep)
    stamps = [p.wait(0.1) for _ in range(4)]
    assert np.allclose(np.diff(stamps), 0.1) and p.late == 0
    clock.t += 0.15  # a slow reader, less than one interval behind: no wait, no drift
    t = p.wait(0.1)
    assert t == pytest.approx(stamps[-1] + 0.15)
    assert p.wait(0.1) == pytest.approx(stamps[-1] + 0.2)
    clock.t += 1.0  # far behind: a new schedule from now, counted
    t_late = p.wait(0.1)
    assert p.late == 1 and t_late == pytest.approx(clock.t)
    assert p.wait(0.1) == pytest.approx(t_late + 0.1)


def test_source_strings_choose_their_source(tmp_path):
    (tmp_path / "v.avi").write_bytes(b"x")
    assert source_kind("/dev/video0") == "v4l2" and source_kind("v4l2:2") == "v4l2"
    assert source_kind("gst:videotestsrc ! appsink") == "gstreamer"
    assert source_kind("v4l2src ! videoconvert ! appsink") == "gstreamer"
    assert source_kind("picamera2") == source_kind("picamera2:1") == "picamera2"
    assert source_kind("http://10.0.0.2:8080/video") == "http"
    assert source_kind("rtsp://cam/stream") == "rtsp"
    assert source_kind(str(tmp_path)) == "folder"
    assert source_kind(str(tmp_path / "v.avi")) == "file"
    with pytest.raises(ConfigError, match="not a device, stream, folder or file"):
        source_kind(str(tmp_path / "missing.mp4"))
    src = open_source("v4l2:3", SourceOptions(), capture_factory=object)
    assert isinstance(src, V4L2Source) and src.target == "/dev/video3"


# --- recordings ----------------------------------------------------------------------------


def _folder(tmp_path: Path, names: list[str]) -> tuple[Path, list[bytes]]:
    d = tmp_path / "frames"
    d.mkdir()
    datas = []
    for i, name in enumerate(names):
        img = line_image(160, 120, col=20 + 10 * i)
        if name.endswith(".png"):
            cv2.imwrite(str(d / name), img)
            datas.append(b"")
        else:
            datas.append(jpeg(img))
            (d / name).write_bytes(datas[-1])
    return d, datas


def test_a_folder_replays_in_name_order_at_the_given_rate_jpeg_bytes_untouched(tmp_path):
    d, datas = _folder(tmp_path, ["2.jpg", "10.jpg", "1.jpg", "3.png"])
    clock = FakeClock()
    src = ImageFolderSource(d, rate=20.0, clock=clock, sleep=clock.sleep)
    src.open()
    frames = []
    while (f := src.read()) is not None:
        frames.append(f)
    assert [f.seq for f in frames] == [0, 1, 2, 3]
    assert frames[0].jpeg == datas[2] and frames[1].jpeg == datas[0]  # 1, 2, 3.png, 10
    assert frames[2].encoding == "bgr8" and frames[2].pixels.shape == (120, 160, 3)
    assert frames[3].jpeg == datas[1] and frames[3].encoding == "jpeg"
    assert np.allclose(np.diff([f.stamp for f in frames]), 0.05)  # capture time, 20 Hz
    assert src.read() is None  # no loop: the end stays the end


def test_a_folder_of_ns_stamped_names_replays_their_intervals_and_loops(tmp_path):
    t0 = 1_700_000_000_000_000_000
    gaps_ns = [100_000_000, 50_000_000, 200_000_000]
    names = [f"{t0 + sum(gaps_ns[:i])}.jpg" for i in range(4)]
    d, _ = _folder(tmp_path, names)
    clock = FakeClock()
    src = ImageFolderSource(d, loop=True, clock=clock, sleep=clock.sleep)
    src.open()
    assert src.negotiated["rate_from"] == "the file names (ns)"
    frames = [src.read() for _ in range(9)]
    gaps = np.diff([f.stamp for f in frames])
    # 0.1, 0.05, 0.2, then the median gap before the loop, then the same again.
    assert np.allclose(gaps, [0.1, 0.05, 0.2, 0.1, 0.1, 0.05, 0.2, 0.1])
    assert [f.seq for f in frames] == list(range(9))


def test_an_empty_or_missing_folder_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="no images in this folder"):
        ImageFolderSource(tmp_path).open()
    with pytest.raises(ConfigError, match="no such image folder"):
        ImageFolderSource(tmp_path / "nope").open()
    with pytest.raises(ConfigError, match="rate must be"):
        ImageFolderSource(tmp_path, rate=-1)


def _video(path: Path, n: int = 6, fps: float = 20.0) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (160, 120))
    for i in range(n):
        w.write(line_image(160, 120, col=30 + 15 * i))
    w.release()
    return path


def test_a_video_file_replays_at_its_own_rate_once_or_looped(tmp_path):
    path = _video(tmp_path / "run.avi")
    clock = FakeClock()
    src = VideoFileSource(path, clock=clock, sleep=clock.sleep)
    src.open()
    assert src.negotiated["fps"] == 20.0 and src.negotiated["rate_from"] == "the file"
    frames = []
    while (f := src.read()) is not None:
        frames.append(f)
    assert len(frames) == 6 and frames[0].pixels.shape == (120, 160, 3)
    assert np.allclose(np.diff([f.stamp for f in frames]), 0.05)
    src.close()
    looped = VideoFileSource(path, rate=10.0, loop=True, clock=clock, sleep=clock.sleep)
    looped.open()
    frames = [looped.read() for _ in range(14)]
    assert all(f is not None for f in frames) and frames[-1].seq == 13
    assert np.allclose(np.diff([f.stamp for f in frames]), 0.1)
    # The seventh frame is the first again.
    assert np.array_equal(frames[6].pixels, frames[0].pixels)


# --- HTTP MJPEG ----------------------------------------------------------------------------


@pytest.mark.parametrize("with_length", [True, False])
def test_http_mjpeg_frames_are_the_bytes_the_camera_sent(with_length):
    datas = [jpeg(line_image(320, 240, col=40 * (i + 1))) for i in range(3)]
    with MjpegServer(datas, with_length=with_length) as server:
        src = HttpMjpegSource(server.url, timeout_s=5.0)
        src.open()
        frames = [src.read() for _ in range(7)]
        src.close()
    assert [f.jpeg for f in frames] == [datas[i % 3] for i in range(7)]
    assert all((f.width, f.height, f.encoding) == (320, 240, "jpeg") for f in frames)
    assert all(b.stamp > a.stamp for a, b in zip(frames, frames[1:], strict=False))


def test_http_mjpeg_stamps_come_from_the_capture_timestamp_header():
    with MjpegServer([jpeg(line_image(64, 48))], x_timestamp=True, delay_s=0.05) as server:
        src = HttpMjpegSource(server.url, timeout_s=5.0)
        src.open()
        frames = [src.read() for _ in range(3)]
        src.close()
        sent = [round(t, 6) for t, _ in server.sent[:3]]
    # The header's time, 50 ms before the send: never the time the frame was read here.
    assert [f.stamp for f in frames] == pytest.approx(sent, abs=1e-6)


def test_http_mjpeg_end_stall_and_wrong_content_are_source_faults():
    data = [jpeg(line_image(64, 48))]
    with MjpegServer(data, drop_first_after=2) as server:
        src = HttpMjpegSource(server.url, timeout_s=5.0)
        src.open()
        src.read(), src.read()
        with pytest.raises(SourceLost, match="ended"):
            src.read()
    with MjpegServer(data) as server:
        src = HttpMjpegSource(server.url, timeout_s=0.3)
        src.open()
        server.stall.set()  # the camera hangs: what was sent comes, then nothing
        with pytest.raises(SourceLost, match="stalled"):
            while True:
                src.read()
    with (
        MjpegServer(data, content_type="image/jpeg") as server,
        pytest.raises(SourceLost, match="not an MJPEG stream"),
    ):
        HttpMjpegSource(server.url).open()
    with pytest.raises(SourceLost, match="cannot connect"):
        HttpMjpegSource("http://127.0.0.1:9/none", timeout_s=1.0).open()


# --- the pump: unplug, backoff, recovery, wrong sizes -------------------------------------


def _collect(n: int) -> tuple[list[Frame], threading.Event, callable]:
    frames: list[Frame] = []
    done = threading.Event()

    def on_frame(f: Frame) -> None:
        frames.append(f)
        if len(frames) >= n:
            done.set()

    return frames, done, on_frame


def test_a_stream_closed_mid_stream_is_reopened_with_doubling_backoff():
    datas = [jpeg(line_image(160, 120, col=40 + 20 * i)) for i in range(4)]
    logs: list[tuple[str, str]] = []
    with MjpegServer(datas, drop_first_after=5, refuse=2) as server:
        frames, done, on_frame = _collect(12)
        src = HttpMjpegSource(server.url, timeout_s=5.0)
        pump = CameraPump(
            src, on_frame, (160, 120), Backoff(0.01, 1.0), log=lambda *a: logs.append(a)
        )
        assert pump.open_now()
        pump.start()
        finished = done.wait(30)
        pump.stop()
    assert finished, (pump.counters(), logs)
    # Closed after 5 frames, then two refusals (HTTP 503), then the stream again.
    assert pump.delays[:3] == [0.01, 0.02, 0.04]
    assert pump.faults == 3 and pump.reconnects == 1 and server.connections == 4
    assert [f.seq for f in frames[:7]] == [0, 1, 2, 3, 4, 0, 1]  # a new stream: seq restarts
    stamps = [f.stamp for f in frames]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    messages = " ".join(m for _, m in logs)
    assert "ended" in messages and "HTTP 503" in messages and "retrying in 0.02 s" in messages
    assert pump.state == "stopped"


class ScriptedSource(FrameSource):
    """A source whose open() fails ``fail_opens`` times, then gives frames of ``sizes``."""

    kind = "scripted"

    def __init__(self, fail_opens: int, sizes: list[tuple[int, int]]) -> None:
        super().__init__()
        self.fail_opens = fail_opens
        self.sizes = sizes
        self.i = 0

    def open(self) -> None:
        if self.fail_opens:
            self.fail_opens -= 1
            raise SourceLost("not plugged in")

    def read(self) -> Frame | None:
        if self.i >= len(self.sizes):
            return None
        w, h = self.sizes[self.i]
        self.i += 1
        return Frame(
            stamp=float(self.i),
            width=w,
            height=h,
            encoding="bgr8",
            pixels=np.zeros((h, w, 3), np.uint8),
            seq=self.i - 1,
        )


def test_the_pump_waits_longer_each_failure_and_counts_wrong_sizes():
    got: list[Frame] = []
    src = ScriptedSource(4, [(160, 120), (640, 480), (160, 120), (640, 480)])
    pump = CameraPump(src, got.append, (160, 120), Backoff(0.001, 0.004), log=lambda *a: None)
    assert not pump.open_now()
    pump.run()  # on this thread: it ends with the recording
    assert pump.delays == [0.001, 0.002, 0.004, 0.004]  # capped at backoff_max
    assert [f.seq for f in got] == [0, 2]  # the 640x480 frames never go out
    assert pump.dropped["wrong_size"] == 2 and pump.state == "ended"
    ok, message = pump.health()
    assert not ok and "ended after 2 frames" in message and "640x480" in message


def test_health_reports_a_stall_lost_and_ok():
    clock = FakeClock(0.0)
    pump = CameraPump(
        ScriptedSource(0, []), lambda f: None, stall_s=2.0, clock=clock, log=lambda *a: None
    )
    assert pump.open_now()
    pump._deliver(
        Frame(stamp=1.0, width=8, height=8, encoding="bgr8", pixels=np.zeros((8, 8, 3), np.uint8))
    )
    assert pump.health() == (True, "")
    clock.t = 2.5
    ok, message = pump.health()
    assert not ok and message == "camera stalled: no frame for 2.5 s"
    pump._lost("no frame (unplugged)")
    ok, message = pump.health()
    assert not ok and message.startswith("camera lost: no frame (unplugged)")


def test_a_crashing_consumer_is_counted_and_the_camera_goes_on():
    calls = []

    def on_frame(f: Frame) -> None:
        calls.append(f.seq)
        if f.seq == 1:
            raise RuntimeError("publisher broke")

    pump = CameraPump(ScriptedSource(0, [(8, 8)] * 3), on_frame, log=lambda *a: None)
    pump.open_now()
    pump.run()
    assert calls == [0, 1, 2] and pump.frames == 2 and pump.dropped["publish_error"] == 1


# --- V4L2 through a fake capture -----------------------------------------------------------

UVC_MODES = {  # a typical USB webcam: MJPEG at every size, YUYV only at the small ones
    "MJPG": {(640, 480): [30.0, 15.0], (1280, 720): [30.0], (320, 240): [30.0]},
    "YUYV": {(640, 480): [30.0, 15.0], (320, 240): [30.0]},
}


class FakeUvcDevice:
    """The device behind the fake captures: its modes, plugged or not, what it captured."""

    def __init__(self, modes=None, latency_s: float = 0.1) -> None:
        self.modes = modes or UVC_MODES
        self.plugged = True
        self.latency_s = latency_s
        self.opened: list[tuple] = []
        self.captured: list[float] = []  # monotonic capture times
        self.read_returned: list[float] = []  # system-clock times read() returned

    def factory(self, target, api):
        self.opened.append((target, api))
        return FakeV4L2Capture(self)


class FakeV4L2Capture:
    """cv2.VideoCapture as OpenCV's V4L2 backend behaves on a UVC camera."""

    def __init__(self, dev: FakeUvcDevice) -> None:
        self.dev = dev
        self.open = dev.plugged
        self.fourcc = "YUYV" if "YUYV" in dev.modes else next(iter(dev.modes))
        self.size = next(iter(dev.modes[self.fourcc]))
        self.fps = dev.modes[self.fourcc][self.size][0]
        self.convert = True
        self.want_w = self.want_h = 0
        self.pos_ms = 0.0

    def isOpened(self) -> bool:
        return self.open

    def release(self) -> None:
        self.open = False

    def _nearest(self, w: int, h: int) -> tuple[int, int]:
        return min(self.dev.modes[self.fourcc], key=lambda s: abs(s[0] - w) + abs(s[1] - h))

    def set(self, prop: int, value: float) -> bool:
        if prop == cv2.CAP_PROP_FOURCC:
            text = "".join(chr((int(value) >> (8 * i)) & 0xFF) for i in range(4))
            if text not in self.dev.modes:
                return False  # the driver refuses it: the old format stays
            self.fourcc = text
            self.size = self._nearest(*self.size)
        elif prop == cv2.CAP_PROP_FRAME_WIDTH:
            self.want_w = int(value)
        elif prop == cv2.CAP_PROP_FRAME_HEIGHT:
            self.want_h = int(value)
        elif prop == cv2.CAP_PROP_FPS:
            rates = self.dev.modes[self.fourcc][self.size]
            self.fps = min(rates, key=lambda r: abs(r - value))
        elif prop == cv2.CAP_PROP_CONVERT_RGB:
            self.convert = bool(value)
        else:
            return False
        if self.want_w and self.want_h:  # applied once both are set, rounded to a mode
            self.size = self._nearest(self.want_w, self.want_h)
            self.want_w = self.want_h = 0
        return True

    def get(self, prop: int) -> float:
        return {
            cv2.CAP_PROP_FRAME_WIDTH: self.size[0],
            cv2.CAP_PROP_FRAME_HEIGHT: self.size[1],
            cv2.CAP_PROP_FPS: self.fps,
            cv2.CAP_PROP_FOURCC: fourcc_code(self.fourcc),
            cv2.CAP_PROP_POS_MSEC: self.pos_ms,
            cv2.CAP_PROP_CONVERT_RGB: float(self.convert),
        }.get(prop, -1.0)

    def read(self):
        if not (self.open and self.dev.plugged):
            return False, None  # what OpenCV returns once the device is gone
        t_cap = time.monotonic() - self.dev.latency_s
        self.dev.captured.append(t_cap)
        self.pos_ms = t_cap * 1000.0
        w, h = self.size
        img = line_image(w, h)
        if self.fourcc == "MJPG" and not self.convert:
            out = np.frombuffer(jpeg(img), np.uint8).reshape(1, -1)  # the raw buffer
        else:
            out = img
        self.dev.read_returned.append(time.time())
        return True, out


def test_v4l2_mjpeg_passthrough_negotiates_and_stamps_with_the_buffer_time():
    dev = FakeUvcDevice()
    src = V4L2Source(
        "/dev/video0", 640, 480, 30, "mjpeg", passthrough=True, capture_factory=dev.factory
    )
    src.open()
    assert dev.opened == [("/dev/video0", cv2.CAP_V4L2)]
    assert src.negotiated == {
        "device": "/dev/video0",
        "pixel_format": "MJPG",
        "size": "640x480",
        "fps": 30.0,
        "output": "jpeg bytes",
    }
    assert src.warnings == []
    frames = [src.read() for _ in range(3)]
    assert all(f.encoding == "jpeg" and jpeg_size(f.jpeg) == (640, 480) for f in frames)
    for f, t_cap, t_ret in zip(frames, dev.captured, dev.read_returned, strict=True):
        # The buffer's capture time on the system clock: 100 ms before read() returned (the
        # tolerance: a preemption between reading the two clocks, on a loaded machine).
        expected = time.time() - (time.monotonic() - t_cap)
        assert f.stamp == pytest.approx(expected, abs=0.02)
        assert f.stamp < t_ret - 0.05


def test_v4l2_gives_what_the_device_has_and_says_how_it_differs():
    yuyv_only = FakeUvcDevice({"YUYV": {(640, 480): [30.0], (320, 240): [15.0]}})
    src = V4L2Source(
        "/dev/video2", 960, 544, 30, "mjpeg", passthrough=True, capture_factory=yuyv_only.factory
    )
    src.open()
    assert src.negotiated["pixel_format"] == "YUYV" and src.negotiated["output"] == "bgr8"
    assert src.negotiated["size"] == "640x480"
    assert src.warnings == [
        "the device refused MJPG; it gives YUYV",
        "asked 960x544, the device gave 640x480",
    ]
    f = src.read()
    assert f.encoding == "bgr8" and f.pixels.shape == (480, 640, 3)
    auto = V4L2Source("/dev/video0", 1280, 720, 60, "auto", capture_factory=FakeUvcDevice().factory)
    auto.open()  # MJPEG first; 60 fps is not there
    assert auto.negotiated["pixel_format"] == "MJPG" and auto.negotiated["output"] == "bgr8"
    assert auto.warnings == ["asked 60 fps, the device gave 30"]
    with pytest.raises(ConfigError, match="pixel_format"):
        V4L2Source("/dev/video0", pixel_format="h264")


def test_v4l2_unplugged_is_a_fault_and_the_pump_recovers_when_it_is_back():
    dev = FakeUvcDevice()
    logs: list[str] = []
    frames: list[Frame] = []
    unplug_at, back = threading.Event(), threading.Event()

    def on_frame(f: Frame) -> None:
        frames.append(f)
        if len(frames) == 3:
            dev.plugged = False  # pulled out after the third frame
            unplug_at.set()
        if len(frames) == 6:
            back.set()

    def log(level: str, message: str) -> None:
        logs.append(message)
        if message.startswith("/dev/video0: cannot open") and len(logs) > 4:
            dev.plugged = True  # plugged back in after a few failed opens

    src = V4L2Source("/dev/video0", 320, 240, 30, "yuyv", capture_factory=dev.factory)
    pump = CameraPump(src, on_frame, (320, 240), Backoff(0.005, 0.02), log=log)
    assert pump.open_now()
    pump.start()
    recovered = back.wait(30)
    pump.stop()
    assert unplug_at.is_set() and recovered, logs
    assert any("no frame (unplugged, stalled or ended)" in m for m in logs)
    assert any("cannot open it (unplugged" in m for m in logs)
    assert pump.reconnects == 1 and pump.faults >= 2
    assert pump.delays[:2] == [0.005, 0.01]


# --- picamera2 through a fake module -------------------------------------------------------


class FakePicamState:
    def __init__(self, max_size=(1296, 972), latency_s=0.1) -> None:
        self.max_size = max_size
        self.latency_s = latency_s
        self.gone = False
        self.released = 0
        self.captured_ns: list[int] = []
        self.configs: list[dict] = []


class FakePicamera2:
    """picamera2.Picamera2 as a Pi camera behaves: sizes up to the sensor's, RGB888 as B,G,R."""

    def __init__(self, state: FakePicamState, camera_num: int = 0) -> None:
        if camera_num != 0:
            raise IndexError("list index out of range")  # picamera2's error for no such camera
        self.s = state
        self.config: dict = {}

    def create_video_configuration(self, main, controls):
        return {"main": dict(main), "controls": dict(controls)}

    def configure(self, config) -> None:
        w, h = config["main"].get("size", (640, 480))
        mw, mh = self.s.max_size
        config["main"]["size"] = (min(w, mw), min(h, mh))
        self.config = config
        self.s.configs.append(config)

    def camera_configuration(self):
        return self.config

    def start(self) -> None:
        pass

    def capture_request(self):
        if self.s.gone:
            raise RuntimeError("Camera frontend has timed out!")
        ts = time.monotonic_ns() - int(self.s.latency_s * 1e9)
        self.s.captured_ns.append(ts)
        w, h = self.config["main"]["size"]
        state = self.s

        class Request:
            def make_array(self, name):
                assert name == "main"
                return line_image(w, h)

            def get_metadata(self):
                return {"SensorTimestamp": ts, "FrameDuration": 33333}

            def release(self):
                state.released += 1

        return Request()

    def stop(self) -> None:
        pass

    def close(self) -> None:
        pass


def _picam_module(state: FakePicamState):
    return types.SimpleNamespace(Picamera2=lambda camera_num=0: FakePicamera2(state, camera_num))


def test_picamera2_configures_reads_and_stamps_with_the_sensor_time():
    state = FakePicamState()
    src = open_source(
        "picamera2",
        SourceOptions(width=960, height=544, fps=30),
        picamera_module=_picam_module(state),
    )
    assert isinstance(src, Picamera2Source)
    src.open()
    assert state.configs[0]["main"] == {"format": "RGB888", "size": (960, 544)}
    assert state.configs[0]["controls"] == {"FrameRate": 30.0}
    assert src.negotiated["size"] == "960x544" and src.warnings == []
    f = src.read()
    assert f.encoding == "bgr8" and f.pixels.shape == (544, 960, 3) and state.released == 1
    expected = time.time() - (time.monotonic_ns() - state.captured_ns[0]) * 1e-9
    assert f.stamp == pytest.approx(expected, abs=0.02)
    assert f.stamp < time.time() - 0.05  # the sensor's time, 100 ms ago: not the read time
    state.gone = True
    with pytest.raises(SourceLost, match="timed out"):
        src.read()
    big = Picamera2Source(0, 1920, 1080, module=_picam_module(FakePicamState()))
    big.open()
    assert big.warnings == ["asked 1920x1080, libcamera gave 1296x972"]
    with pytest.raises(SourceLost, match="camera 1: cannot open"):
        Picamera2Source(1, module=_picam_module(state)).open()


def test_picamera2_and_gstreamer_say_why_they_cannot_run_here():
    try:
        import picamera2  # noqa: F401
    except Exception:
        with pytest.raises(ConfigError, match="python3-picamera2"):
            open_source("picamera2")
    has_gst, line = gstreamer_support()
    if has_gst:
        pytest.skip(f"this OpenCV has GStreamer: {line}")
    with pytest.raises(ConfigError) as err:
        open_source("gst:videotestsrc ! videoconvert ! appsink")
    text = str(err.value)
    assert "has no GStreamer" in text and "cv2" in text and "GStreamer: NO" in text


# --- camera list: the V4L2 ioctls ----------------------------------------------------------


class FakeUvcDriver:
    """A UVC driver's answers to the four ioctls, for a capture node and its metadata node."""

    def __init__(self, modes=None) -> None:
        self.modes = modes or UVC_MODES
        self.calls: list[int] = []

    def ioctl(self, fd: int, request: int, buf: bytearray) -> int:
        self.calls.append(request)
        if request == v4l2dev.VIDIOC_QUERYCAP:
            caps = 0x04000000 | 0x00800000 | 0x1 | v4l2dev.CAP_DEVICE_CAPS  # streaming, meta
            device_caps = 0x04000001 if fd == 0 else 0x04800000  # video0 capture, video1 meta
            v4l2dev.CAPABILITY.pack_into(
                buf,
                0,
                b"uvcvideo",
                b"HD Webcam C270",
                b"usb-0000:00:14.0-1",
                0x60800,
                caps,
                device_caps,
            )
            return 0
        fmts = list(self.modes)
        if request == v4l2dev.VIDIOC_ENUM_FMT:
            index, kind = struct.unpack_from("=II", buf)
            if kind != 1 or index >= len(fmts):
                raise OSError(errno.EINVAL, "Invalid argument")
            name = fmts[index]
            desc = b"Motion-JPEG" if name == "MJPG" else b"YUYV 4:2:2"
            v4l2dev.FMTDESC.pack_into(
                buf, 0, index, kind, int(name == "MJPG"), desc, fourcc_code(name), 0
            )
            return 0
        by_code = {fourcc_code(f): f for f in fmts}
        if request == v4l2dev.VIDIOC_ENUM_FRAMESIZES:
            index, code = struct.unpack_from("=II", buf)
            sizes = list(self.modes[by_code[code]])
            if index >= len(sizes):
                raise OSError(errno.EINVAL, "Invalid argument")
            w, h = sizes[index]
            v4l2dev.FRMSIZE.pack_into(buf, 0, index, code, 1, w, h, 0, 0, 0, 0)
            return 0
        if request == v4l2dev.VIDIOC_ENUM_FRAMEINTERVALS:
            index, code, w, h = struct.unpack_from("=IIII", buf)
            rates = self.modes[by_code[code]][(w, h)]
            if index >= len(rates):
                raise OSError(errno.EINVAL, "Invalid argument")
            v4l2dev.FRMIVAL.pack_into(
                buf, 0, index, code, w, h, 1, 1, int(rates[index]), 0, 0, 0, 0
            )
            return 0
        raise OSError(errno.ENOTTY, "Inappropriate ioctl for device")


def test_camera_list_reads_formats_sizes_and_rates_through_the_ioctls(tmp_path):
    for name in ("video0", "video1", "video10", "videoX"):
        (tmp_path / name).touch()
    driver = FakeUvcDriver()
    fds = {str(tmp_path / "video0"): 0, str(tmp_path / "video1"): 1}

    def opener(path: str) -> int:
        if path not in fds:
            raise PermissionError(errno.EACCES, "Permission denied")
        return fds[path]

    found = v4l2dev.list_devices(
        tmp_path, ioctl=driver.ioctl, opener=opener, closer=lambda fd: None
    )
    assert [d.path for d in found] == [str(tmp_path / n) for n in ("video0", "video1", "video10")]
    cam, meta, denied = found
    assert cam.capture and cam.card == "HD Webcam C270" and cam.driver == "uvcvideo"
    assert [f.fourcc for f in cam.formats] == ["MJPG", "YUYV"]
    assert cam.formats[0].compressed and not cam.formats[1].compressed
    assert [(s.width, s.height, s.fps) for s in cam.formats[1].sizes] == [
        (640, 480, [30.0, 15.0]),
        (320, 240, [30.0]),
    ]
    assert not meta.capture and meta.formats == []
    assert denied.error == "cannot open: Permission denied"
    lines = v4l2dev.describe(found)
    assert "  MJPG (Motion-JPEG, compressed)" in lines and "    640x480 @ 30, 15 fps" in lines
    assert any("not a capture device" in ln for ln in lines)


def test_camera_list_says_clearly_when_there_is_no_device(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "edgedrive.cli", "camera", "list", "--dev", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("no V4L2 devices found")
    assert "GStreamer" in out.stdout


def test_a_real_v4l2_device_gives_frames():
    paths = v4l2dev.device_paths()
    capture = [d for d in v4l2dev.list_devices() if d.capture and not d.error]
    if not capture:
        pytest.skip(f"no V4L2 capture device on this machine (/dev/video*: {paths or 'none'})")
    src = V4L2Source(capture[0].path)
    src.open()
    try:
        f = src.read()
    finally:
        src.close()
    assert f.width > 0 and f.height > 0


def test_camera_test_measures_a_folder_and_saves_the_jpeg_it_sent(tmp_path):
    d, datas = _folder(tmp_path, [f"{i}.jpg" for i in range(5)])
    save = tmp_path / "out" / "frame.jpg"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "edgedrive.cli",
            "camera",
            "test",
            str(d),
            "--rate",
            "50",
            "--frames",
            "5",
            "--save",
            str(save),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert save.read_bytes() == datas[4]  # the last frame, byte for byte
    fields = dict(line.split(None, 1) for line in out.stdout.splitlines()[1:])
    assert fields["frames"] == "5" and fields["stamps_increasing"] == "True"
    assert float(fields["fps_stamps"]) > 0  # the rate itself: benchmarks/bench_camera.py
    bad = subprocess.run(
        [sys.executable, "-m", "edgedrive.cli", "camera", "test", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 1 and "not a device, stream, folder or file" in bad.stderr


# --- frames to messages --------------------------------------------------------------------


def test_messages_carry_the_capture_stamp_and_the_cameras_own_jpeg():
    pytest.importorskip("rclpy")
    from edgedrive import messages as m
    from edgedrive.camera import load_camera
    from edgedrive.ros.msgs import rclpy_classes
    from edgedrive.ros.nodes.camera import camera_info_message, image_message

    classes = rclpy_classes()
    data = jpeg(line_image(960, 544))
    f = Frame(stamp=1234.5678, width=960, height=544, encoding="jpeg", jpeg=data)
    msg = image_message(f, "compressed", "cam", 90, classes)
    assert bytes(msg.data) == data and msg.format == "bgr8; jpeg compressed bgr8"
    assert m.stamp_of(msg.header) == pytest.approx(1234.5678, abs=1e-9)
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image as ImageMsg

    # Raw frames go out serialized; any subscriber reads the frame itself back.
    raw = deserialize_message(image_message(f, "raw", "cam", 90, classes), ImageMsg)
    assert (raw.width, raw.height, raw.encoding, raw.step) == (960, 544, "bgr8", 2880)
    assert m.stamp_of(raw.header) == pytest.approx(1234.5678, abs=1e-9)
    assert raw.header.frame_id == "cam" and bytes(raw.data) == f.bgr().tobytes()
    info = camera_info_message(load_camera("originbot_x3"), raw.header)
    assert (info.width, info.height) == (960, 544) and info.k[0] == 600.0
    assert info.header.stamp == raw.header.stamp


def test_a_failing_logger_never_ends_the_camera(capsys):
    def log(level: str, message: str) -> None:
        raise ValueError("Logger severity cannot be changed between calls.")  # rclpy's

    got: list[Frame] = []
    pump = CameraPump(ScriptedSource(2, [(8, 8)] * 2), got.append, backoff=Backoff(0.001), log=log)
    pump.open_now()
    pump.run()
    assert len(got) == 2 and pump.faults == 2
    assert "the logger failed" in capsys.readouterr().out
