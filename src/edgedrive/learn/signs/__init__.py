"""The road-sign detector (the TurtleBot 4 sign course): synthetic data, model
building, training, evaluation, ONNX export and INT8. Needs the ``train`` extra (torch); the
robot side is ``edgedrive.perception.detector``.

* :mod:`.synth`: synthetic boxes datasets (numpy and OpenCV only), ``BoxSample`` and
  ``read_boxes_dataset``;
* :mod:`.model`: the architectures (``build_detector``), the checkpoint format;
* :mod:`.alternatives`: architectures kept for comparison only (docs/detector.md), never
  the default;
* :mod:`.classifier`: the crop classifier (``SignClassifier``), crops, calibration and the
  two-stage module that is exported;
* :mod:`.samples`: reading boxes datasets for training (images fitted to the model's size);
* :mod:`.augment`: photometric augmentation and the flip that swaps direction classes;
* :mod:`.train`: ``train_detector`` (box stage, crop classifier, calibration, metrics);
* :mod:`.train_classifier`: the crop classifier's training set and loop;
* :mod:`.schedule`: warm-up and cosine learning rate, a stage's stop rule;
* :mod:`.evaluate`: metrics of the torch model and of the exported ONNX model;
* :mod:`.onnx_export`: ``export_detector_onnx``; :mod:`.quantize`: the INT8 gate.

Labels: torchvision reserves label 0 for background, so network label = class_id + 1.
"""
