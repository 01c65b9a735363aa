"""Offline learning: models, training, ONNX export and INT8 quantization (the ``train`` extra).

One package per model kind: :mod:`.line` (the OriginBot's line point), :mod:`.pilot` (behaviour
cloning, DAgger) and :mod:`.signs` (the sign detector); the modules at this level are shared
by the kinds (docs/architecture.md lists them; tests/test_boundary.py keeps the layout).

The only package allowed to import torch; robot-side code never imports it. Training entry
points call :func:`edgedrive.learn.runtime.configure_threads` before torch is imported.
"""
