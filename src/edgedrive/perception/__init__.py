"""Robot-side perception: preprocessing shared with training, ONNX Runtime inference, baselines.

numpy, OpenCV and ONNX Runtime only; nothing here imports torch.
"""
