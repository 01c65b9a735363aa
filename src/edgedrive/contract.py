"""The camera/crop/normalization contract shared by training, export and runtime.

Every constant of the line-follower contract lives here once. Training (``edgedrive.learn``),
ONNX export, the robot-side runtime (``edgedrive.perception``) and the simulator's ground
truth all read it, so a change here changes all of them together (a mismatch between training
and runtime breaks the robot silently). The ``LINE_*`` names are the line model's interface and
the ``ORIGINBOT_*`` names the OriginBot line follower's control law, that write-up's numbers
(docs/models.md).

Conventions (the OriginBot X3 line follower's):

* The camera frame is 960x544 px. The crop keeps rows ``CROP_TOP`` .. ``CROP_BOTTOM`` (exclusive),
  giving a 960x224 px image; "crop pixels" are (column, row) inside that image.
* A label is the point where the guide line's centre crosses the middle row of the crop,
  in crop pixels. The original stores it in the file name ``xy_XXX_YYY_<uuid>.jpg``.
* The network regresses the normalized point ``(xn, yn)`` in [-1, 1]:
  ``xn = (x * 224 / 960 - 112) / 112`` and ``yn = ((224 - y) - 112) / 112``.
* Runtime maps back to full-frame pixels: ``x = (xn * 112 + 112) * 960 / 224`` and
  ``y = 224 - (yn * 112 + 112) + 272 - 112`` (the original C++ parser, literally).
"""

from __future__ import annotations

from typing import Final

# Camera frame (the originbot_x3 camera, a hobot sensor scaled from 1080p).
FRAME_WIDTH: Final = 960
FRAME_HEIGHT: Final = 544

# The crop that the annotator, training and runtime all apply (rows, exclusive end).
CROP_TOP: Final = 160
CROP_BOTTOM: Final = 384
CROP_WIDTH: Final = FRAME_WIDTH
CROP_HEIGHT: Final = CROP_BOTTOM - CROP_TOP  # 224
CROP_MID_ROW: Final = CROP_HEIGHT // 2  # 112: the row a label lies on, in crop pixels

# The ResNet18 line model's input and the size its label normalization is written for.
LINE_INPUT_SIZE: Final = 224

# ImageNet normalization (RGB order), used by torchvision training and by ONNX runtime.
IMAGENET_MEAN: Final = (0.485, 0.456, 0.406)
IMAGENET_STD: Final = (0.229, 0.224, 0.225)

# The same normalization as the vendor toolchain writes it (x255; scale = 1/(255*std)).
VENDOR_MEAN_255: Final = (123.675, 116.28, 103.53)
VENDOR_SCALE_255: Final = (0.0171248, 0.017507, 0.0174292)

# The fixed control law (line profile originbot_x3): angular.z = -(x - 480) / 300 rad/s, linear.x = 0.1 m/s.
ORIGINBOT_CENTER_X_PX: Final = 480.0
ORIGINBOT_GAIN_DIVISOR_PX: Final = 300.0
ORIGINBOT_LINEAR_X: Final = 0.1

# The line model's ONNX interface.
ONNX_INPUT_NAME: Final = "input"
ONNX_OUTPUT_NAME: Final = "output"
LINE_ONNX_OPSET: Final = 11

_HALF: Final = LINE_INPUT_SIZE / 2.0  # 112


def crop_to_norm(x: float, y: float) -> tuple[float, float]:
    """Crop pixels (x right, y down; 960x224) to the network's normalized (xn, yn).

    Exactly the original ``get_x``/``get_y`` with ``width = height = 224``.
    """
    xn = (x * LINE_INPUT_SIZE / CROP_WIDTH - _HALF) / _HALF
    yn = ((CROP_HEIGHT - y) - _HALF) / _HALF
    return xn, yn


def norm_to_crop(xn: float, yn: float) -> tuple[float, float]:
    """Normalized (xn, yn) back to crop pixels; the inverse of :func:`crop_to_norm`."""
    x = (xn * _HALF + _HALF) * CROP_WIDTH / LINE_INPUT_SIZE
    y = CROP_HEIGHT - (yn * _HALF + _HALF)
    return x, y


def norm_to_frame(xn: float, yn: float) -> tuple[float, float]:
    """Normalized (xn, yn) to full-frame pixels (960x544), as the original runtime parser does."""
    x = (xn * _HALF + _HALF) * FRAME_WIDTH / LINE_INPUT_SIZE
    y = CROP_HEIGHT - (yn * _HALF + _HALF) + (FRAME_HEIGHT // 2) - _HALF
    return x, y


def crop_to_frame(x: float, y: float) -> tuple[float, float]:
    """Crop pixels to full-frame pixels."""
    return x, y + CROP_TOP
