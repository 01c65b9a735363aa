"""ONNX Runtime latency of model files: median per batch-1 inference, and a Markdown table."""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.learn.export import ort_session


def latency_ms(path: str | Path, threads: int, runs: int = 100, warmup: int = 10) -> float:
    """Median wall time in ms of one batch-1 ONNX Runtime inference at ``threads`` threads."""
    sess = ort_session(path, threads)
    inp = sess.get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    x = np.random.default_rng(0).standard_normal(shape).astype(np.float32)
    for _ in range(warmup):
        sess.run(None, {inp.name: x})
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {inp.name: x})
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def latency_table(
    models: dict[str, str | Path], threads: Sequence[int] = (1, 2), runs: int = 100
) -> list[dict[str, Any]]:
    """Rows ``{"model", "threads", "median_ms"}`` for each named model file and thread count."""
    return [
        {"model": name, "threads": t, "median_ms": latency_ms(path, t, runs)}
        for name, path in models.items()
        for t in threads
    ]


def format_latency_table(rows: list[dict[str, Any]]) -> str:
    """A Markdown table: one row per model, one column per thread count (median ms)."""
    threads = sorted({r["threads"] for r in rows})
    names = list(dict.fromkeys(r["model"] for r in rows))
    cell = {(r["model"], r["threads"]): r["median_ms"] for r in rows}
    head = "| model | " + " | ".join(f"{t} thread{'s' if t > 1 else ''} (ms)" for t in threads)
    lines = [head + " |", "|---" * (len(threads) + 1) + "|"]
    for n in names:
        vals = " | ".join(f"{cell[(n, t)]:.2f}" if (n, t) in cell else "-" for t in threads)
        lines.append(f"| {n} | {vals} |")
    return "\n".join(lines)
