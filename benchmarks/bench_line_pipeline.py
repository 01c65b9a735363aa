"""Line pipeline throughput: a 960x544 bgr8 frame to a Twist, per frame, on 1 and 2 threads.

Measures ``OnnxLineDetector.detect`` (decode, crop, resize, normalize, ONNX Runtime, confidence)
plus the line controller's ``update``, for the fast model, ResNet18 FP32 and ResNet18 INT8, and
in the same run the OriginBot write-up's Python pipeline as the baseline: PIL crop,
torchvision resize / to_tensor / normalize, torch eager ResNet18 (fc -> 2), its pixel mapping and
control law. torch is used here only (imported lazily; the baseline is skipped without it).

Targets: ResNet18 INT8 end to end >= 232 frames/s on 2 threads (the OriginBot's X3 BPU figure); the
fast default >= 1000 frames/s.

Usage::

    python benchmarks/bench_line_pipeline.py --fast fast.onnx --resnet18 r18.onnx \\
        --resnet18-int8 r18.int8.onnx
    # no trained models yet? random-weight ones, through edgedrive.learn's export + INT8 path:
    python benchmarks/bench_line_pipeline.py --make-random-models /tmp/edgedrive_bench

Median frames/s = 1 / median per-frame time. On a shared 2-core machine the numbers are noisy;
compare rows of one run, not runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from edgedrive import contract
from edgedrive.control.line import load_line_controller
from edgedrive.perception.line import OnnxLineDetector

TARGETS_FPS = {"resnet18-int8@2": 232.0, "fast@1": 1000.0, "fast@2": 1000.0}
MAKE_HINT = (
    "export one from a trained checkpoint with edgedrive.learn.export.export_onnx (INT8: "
    "edgedrive.learn.quantize.quantize_int8), or try random weights with "
    "`python benchmarks/bench_line_pipeline.py --make-random-models /tmp/edgedrive_bench`"
)


def synthetic_frames(n: int = 8, seed: int = 0) -> list[np.ndarray]:
    """n 960x544 bgr8 frames: textured light floor, a dark line at varying place and slant."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(n):
        img = rng.integers(150, 210, (contract.FRAME_HEIGHT, contract.FRAME_WIDTH, 3), np.uint8)
        x0 = int(rng.uniform(200, 760))
        x1 = x0 + int(rng.uniform(-200, 200))
        cv2.line(img, (x1, 0), (x0, contract.FRAME_HEIGHT - 1), (40, 40, 40), 22)
        frames.append(img)
    return frames


def time_per_frame(step: Callable[[np.ndarray, float], object], frames, n: int, warmup: int):
    """Per-frame wall times (s) of ``step(frame, t)`` over n frames after warmup frames."""
    for i in range(warmup):
        step(frames[i % len(frames)], i / 30.0)
    times = []
    for i in range(n):
        f = frames[i % len(frames)]
        t0 = time.perf_counter()
        step(f, (warmup + i) / 30.0)
        times.append(time.perf_counter() - t0)
    return times


def bench_onnx(
    path: Path, threads: int, frames, n: int, warmup: int, controller: str, breakdown: bool = False
):
    det = OnnxLineDetector(path, threads=threads)
    ctrl = load_line_controller(controller)
    lost = 0

    def step(frame, t):
        nonlocal lost
        est = det.detect(frame, "bgr8")
        lost += est.lost
        return ctrl.step(est, t)

    times = time_per_frame(step, frames, n, warmup)
    info = {"lost_frames": lost, "input": f"{det.spec.width}x{det.spec.height}"}
    if breakdown:
        info["stages_ms"] = stage_times(det, ctrl, frames, n, warmup)
    return times, info


