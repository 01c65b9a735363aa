"""The training process's OpenMP thread policy, set once by each training entry point.

:func:`configure_threads` tells torch's OpenMP runtime how long its idle threads spin before
they sleep: a short spin on Linux (libgomp, ``GOMP_SPINCOUNT``), sleeping at once elsewhere
(``OMP_WAIT_POLICY=PASSIVE``; LLVM's libomp does not read the spin count). libgomp's default
spins long enough to collapse throughput as soon as anything else runs on the cores; sleeping
at once costs a wake-up on every small op. docs/performance.md has the measurements.

The runtime reads these when torch is imported: call it first. An explicit user setting of
either variable wins.
"""

from __future__ import annotations

import os
import sys

#: libgomp spin count set by :func:`configure_threads` (docs/performance.md).
GOMP_SPIN_COUNT = 5000


def configure_threads() -> bool:
    """Set the OpenMP wait policy for torch; returns whether it could still take effect
    (False once torch is imported, or when the user set either variable)."""
    if "OMP_WAIT_POLICY" in os.environ or "GOMP_SPINCOUNT" in os.environ:
        return False
    if sys.platform.startswith("linux"):
        os.environ["GOMP_SPINCOUNT"] = str(GOMP_SPIN_COUNT)
    else:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    return "torch" not in sys.modules
