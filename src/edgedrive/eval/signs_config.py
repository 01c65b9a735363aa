"""The options of ``edgedrive eval signs`` (offline ``--data``, closed loop ``--world``) and
``edgedrive detect``.

The model, the inputs (dataset, world, files) and the output folder are given on their own;
these are the rest, saved as ``config.yaml`` next to the results. No heavy imports here: the
command line builds its parser from these classes.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from edgedrive.config import StrictModel
from edgedrive.signs import CONTROLLER_CONFIDENCE


class EvalSignsConfig(StrictModel):
    """``split``: the dataset split scored offline. ``conf``: the operating confidence (the
    sign controller's). ``duration`` (s), ``expect`` (comma-separated sign classes, in order)
    and ``detect_every`` (camera frames) are for the closed loop; ``seed`` is the simulator's
    RNG seed."""

    split: Literal["train", "val", "test"] = "val"
    conf: float = Field(CONTROLLER_CONFIDENCE, ge=0.0, le=1.0)
    threads: int = Field(1, ge=1, le=256)
    duration: float = Field(60.0, gt=0.0, le=3600.0)
    expect: str | None = None
    detect_every: int = Field(1, ge=1)
    sign_profile: str = "camera"
    seed: int = Field(0, ge=0)


class DetectConfig(StrictModel):
    """Options of ``edgedrive detect`` (the model and the inputs are given on their own)."""

    conf: float = Field(CONTROLLER_CONFIDENCE, ge=0.0, le=1.0)  # the operating confidence
    threads: int = Field(1, ge=1, le=256)  # ONNX Runtime intra-op threads
    format: Literal["auto", "png", "gif", "mp4", "none"] = "auto"
    topic: str | None = None  # a bag's image topic (None: its only image topic)
    every: int = Field(1, ge=1)  # detect on every n-th frame of a bag or video
    fps: float | None = Field(None, gt=0, le=240)  # of a GIF/MP4 (None: the input's, or 10)
    gif_width: int = Field(480, ge=32, le=4096)  # px