def stage_times(det: OnnxLineDetector, ctrl, frames, n: int, warmup: int) -> dict[str, float]:
    """Median ms of each stage of ``detect`` + ``update``, each timed on its own, same inputs."""
    from edgedrive.perception import preprocess as pp

    spec = det.spec
    tensor = pp.preprocess(frames[0], "bgr8", spec)
    out = det.infer(tensor)
    size = (spec.width, spec.height)
    small = cv2.resize(pp.crop(frames[0]), size, interpolation=pp.RESIZE_INTERPOLATION)
    stages: dict[str, Callable[[np.ndarray, float], object]] = {
        "resize (INTER_AREA)": lambda f, t: cv2.resize(
            pp.crop(f), size, interpolation=pp.RESIZE_INTERPOLATION
        ),
        "normalize (lookup)": lambda f, t: pp.normalize(
            cv2.cvtColor(small, cv2.COLOR_BGR2RGB), spec
        ),
        "preprocess (all)": lambda f, t: pp.preprocess(f, "bgr8", spec),
        "session.run": lambda f, t: det.infer(tensor),
        "confidence + controller": lambda f, t: ctrl.step(det.estimate_from_output(out), t),
    }
    return {
        k: 1e3 * statistics.median(time_per_frame(fn, frames, n, warmup))
        for k, fn in stages.items()
    }


def bench_seed_torch(threads: int, frames, n: int, warmup: int):
    """The OriginBot write-up's Python pipeline with torch eager (random weights: timing only)."""
    import torch
    from PIL import Image as PILImage
    from torchvision import transforms
    from torchvision.models import resnet18

    torch.set_num_threads(threads)
    model = resnet18(weights=None)
    model.fc = torch.nn.Linear(512, 2)
    model.eval()
    box = (0, contract.CROP_TOP, contract.CROP_WIDTH, contract.CROP_BOTTOM)
    size = (contract.LINE_INPUT_SIZE, contract.LINE_INPUT_SIZE)

    def step(frame, t):
        with torch.no_grad():
            img = PILImage.fromarray(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)).crop(box)
            x = transforms.functional.resize(img, size)
            x = transforms.functional.to_tensor(x)
            x = transforms.functional.normalize(x, contract.IMAGENET_MEAN, contract.IMAGENET_STD)
            out = model(x.unsqueeze(0))[0]
        xn, yn = float(out[0]), float(out[1])
        x_px, _ = contract.norm_to_frame(xn, yn)
        return (
            contract.ORIGINBOT_LINEAR_X,
            -(x_px - contract.ORIGINBOT_CENTER_X_PX) / contract.ORIGINBOT_GAIN_DIVISOR_PX,
        )

    return time_per_frame(step, frames, n, warmup), {"input": "224x224"}


