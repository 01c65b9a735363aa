"""The line follower's frames from any camera: the crop and the resize from its camera profile.

ROS-free. The line models and the threshold baseline work in the contract's frame (960x544
px, the crop rows 160..384 resized to the network input; :mod:`edgedrive.contract`). For a
camera of another size, :class:`CameraLineDetector` crops the rows that
:meth:`edgedrive.camera.Camera.line_crop_rows` gives for its profile (the contract's crop at
960x544, the same fraction of the height otherwise), resizes that crop straight to the
model's input (an ONNX model; the threshold baseline gets it at 960x224), and maps the
estimate back to the camera's pixels. The normalised point the network regresses is a
fraction of the crop, so a model trained on this camera's crops (at any input size) reads
the same on the robot.

Each estimate comes in two frames:

* ``camera``: in the camera's own pixels, for the pursuit controller's back-projection
  through the same camera profile;
* ``contract``: in the contract frame's pixels (x scaled by 960 / width, y onto rows
  160..384), for the laws whose gains are written in those pixels (``originbot_x3``'s
  ``-(x - 480) / 300``, the bearing PD's ``principal_x_px``).

A frame whose size is not the profile's is refused (:class:`FrameSizeError`, naming both).
At 960x544 every number is the one the detectors give on their own.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from edgedrive import contract
from edgedrive.camera import Camera, CameraSpec
from edgedrive.perception import preprocess as pp
from edgedrive.perception.line import LineEstimate, OnnxLineDetector
from edgedrive.types import Image


class FrameSizeError(ValueError):
    """A frame whose size is not the camera profile's."""


class CameraLineDetector:
    """A line detector (:class:`~edgedrive.perception.line.OnnxLineDetector` or
    :class:`~edgedrive.perception.line.ThresholdLineDetector`) on ``spec``'s frames."""

    def __init__(self, detector: object, spec: CameraSpec) -> None:
        self.detector = detector
        self.spec = spec
        self.size = (spec.width, spec.height)
        self.top, self.bottom = Camera(spec).line_crop_rows()
        # Camera px per contract px, horizontally and inside the crop.
        self.sx = spec.width / contract.FRAME_WIDTH
        self.sy = (self.bottom - self.top) / contract.CROP_HEIGHT

    def check_size(self, width: int, height: int) -> None:
        """FrameSizeError unless ``width`` x ``height`` px is the profile's size."""
        if (width, height) != self.size:
            w, h = self.size
            raise FrameSizeError(
                f"frame {width}x{height} px, but camera profile {self.spec.name!r} expects "
                f"{w}x{h} px (set the line follower's camera parameter to this camera's profile)"
            )

    def crop(self, img: Image) -> np.ndarray:
        """The frame's line crop, BGR uint8 (FrameSizeError for a frame of another size)."""
        bgr = pp.to_bgr(img.data, img.encoding)
        self.check_size(bgr.shape[1], bgr.shape[0])
        return bgr[self.top : self.bottom]

    def detect(self, img: Image) -> tuple[LineEstimate, LineEstimate]:
        """(camera estimate, contract estimate) of one frame (see the module docstring)."""
        crop = self.crop(img)
        det = self.detector
        if isinstance(det, OnnxLineDetector):
            t0 = _now()
            tensor = pp.normalize(pp.resize_rgb(crop, det.spec), det.spec)[None]
            est = det.estimate_from_output(det.infer(tensor))
            est = dataclasses.replace(est, latency_s=_now() - t0)
        else:
            size = (contract.CROP_WIDTH, contract.CROP_HEIGHT)
            if crop.shape[1::-1] != size:
                crop = cv2.resize(crop, size, interpolation=cv2.INTER_LINEAR)
            est = det.detect(crop, "bgr8")  # type: ignore[attr-defined]
        return self.to_camera(est), est

    def to_camera(self, est: LineEstimate) -> LineEstimate:
        """A contract-frame estimate in this camera's pixels."""
        if (self.sx, self.sy, self.top) == (1.0, 1.0, contract.CROP_TOP):
            return est
        x = est.x_px * self.sx
        y = self.top + (est.y_px - contract.CROP_TOP) * self.sy
        return dataclasses.replace(est, x_px=x, y_px=y)


def _now() -> float:
    import time

    return time.perf_counter()
