"""Offline learning: models, training, ONNX export and INT8 quantization (the ``train`` extra).

The only package allowed to import torch; robot-side code never imports it.
"""

import os

# OpenMP threads that spin while waiting collapse torch's CPU throughput ~15x as soon as anything
# else runs on the cores (measured here: 29 vs 443 img/s training the fast model on 2 threads
# beside another job). Sleeping waiters cost a little on an idle machine and nothing under load.
# Set before torch is imported by the modules of this package; an explicit user setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
