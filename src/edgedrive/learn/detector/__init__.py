"""The road-sign detector: model building, training, evaluation and ONNX export.

* :mod:`.model`: the architectures (``build_detector``), the checkpoint format;
* :mod:`.alternatives`: architectures kept for comparison only (docs/detector.md), never
  the default;
* :mod:`.samples`: reading boxes datasets for training (images fitted to the model's size);
* :mod:`.augment`: photometric augmentation and the flip that swaps direction classes;
* :mod:`.train`: ``train_detector`` (box stage, crop classifier, calibration, metrics);
* :mod:`.train_classifier`: the crop classifier's training set and loop;
* :mod:`.evaluate`: metrics of the torch model and of the exported ONNX model;
* :mod:`.onnx_export`: ``export_detector_onnx``.

Labels: torchvision reserves label 0 for background, so network label = class_id + 1.
"""
