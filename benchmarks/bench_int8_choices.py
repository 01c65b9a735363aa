"""What each INT8 choice costs: weight bits (7 or 8), per-tensor or per-channel, the rewrites.

For one FP32 line model, quantizes every variant with ``edgedrive.learn.quantize.quantize_int8``
on the same calibration frames, and reports for each:

* accuracy: the drift of its line point from FP32 on the gate frames (frame px), as the gate
  measures it;
* speed: the median ``session.run`` time, at 1 and 2 threads, measured in interleaved rounds
  in one process, and the ratio to the baseline variant (8-bit per-tensor weights, no
  rewrites) measured in the same run.

Speed is this machine's: the figures need the CPU line printed at the top (ONNX Runtime's
integer kernels differ by CPU features). Drift with random weights means little; pass a trained
model and its dataset for real figures.

Usage::

    python benchmarks/bench_int8_choices.py                       # random-weight ResNet18
    python benchmarks/bench_int8_choices.py --fp32 runs/r18/model.onnx --data runs/demo/dataset
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

#: (name, weight_bits, per_channel, rewrites): the first is the baseline.
VARIANTS = [
    ("8-bit per-tensor, no rewrites", 8, False, False),
    ("8-bit per-tensor, rewrites", 8, False, True),
    ("7-bit per-tensor, no rewrites", 7, False, False),
    ("7-bit per-tensor, rewrites (default)", 7, False, True),
    ("8-bit per-channel, rewrites", 8, True, True),
    ("7-bit per-channel, rewrites", 7, True, True),
]


def _frames(args: argparse.Namespace, fp32: Path) -> tuple[np.ndarray, np.ndarray]:
    """(calibration, gate) preprocessed frames."""
    if args.data:
        from edgedrive.learn.models import load_checkpoint
        from edgedrive.learn.quantize import dataset_images

        ckpt = args.checkpoint or fp32.with_suffix(".pt")
        _, spec, _ = load_checkpoint(ckpt)
        _, calib = dataset_images(args.data, spec, "train", 100)
        _, gate = dataset_images(args.data, spec, "val", args.gate_frames)
        return calib, gate
    from bench_line_pipeline import synthetic_frames
    from edgedrive.learn.models import build_model
    from edgedrive.perception.preprocess import preprocess_batch

    spec = build_model(args.random)[1]
    return (
        preprocess_batch(synthetic_frames(20, seed=1), "bgr8", spec),
        preprocess_batch(synthetic_frames(40, seed=2), "bgr8", spec),
    )


def _random_fp32(name: str, out: Path) -> Path:
    from edgedrive.learn.export import export_onnx
    from edgedrive.learn.models import build_model, save_checkpoint

    model, spec = build_model(name)
    model.eval()
    ckpt = save_checkpoint(out / f"{name}.pt", model, name, spec)
    return export_onnx(ckpt, out / f"{name}.onnx", opset=13)


def _median_ms(sess, x: np.ndarray, runs: int) -> float:
    name = sess.get_inputs()[0].name
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {name: x})
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fp32", type=Path, help="a trained FP32 line model (ONNX, opset >= 13)")
    ap.add_argument("--checkpoint", type=Path, help="its model.pt (default: beside --fp32)")
    ap.add_argument("--data", type=Path, help="its dataset: calibration (train), gate (val)")
    ap.add_argument("--gate-frames", type=int, default=300, help="val frames for the drift")
    ap.add_argument(
        "--random", default="resnet18", help="random-weight model without --fp32 (default resnet18)"
    )
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds")
    ap.add_argument("--runs", type=int, default=60, help="session.run calls per round")
    args = ap.parse_args(argv)
    if args.data and not args.fp32:
        ap.error("--data needs --fp32")

    from edgedrive.learn.export import ort_session
    from edgedrive.learn.quantize import quantize_int8
    from edgedrive.perception.selfcheck import cpu_description

    threads = [int(t) for t in args.threads.split(",")]
    with tempfile.TemporaryDirectory(prefix="edgedrive-int8-choices-") as td:
        out = Path(td)
        fp32 = args.fp32 or _random_fp32(args.random, out)
        calib, gate = _frames(args, fp32)
        print(f"# cpu: {cpu_description()}; cores: {os.cpu_count()}")
        print(f"# model: {fp32}; calibration {len(calib)}, gate {len(gate)} frames")
        print(f"# load average at start: {os.getloadavg()[0]:.2f}")
        files: dict[str, Path] = {"FP32": fp32}
        drift: dict[str, str] = {"FP32": "-"}
        for i, (name, bits, pc, rw) in enumerate(VARIANTS):
            r = quantize_int8(
                fp32,
                out / f"v{i}.int8.onnx",
                calib,
                pc,
                gate,
                raise_on_fail=False,
                gemm_conv=rw,
                s2d_stem=rw,
                weight_bits=bits,
            )
            files[name] = Path(r.path)
            moved = "".join(n.split(" int8")[0] for n in r.notes if "moved" in n) or "-"
            drift[name] = f"{r.mean_px:.3f} / {r.p95_px:.3f} (rebased {moved})"
        x = gate[:1]
        times: dict[tuple[str, int], list[float]] = {(n, t): [] for n in files for t in threads}
        sessions = {(n, t): ort_session(p, t) for n, p in files.items() for t in threads}
        for s in sessions.values():
            _median_ms(s, x, 10)  # warm-up
        for _ in range(args.rounds):
            for key, s in sessions.items():
                times[key].append(_median_ms(s, x, args.runs))
        base = VARIANTS[0][0]
        head = " | ".join(f"{t} thr ms | x base" for t in threads)
        print(f"| variant | drift mean / P95 px | {head} |")
        print("|---|---|" + "---|---|" * len(threads))
        for n in files:
            cells = []
            for t in threads:
                ms = statistics.median(times[(n, t)])
                ratio = statistics.median(times[(base, t)]) / ms
                cells.append(f"{ms:.2f} | {ratio:.2f}")
            print(f"| {n} | {drift[n]} | {' | '.join(cells)} |")
        print(f"# load average at end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
