"""Latency of the sign detector per 300x150 px frame on ONNX Runtime, pre/post-processing included.

Usage::

    .venv/bin/python benchmarks/bench_detector.py --model runs/signs/detector.onnx [--threads 1]

Without ``--model`` it exports a randomly initialised detector first (needs torch; the graph and
its cost are the same, but an untrained model's NMS sees a different number of candidates, so
report numbers from a trained model). Frames come from the sign compositor (numpy/OpenCV),
a fixed seed. Prints one JSON object: median and p90 ms for the whole ``detect`` call
(BGR frame in, ``Detection`` list out) and for ``session.run`` alone. Target: median <= 20 ms
on one core (the sign-course write-up saw about 500 ms, camera included).
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

from edgedrive.learn.signs.synth import LIGHTING, SynthConfig, SynthStats, render_scene
from edgedrive.perception.detector import OnnxSignDetector


def _untrained_model(tmp: Path) -> Path:
    import torch

    from edgedrive.learn.signs.model import (
        DEFAULT_ARCH,
        INPUT_SIZES,
        build_detector,
        save_detector_checkpoint,
    )
    from edgedrive.learn.signs.onnx_export import export_detector_onnx
    from edgedrive.learn.signs.synth import IMAGE_HEIGHT, IMAGE_WIDTH
    from edgedrive.signs import SIGN_CLASSES

    torch.manual_seed(0)
    meta = {
        "arch": DEFAULT_ARCH,
        "classes": list(SIGN_CLASSES),
        "input_size": list(INPUT_SIZES[DEFAULT_ARCH]),
        "image_size": [IMAGE_WIDTH, IMAGE_HEIGHT],
        "label_offset": 1,
    }
    ckpt = save_detector_checkpoint(tmp / "untrained.pt", build_detector().eval(), meta)
    return export_detector_onnx(ckpt, tmp / "untrained.onnx")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--model", type=Path, help="exported detector .onnx (default: untrained export)"
    )
    ap.add_argument("--threads", type=int, default=1, help="ONNX Runtime intra-op threads")
    ap.add_argument("--frames", type=int, default=200, help="timed frames")
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--conf", type=float, default=0.6)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        model = args.model or _untrained_model(Path(tmp))
        det = OnnxSignDetector(model, threads=args.threads, conf=args.conf)
        rng = np.random.default_rng(0)
        cfg, stats = SynthConfig(), SynthStats()
        frames = [render_scene(rng, cfg, LIGHTING["nominal"], stats)[0] for _ in range(32)]
        for i in range(args.warmup):
            det.detect(frames[i % len(frames)])
        total, run_only, n_det = [], [], []
        for i in range(args.frames):
            f = frames[i % len(frames)]
            t0 = time.perf_counter()
            out = det.detect(f)
            total.append(time.perf_counter() - t0)
            n_det.append(len(out))
            x, _, _ = det.preprocess(f)
            t0 = time.perf_counter()
            det.session.run(None, {det.input_name: x})
            run_only.append(time.perf_counter() - t0)
    ms = lambda v, q: round(1000 * float(np.percentile(v, q)), 2)  # noqa: E731
    print(
        json.dumps(
            {
                "model": str(args.model)
                if args.model
                else "untrained default arch (exported here)",
                "threads": args.threads,
                "frames": args.frames,
                "frame_size": [det.width, det.height],
                "detect_median_ms": ms(total, 50),
                "detect_p90_ms": ms(total, 90),
                "session_run_median_ms": ms(run_only, 50),
                "mean_detections": round(float(np.mean(n_det)), 2),
                "onnxruntime": ort.__version__,
                "cpu": platform.processor() or platform.machine(),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
