"""Camera sources: frame rates, pacing accuracy and the cost that MJPEG passthrough saves.

One command, no hardware (V4L2 and picamera2 need a device: run ``edgedrive camera test`` on
the robot for those)::

    nice .venv/bin/python benchmarks/bench_camera.py --frames 300

Measured, 960x544 frames (the line camera's), each over ``--repeats`` runs, medians:

* ``http mjpeg``: frames/s through :class:`HttpMjpegSource` from an unthrottled MJPEG server on
  127.0.0.1 (JPEG bytes passed through, ``10 * --frames`` of them), and the pump's overhead
  from a frame's last byte (its stamp, without an X-Timestamp) to ``on_frame``;
* ``folder``: frames/s of an unpaced image-folder replay, JPEG passthrough and decoded to bgr8;
* ``paced``: a folder replayed at ``--rate`` Hz: the median interval between stamps and the
  p95 of its error against 1/rate, on the real clock;
* baseline, in the same run on the same frames: ``cv2.imdecode`` (what a node would spend per
  frame without passthrough) and ``cv2.imencode`` at quality 90 (a re-encode).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from edgedrive.hardware.cameras import CameraPump  # noqa: E402
from edgedrive.hardware.cameras.mjpeg import HttpMjpegSource  # noqa: E402
from edgedrive.hardware.cameras.replay import ImageFolderSource  # noqa: E402


def frames(n: int) -> list[bytes]:
    """JPEGs of the line picture with sensor-like noise (std 6 grey levels), so that they are
    the size of a real camera's (a flat synthetic picture compresses to a tenth of that)."""
    from camera_support import jpeg, line_image

    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        img = line_image(col=300 + (i * 7) % 360).astype(np.int16)
        img += rng.normal(0, 6, img.shape).astype(np.int16)
        out.append(jpeg(np.clip(img, 0, 255).astype(np.uint8)))
    return out


def http_rate(datas: list[bytes], n: int) -> tuple[float, float]:
    """(frames/s, median capture-to-hand-over latency us) through the pump."""
    from camera_support import MjpegServer

    lat: list[float] = []
    done = threading.Event()

    def on_frame(f) -> None:
        lat.append(time.time() - f.stamp)
        if len(lat) >= n:
            done.set()

    with MjpegServer(datas, interval=0.0) as server:
        pump = CameraPump(HttpMjpegSource(server.url, timeout_s=5.0), on_frame, log=lambda *a: None)
        pump.open_now()
        t0 = time.perf_counter()
        pump.start()
        done.wait(120)
        wall = time.perf_counter() - t0
        pump.stop()
    return len(lat) / wall, 1e6 * statistics.median(lat)


def folder_rate(folder: Path, n: int, decode: bool) -> float:
    src = ImageFolderSource(folder, rate=1e6, loop=True)
    src.open()
    t0 = time.perf_counter()
    for _ in range(n):
        f = src.read()
        if decode:
            f.bgr()
    return n / (time.perf_counter() - t0)


def paced(folder: Path, rate: float, n: int) -> tuple[float, float]:
    """(median interval ms, p95 |interval - 1/rate| ms) of a replay at ``rate`` Hz."""
    src = ImageFolderSource(folder, rate=rate, loop=True)
    src.open()
    stamps = [src.read().stamp for _ in range(n)]
    gaps = np.diff(stamps)
    return 1000 * float(np.median(gaps)), 1000 * float(np.percentile(abs(gaps - 1 / rate), 95))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rate", type=float, default=30.0, help="Hz of the paced replay")
    a = ap.parse_args()
    datas = frames(16)
    rows: dict[str, list[float]] = {}

    def add(key: str, value: float) -> None:
        rows.setdefault(key, []).append(value)

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for i, d in enumerate(datas):
            (folder / f"{i:03d}.jpg").write_bytes(d)
        for _ in range(a.repeats):
            fps, lat = http_rate(datas, 10 * a.frames)
            add("http mjpeg, passthrough (frames/s)", fps)
            add("http mjpeg, last byte to hand-over (us)", lat)
            add("folder, jpeg passthrough (frames/s)", folder_rate(folder, a.frames, False))
            add("folder, decoded to bgr8 (frames/s)", folder_rate(folder, a.frames, True))
            med, p95 = paced(folder, a.rate, min(a.frames, int(3 * a.rate)))
            add(f"paced {a.rate:g} Hz: median interval (ms)", med)
            add(f"paced {a.rate:g} Hz: p95 interval error (ms)", p95)
            t0 = time.perf_counter()
            imgs = [cv2.imdecode(np.frombuffer(d, np.uint8), cv2.IMREAD_COLOR) for d in datas * 4]
            add(
                "baseline: cv2.imdecode 960x544 (ms/frame)",
                1000 * (time.perf_counter() - t0) / len(imgs),
            )
            t0 = time.perf_counter()
            for img in imgs:
                cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            add(
                "baseline: cv2.imencode q90 (ms/frame)",
                1000 * (time.perf_counter() - t0) / len(imgs),
            )
    print(
        f"median of {a.repeats} runs, {a.frames} frames each, 960x544 JPEG "
        f"({statistics.median(len(d) for d in datas) / 1024:.0f} KiB)"
    )
    for key, values in rows.items():
        print(f"  {key:46s} {statistics.median(values):9.2f}")


if __name__ == "__main__":
    main()
