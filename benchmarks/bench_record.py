"""Recording speed: the simulator's streams written to a rosbag2/MCAP bag, and read back.

Streams per simulated second: 30 camera frames (960x544 bgr8), 30 Twist commands, 30 odometry
and 30 ground-truth messages, 10 lidar scans of 720 beams. The recorder runs in lock-step
with the source, as in the simulator loop, so "share of one core" is the recorder's process
CPU time divided by the simulated time it recorded (< 1 means it keeps up with real time on
one core). Frames are prepared before timing.

Frames: the simulator's (the expert driving the test track under nominal light, sensor noise
included) by default; ``--synthetic`` for noise-and-gradient frames, or real images from
``--frames DIR`` (any .jpg/.png, resized to 960x544).

    .venv/bin/python benchmarks/bench_record.py               # 5 s simulated, 3 repeats
    .venv/bin/python benchmarks/bench_record.py --seconds 2 --repeats 1
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from edgedrive.contract import FRAME_HEIGHT, FRAME_WIDTH
from edgedrive.data.bag import BagRecorder, read_bag
from edgedrive.types import Image, LaserScan, Odometry, Pose2D, Twist

CAMERA_HZ = 30
SCAN_HZ = 10
SCAN_BEAMS = 720


def synthetic_frames(n: int, noise_std: float, seed: int = 0) -> list[np.ndarray]:
    """Frames with realistic texture: lighting gradient, floor texture, noise, a dark line."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:FRAME_HEIGHT, 0:FRAME_WIDTH].astype(np.float32)
    light = 150.0 + 40.0 * (yy / FRAME_HEIGHT) - 20.0 * (xx / FRAME_WIDTH)
    texture = cv2.GaussianBlur(
        rng.normal(0.0, 12.0, (FRAME_HEIGHT, FRAME_WIDTH)).astype(np.float32), (0, 0), 3.0
    )
    frames = []
    for k in range(n):
        base = light + texture
        img = np.stack([base * 0.9, base, base * 1.05], axis=-1)
        # A guide line drifting left/right, wider near the bottom (perspective).
        centre = FRAME_WIDTH / 2 + 200 * np.sin(k / n * 2 * np.pi) + (yy[:, :1] - 272) * 0.3
        half = 10 + 30 * (yy[:, :1] / FRAME_HEIGHT)
        mask = np.abs(xx - centre) < half
        img[mask] = 30.0
        img += rng.normal(0.0, noise_std, img.shape).astype(np.float32)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return frames


def frames_from_dir(path: Path, n: int) -> list[np.ndarray]:
    files = sorted([*path.glob("*.jpg"), *path.glob("*.png")])[:n]
    if not files:
        raise SystemExit(f"{path}: no .jpg or .png frames")
    out = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"{f}: cannot read image")
        out.append(cv2.resize(img, (FRAME_WIDTH, FRAME_HEIGHT), interpolation=cv2.INTER_AREA))
    return out


def sim_frames(n: int) -> list[np.ndarray]:
    """``n`` consecutive 960x544 frames of the simulator's expert driving the test track."""
    from edgedrive.sim.expert import PurePursuitExpert
    from edgedrive.sim.simulator import Simulator

    sim = Simulator("test_track", condition="nominal", seed=0)
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    out = []
    for _ in range(n):
        obs = sim.step(expert.step(obs, obs.stamp))
        out.append(obs.image.data)
    return out


def frame_source(args: argparse.Namespace) -> Callable[[int], np.ndarray]:
    """``k -> bgr8 frame``: the simulator's frames by default, else a folder or synthetic ones."""
    if args.frames:
        frames = frames_from_dir(Path(args.frames), args.distinct)
    elif args.synthetic:
        frames = synthetic_frames(args.distinct, args.noise)
    else:
        frames = sim_frames(args.distinct)
    return lambda k: frames[k % len(frames)]


