"""Offline learning: models, training, ONNX export and INT8 quantization (the ``train`` extra).

The only package allowed to import torch; robot-side code never imports it. Training entry
points call :func:`edgedrive.learn.runtime.configure_threads` before torch is imported.
"""