def make_random_models(out_dir: Path) -> dict[str, Path]:
    """Random-weight fast and ResNet18 models, exported and quantized by edgedrive.learn."""
    try:
        from edgedrive.learn.export import export_onnx
        from edgedrive.learn.models import build_model, save_checkpoint
        from edgedrive.learn.quantize import quantize_int8
        from edgedrive.perception.preprocess import preprocess_batch
    except ImportError as err:
        sys.exit(f"--make-random-models needs the training extra (torch, onnx): {err}")
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for name in ("fast", "resnet18"):
        model, spec = build_model(name)
        model.eval()
        ckpt = save_checkpoint(out_dir / f"{name}.pt", model, name, spec)
        # Opset 13, so that a per-channel INT8 model of it loads too (see learn/quantize.py).
        paths[name] = export_onnx(ckpt, out_dir / f"{name}.onnx", opset=13)
        print(f"wrote {paths[name]}")
    spec = build_model("resnet18")[1]
    calib = preprocess_batch(synthetic_frames(20, seed=1), "bgr8", spec)
    # The quantizer's defaults, as `edgedrive export line --int8` writes them (7-bit weights per
    # tensor, both rewrites); bench_int8_choices.py times the other choices.
    report = quantize_int8(
        paths["resnet18"], out_dir / "resnet18.int8.onnx", calib, raise_on_fail=False
    )
    # Random weights may fail the accuracy gate; the file still times the INT8 graph.
    paths["resnet18-int8"] = Path(report.path)
    print(f"wrote {report.path} (gate {'passed' if report.passed else 'failed: random weights'})")
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fast", type=Path, help="fast line model (ONNX)")
    ap.add_argument("--resnet18", type=Path, help="ResNet18 FP32 line model (ONNX)")
    ap.add_argument("--resnet18-int8", type=Path, help="ResNet18 INT8 QDQ line model (ONNX)")
    ap.add_argument(
        "--make-random-models",
        type=Path,
        metavar="DIR",
        help="export random-weight models into DIR first and benchmark them",
    )
    ap.add_argument("--threads", default="1,2", help="comma-separated ORT/torch thread counts")
    ap.add_argument("--frames", type=int, default=300, help="timed frames per row")
    ap.add_argument("--warmup", type=int, default=30, help="untimed frames per row")
    ap.add_argument("--controller", default="pd", help="line controller profile or YAML")
    ap.add_argument("--no-baseline", action="store_true", help="skip the torch eager baseline")
    ap.add_argument("--json", type=Path, help="also write the results as JSON here")
    ap.add_argument(
        "--breakdown",
        action="store_true",
        help="also time each stage (resize, normalize, preprocess, session.run, controller)",
    )
    args = ap.parse_args(argv)

    models: dict[str, Path | None] = {
        "fast": args.fast,
        "resnet18": args.resnet18,
        "resnet18-int8": args.resnet18_int8,
    }
    if args.make_random_models:
        models.update(make_random_models(args.make_random_models))
    threads = [int(t) for t in args.threads.split(",")]
    frames = synthetic_frames()
    print(
        f"# cpu cores: {os.cpu_count()}, frames per row: {args.frames}, "
        f"warmup: {args.warmup}, controller: {args.controller}, "
        f"load average at start: {os.getloadavg()[0]:.2f}"
    )

    rows = []
    baseline: dict[int, float] = {}
    if not args.no_baseline:
        try:
            import torch  # noqa: F401
            import torchvision  # noqa: F401
        except ImportError:
            print(
                "baseline skipped: torch/torchvision not installed (pip install edgedrive[train])"
            )
        else:
            for th in threads:
                times, info = bench_seed_torch(th, frames, args.frames, args.warmup)
                med = statistics.median(times)
                baseline[th] = 1.0 / med
                rows.append(
                    {
                        "name": "OriginBot torch eager (baseline)",
                        "threads": th,
                        "fps": 1.0 / med,
                        "p90_ms": 1e3 * float(np.percentile(times, 90)),
                        **info,
                    }
                )
    for name, path in models.items():
        if path is None:
            print(f"{name}: no model given (--{name} PATH): {MAKE_HINT}")
            continue
        if not path.is_file():
            print(f"{name}: {path} not found: {MAKE_HINT}")
            continue
        for th in threads:
            times, info = bench_onnx(
                path, th, frames, args.frames, args.warmup, args.controller, args.breakdown
            )
            med = statistics.median(times)
            rows.append(
                {
                    "name": name,
                    "threads": th,
                    "fps": 1.0 / med,
                    "p90_ms": 1e3 * float(np.percentile(times, 90)),
                    "path": str(path),
                    **info,
                }
            )

    print(
        f"{'pipeline':30s} {'thr':>3s} {'input':>8s} {'fps(med)':>9s} {'p90 ms':>7s} "
        f"{'x base':>7s}  target"
    )
    for r in rows:
        base = baseline.get(r["threads"])
        r["ratio_vs_baseline"] = r["fps"] / base if base else None
        key = f"{r['name']}@{r['threads']}"
        target = TARGETS_FPS.get(key)
        r["target_fps"] = target
        r["meets_target"] = None if target is None else r["fps"] >= target
        ratio = f"{r['ratio_vs_baseline']:.1f}x" if r["ratio_vs_baseline"] else "-"
        tgt = "-" if target is None else f">= {target:.0f} {'OK' if r['meets_target'] else 'MISS'}"
        print(
            f"{r['name']:30s} {r['threads']:3d} {r['input']:>8s} {r['fps']:9.1f} "
            f"{r['p90_ms']:7.2f} {ratio:>7s}  {tgt}"
        )
        if r.get("lost_frames"):
            print(
                f"  ({r['lost_frames']} of {args.frames + args.warmup} estimates lost: "
                "random weights or a model that does not see the synthetic line)"
            )
        for stage, ms in r.get("stages_ms", {}).items():
            print(f"    {stage:34s} {ms:7.3f} ms (median)")
    # Other jobs on the machine show up here: compare rows of a run with a low load only.
    print(f"# load average at end: {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