def record_once(
    out: Path, seconds: float, frames: Callable[[int], np.ndarray], **kw
) -> dict[str, float]:
    n_frames = int(seconds * CAMERA_HZ)
    ranges = np.random.default_rng(1).uniform(0.2, 8.0, SCAN_BEAMS).astype(np.float32)
    inc = 2 * np.pi / SCAN_BEAMS
    images = [frames(k) for k in range(n_frames)]  # prepared before timing
    wall0, cpu0 = time.perf_counter(), time.process_time()
    with BagRecorder(out, **kw) as rec:
        for k in range(n_frames):
            t = k / CAMERA_HZ
            rec.write_image(t, Image(t, images[k]))
            rec.write_twist(t, Twist(0.1, 0.01 * (k % 50)))
            rec.write_odom(t, Odometry(t, Pose2D(0.01 * k, 0.0, 0.001 * k), 0.1, 0.0))
            rec.write_truth(t, {"x": 0.01 * k, "y": 0.0, "yaw": 0.001 * k, "lap": 0})
            if k % (CAMERA_HZ // SCAN_HZ) == 0:
                rec.write_scan(t, LaserScan(t, -np.pi, np.pi - inc, inc, 0.12, 8.0, ranges))
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    s = rec.summary()
    if s.dropped:
        raise SystemExit(f"dropped {s.dropped} messages: {s.errors[:3]}")
    msgs = sum(s.messages.values())
    return {
        "payload_MB_per_s": s.payload_bytes / wall / 1e6,
        "msgs_per_s": msgs / wall,
        "core_share": cpu / seconds,
        "file_MB": s.bytes_written / 1e6,
        "ratio": s.compression_ratio,
        "dropped": float(s.dropped),
    }


def read_once(bag: Path, image_format: str) -> float:
    """Images/s read back and decoded to numpy (JPEG decoded with OpenCV)."""
    topic = "/image_raw/compressed" if image_format == "jpeg" else "/image_raw"
    t0 = time.perf_counter()
    n = 0
    for m in read_bag(bag, topics=[topic]):
        # Touch the pixels, as a training loader would.
        n += int(m.msg.data[-1, -1, 0] >= 0)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--distinct", type=int, default=60, help="distinct frames to cycle")
    ap.add_argument("--noise", type=float, default=3.0, help="synthetic sensor noise std, 0-255")
    ap.add_argument("--frames", default="", help="directory of real frames instead")
    ap.add_argument(
        "--synthetic",
        action="store_true",
        help="noise-and-gradient frames instead of the simulator's",
    )
    args = ap.parse_args()

    frames = frame_source(args)
    cases = [
        ("none", "raw"),
        ("lz4", "raw"),
        ("zstd", "raw"),
        ("zstd", "jpeg"),
    ]
    tmp = Path(tempfile.mkdtemp(prefix="bench_record_"))
    print(
        f"{args.seconds:g} s simulated: {CAMERA_HZ} Hz {FRAME_WIDTH}x{FRAME_HEIGHT} bgr8 + "
        f"Twist/odom/truth at {CAMERA_HZ} Hz + {SCAN_BEAMS}-beam scan at {SCAN_HZ} Hz; "
        f"median of {args.repeats}"
    )
    header = (
        f"{'case':<12}{'MB/s':>8}{'msg/s':>9}{'core':>7}{'file MB':>9}{'MB/sim-s':>10}"
        f"{'ratio':>7}{'drops':>6}{'decode img/s':>14}"
    )
    print(header)
    try:
        for comp, fmt in cases:
            runs, reads = [], []
            for r in range(args.repeats):
                bag = tmp / f"{comp}_{fmt}_{r}"
                runs.append(
                    record_once(bag, args.seconds, frames, compression=comp, image_format=fmt)
                )
                reads.append(read_once(bag, fmt))
                shutil.rmtree(bag)
            med = {k: statistics.median(x[k] for x in runs) for k in runs[0]}
            print(
                f"{comp + '/' + fmt:<12}{med['payload_MB_per_s']:>8.0f}{med['msgs_per_s']:>9.0f}"
                f"{med['core_share']:>7.2f}{med['file_MB']:>9.1f}"
                f"{med['file_MB'] / args.seconds:>10.1f}{med['ratio']:>7.2f}"
                f"{int(med['dropped']):>6}{statistics.median(reads):>14.0f}"
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
