"""Camera test pictures and an HTTP MJPEG server on 127.0.0.1, shared by the camera tests
(tests/hardware/test_hardware_camera.py, tests/ros/test_ros_camera.py) and
benchmarks/bench_camera.py."""

from __future__ import annotations

import http.server
import threading
import time

import cv2
import numpy as np


def line_image(w: int = 960, h: int = 544, col: int | None = None, level: int = 200) -> np.ndarray:
    """A light floor with a dark vertical line (the line follower's test picture)."""
    img = np.full((h, w, 3), level, np.uint8)
    c = w // 2 if col is None else col
    img[:, max(0, c - w // 48) : c + w // 48] = 30
    return img


def jpeg(img: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


class MjpegServer:
    """An HTTP MJPEG server on 127.0.0.1 (multipart/x-mixed-replace), for tests.

    ``frames``: JPEG bytes sent in turn every ``interval`` s; ``with_length``: Content-Length
    on each part; ``x_timestamp``: an X-Timestamp ``delay_s`` before the send time;
    ``drop_first_after``: the first connection is closed after that many frames (an unplug);
    ``refuse``: that many later connections are answered 503; ``stall``: while set, nothing
    more is sent on open connections.
    """

    def __init__(
        self,
        frames: list[bytes],
        interval: float = 0.02,
        with_length: bool = True,
        x_timestamp: bool = False,
        delay_s: float = 0.05,
        drop_first_after: int = 0,
        refuse: int = 0,
        content_type: str = "multipart/x-mixed-replace; boundary=frame",
    ) -> None:
        self.frames = frames
        self.interval = interval
        self.with_length = with_length
        self.x_timestamp = x_timestamp
        self.delay_s = delay_s
        self.drop_first_after = drop_first_after
        self.refuse = refuse
        self.content_type = content_type
        self.stall = threading.Event()
        self.closing = threading.Event()
        self.connections = 0
        self.sent: list[tuple[float, bytes]] = []  # (X-Timestamp or send time, frame)
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # quiet
                pass

            def do_GET(self) -> None:
                outer.connections += 1
                n_conn = outer.connections
                if n_conn > 1 and outer.refuse > 0:
                    outer.refuse -= 1
                    self.send_error(503, "camera busy")
                    return
                self.send_response(200)
                self.send_header("Content-Type", outer.content_type)
                self.end_headers()
                sent = 0
                try:
                    while not outer.closing.is_set():
                        if n_conn == 1 and 0 < outer.drop_first_after <= sent:
                            return  # the camera goes away mid-stream
                        if outer.stall.is_set():
                            outer.closing.wait(0.01)
                            continue
                        data = outer.frames[sent % len(outer.frames)]
                        t = time.time() - outer.delay_s
                        head = b"--frame\r\nContent-Type: image/jpeg\r\n"
                        if outer.with_length:
                            head += f"Content-Length: {len(data)}\r\n".encode()
                        if outer.x_timestamp:
                            head += f"X-Timestamp: {t:.6f}\r\n".encode()
                        # Noted before the write: a client may read the frame, and the test
                        # look at `sent`, before this thread runs again.
                        outer.sent.append((t, data))
                        self.wfile.write(head + b"\r\n" + data + b"\r\n")
                        self.wfile.flush()
                        sent += 1
                        outer.closing.wait(outer.interval)
                except (BrokenPipeError, ConnectionResetError):
                    return

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/stream"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self) -> MjpegServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.closing.set()
        self.httpd.shutdown()
        self.httpd.server_close()
