"""Decode rate of dataset images: 960x224 JPEGs read with ``Dataset.load_image`` (OpenCV, 1 thread).

Builds a throwaway line dataset of camera-like crops (smooth texture, a dark guide line, sensor
noise) at the given JPEG quality, then times decoding every image, several times, and prints the
median images/s. Also times the full decode that ``validate`` does per image (PIL, strict about
truncation) for comparison.

    .venv/bin/python benchmarks/bench_dataset_read.py [--n 200] [--repeats 5] [--quality 95]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from edgedrive.contract import CROP_HEIGHT, CROP_MID_ROW, CROP_WIDTH
from edgedrive.data.dataset import Dataset, DatasetWriter, probe_image


def camera_like_crop(rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A 960x224 BGR crop with a floor texture, a guide line and noise; returns (image, line x)."""
    small = rng.integers(90, 200, (6, 24, 3)).astype(np.uint8)
    img = cv2.resize(small, (CROP_WIDTH, CROP_HEIGHT), interpolation=cv2.INTER_CUBIC)
    x = float(rng.uniform(100, CROP_WIDTH - 100))
    top = x + rng.uniform(-150, 150)
    pts = np.array([[top - 20, 0], [top + 20, 0], [x + 25, CROP_HEIGHT], [x - 25, CROP_HEIGHT]])
    cv2.fillPoly(img, [pts.astype(np.int32)], (20, 20, 20))
    noise = rng.normal(0, 4, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8), x


def build(root: Path, n: int, quality: int) -> Dataset:
    rng = np.random.default_rng(0)
    with DatasetWriter(root, "line", jpeg_quality=quality) as w:
        for i in range(n):
            img, x = camera_like_crop(rng)
            w.add(img, {"x": x, "y": CROP_MID_ROW}, f"bench{i // 50}")
    return Dataset.open(root)


def rate(fn, items, repeats: int) -> tuple[float, list[float]]:
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for it in items:
            fn(it)
        rates.append(len(items) / (time.perf_counter() - t0))
    return statistics.median(rates), rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="images in the dataset")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quality", type=int, default=95, help="JPEG quality the writer uses")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        ds = build(Path(tmp) / "ds", args.n, args.quality)
        sizes = [ds.image_path(s).stat().st_size for s in ds]
        samples = list(ds)
        ds.load_image(samples[0])  # warm the decoder and the page cache
        med, rates = rate(ds.load_image, samples, args.repeats)
        vmed, _ = rate(lambda s: probe_image(ds.image_path(s)), samples, args.repeats)
    print(
        f"{args.n} JPEGs {CROP_WIDTH}x{CROP_HEIGHT} q{args.quality}, "
        f"mean {statistics.mean(sizes) / 1024:.1f} KiB each"
    )
    print(
        f"OpenCV decode, 1 thread: median {med:.0f} images/s ({1000 / med:.2f} ms/image) over {args.repeats} repeats"
    )
    print("  repeats: " + ", ".join(f"{r:.0f}" for r in rates))
    print(f"validate's full PIL decode: median {vmed:.0f} images/s ({1000 / vmed:.2f} ms/image)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
