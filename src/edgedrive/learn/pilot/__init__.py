"""Behaviour-cloning pilots (issue 16): models, drive-dataset loading, training, ONNX export,
INT8 and DAgger rounds (:mod:`.dagger`). Needs the ``train`` extra (torch); the robot side is
``edgedrive.perception.pilot``.

Pipelines call :mod:`edgedrive.learn.pilot.steps` (``train_pilot``, ``export_pilot``).
"""
