"""Worker processes for the jobs that run simulations side by side (recording, closed loop).

Workers are started with ``spawn``, not ``fork``: the parent has often imported torch or
ONNX Runtime by then, and a forked child inherits their thread pools' locks in whatever state
they were, which can hang it forever (seen here: closed-loop workers idle at 0% CPU).
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor


def process_pool(jobs: int) -> ProcessPoolExecutor:
    """A pool of ``jobs`` (at least 1) freshly started Python processes."""
    return ProcessPoolExecutor(
        max_workers=max(int(jobs), 1), mp_context=multiprocessing.get_context("spawn")
    )
