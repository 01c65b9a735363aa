"""Offline learning: models, training, ONNX export and INT8 quantization (the ``train`` extra).

The only package allowed to import torch; robot-side code never imports it.
"""

import os
import sys

# How long torch's idle OpenMP threads spin before they sleep. libgomp's default (~3 ms of
# spinning) collapses throughput many times over as soon as anything else runs on the cores;
# sleeping at once (OMP_WAIT_POLICY=PASSIVE) costs ~30% on an idle machine, where each small
# op then pays a wake-up. A short spin keeps most of both (measured on 2 cores, box / crop
# classifier training steps/s: alone 2.5/11.5 passive, 3.4/16 at 5000 spins, 3.5/17 default;
# two such jobs at once 1.65/8.3, 1.5/6.8 and 0.6/3.8). libgomp is torch's runtime on Linux;
# elsewhere (LLVM libomp) the spin count is not read, and waiters sleep. Set before torch is
# imported by the modules of this package; an explicit user setting of either wins.
if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
    if sys.platform.startswith("linux"):
        os.environ["GOMP_SPINCOUNT"] = "5000"
    else:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
