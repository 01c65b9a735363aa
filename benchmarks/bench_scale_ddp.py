"""`train line` or `train pilot` images/s with 1 and N torchrun processes (DDP; gloo on CPU,
nccl on CUDA), on synthetic data.

On this 2-core CPU machine the figure is DDP's overhead, not a speed-up: two processes share
two cores that one process already uses. On a GPU box, N = the number of GPUs.

    .venv/bin/python benchmarks/bench_scale_ddp.py --nproc 2 --epochs 3
    .venv/bin/python benchmarks/bench_scale_ddp.py --trainer pilot --nproc 2 --epochs 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path


def run(nproc: int, data: Path, out: Path, a: argparse.Namespace, port: int) -> dict:
    cmd = [
        sys.executable, "-m", "torch.distributed.run", f"--nproc-per-node={nproc}",
        "--master-addr=127.0.0.1", f"--master-port={port}", "-m", "edgedrive", "train",
        a.trainer, "--data", str(data), "--out", str(out), "--epochs", str(a.epochs),
        "--batch-size", str(a.batch_size),
        *(["--patience", "0"] if a.trainer == "pilot" else []),
    ]  # fmt: skip
    threads = max(1, (os.cpu_count() or 1) // nproc)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    return json.loads((out / "metrics.json").read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--trainer", choices=["line", "pilot"], default="line")
    p.add_argument("--nproc", type=int, default=2)
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--batch-size", type=int, default=24)
    p.add_argument("--images", type=int, default=480)
    a = p.parse_args()
    from edgedrive.learn.line.train import write_synthetic_line_dataset
    from edgedrive.learn.pilot.train import write_synthetic_drive_dataset

    write = write_synthetic_line_dataset if a.trainer == "line" else write_synthetic_drive_dataset
    # The pilot's rate key; the line trainer's is train_images_per_s.
    rate = "train_images_per_s" if a.trainer == "line" else "train_frames_per_s"
    print(f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"load average {os.getloadavg()[0]:.1f}; train {a.trainer}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        data = write(Path(tmp) / "ds", n=a.images)
        for i, n in enumerate(sorted({1, a.nproc})):
            m = run(n, data, Path(tmp) / f"run{n}", a, 29700 + i)
            # The first epoch includes warm-up; the rest are steady.
            steady = [e[rate] for e in m["epochs"][1:]] or [m["epochs"][0][rate]]
            # Each epoch's rate is over the whole global batch (every process's images).
            print(f"{n} process(es), {m['backend']}, device {m['device']}: "
                  f"{sum(steady) / len(steady):.0f} train images/s (global batch {a.batch_size})")  # fmt: skip


if __name__ == "__main__":
    main()
