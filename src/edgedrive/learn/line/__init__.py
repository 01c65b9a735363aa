"""The line-point model (the OriginBot line follower): training on a ``line`` dataset.

:mod:`.train` is ``train_line`` and the synthetic line dataset. The models, ONNX export and
INT8 it shares with the export steps are still at ``edgedrive.learn`` (``models``, ``export``,
``quantize``, ``export_steps``); the robot side is ``edgedrive.perception.line``.
"""
