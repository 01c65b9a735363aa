"""Robot-side perception: preprocessing shared with training, ONNX Runtime inference, baselines.

One per-frame method: ``detect(frame) -> estimate``. A line detector takes a BGR camera frame
and returns a :class:`~edgedrive.perception.line.LineEstimate`; a sign detector returns a list
of :class:`~edgedrive.types.Detection`. numpy, OpenCV and ONNX Runtime only; nothing here
imports torch, the simulator or the data tools (tests/test_boundary.py).
"""
