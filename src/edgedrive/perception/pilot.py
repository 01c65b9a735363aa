"""Behaviour-cloning pilots on the robot: camera frame -> normalised steering (and throttle).

Robot-side code (numpy, OpenCV, ONNX Runtime; no torch). The preprocessing travels with the
model: the exporter (``edgedrive.learn.pilot.export``) writes a :class:`PilotSpec` into the
ONNX file's ``metadata_props`` and :class:`PilotDriver` reads it back, so the PC that trained
the model and the robot that drives with it never need matching configs by hand.

The pipeline for one frame, the same in training (:func:`pilot_input_u8`) and here:

1. a frame of the trained camera's size (``camera_width`` x ``camera_height`` px) is used as
   is; a frame of the same aspect ratio and another size is first resized to it (INTER_AREA);
2. rows ``crop_top..crop_bottom`` (exclusive) are kept, full width;
3. the crop is resized to ``input_width`` x ``input_height`` px (INTER_AREA) and put in the
   network's colour order (``rgb`` or ``bgr``);
4. ``(v / 255 - mean) / std`` per channel (``mean``/``std`` in the network's channel order),
   CHW float32.

Outputs: normalised units in [-1, 1], steering > 0 turns left (REP 103, as
``edgedrive.types.CarCommand``), throttle > 0 drives forward. The runtime clips steering to
[-1, 1] and throttle to the model's ``throttle_min..throttle_max``; a non-finite network
output makes the :class:`PilotOutput` invalid, and a caller must then stop.

At load, :class:`PilotDriver` reruns the reference frames the exporter stored in the file
(``perception.selfcheck``, kind ``"pilot"``) on this CPU's ONNX Runtime kernels and refuses
the model (:class:`~edgedrive.perception.selfcheck.SelfCheckError`, naming the file, the
frame, the output and the deviation) when they come out differently from the exporting
machine's: an INT8 model can compute otherwise on another CPU and still look plausible.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from edgedrive.errors import UserError
from edgedrive.perception.onnx import PILOT_METADATA_PREFIX, open_session, session_kind
from edgedrive.perception.preprocess import InputSpec, normalize_lut, to_bgr
from edgedrive.perception.selfcheck import OnFail, SelfCheckResult, check_session
from edgedrive.types import Image

#: Bounds on the sizes a pilot's metadata may state (px): a hand-made file cannot make the
#: runtime allocate frames larger than any camera or network input edgedrive handles.
MAX_CAMERA_PX = 8192
MAX_INPUT_PX = 2048
#: Prefix of every pilot metadata key in the ONNX file.
METADATA_PREFIX = PILOT_METADATA_PREFIX
#: The ONNX graph's input and output names: float32 (N, 3, H, W) -> float32 (N, len(outputs)).
INPUT_NAME = "input"
OUTPUT_NAME = "output"
#: Output sets a pilot can have, in graph column order.
OUTPUT_SETS: tuple[tuple[str, ...], ...] = (("steering",), ("steering", "throttle"))
COLOR_ORDERS = ("rgb", "bgr")
UNITS = "normalised [-1, 1]; steering > 0 turns left (REP 103); throttle > 0 forward"
#: The one interpolation of both resizes (frame to trained size, crop to input).
RESIZE_INTERPOLATION = cv2.INTER_AREA
#: Older ``arch`` values in a model's metadata, read as their new name (models exported before
#: the rename say ``seed`` for ``resnet18``); training reads the same table.
ARCH_ALIASES: dict[str, str] = {"seed": "resnet18"}
SPEC_VERSION = 1


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split())


@dataclass(frozen=True)
class PilotSpec:
    """What a pilot model expects and produces; stored in its ONNX metadata.

    camera_width/camera_height: the trained camera frame in px; camera: its profile name.
    crop_top/crop_bottom: rows of that frame kept (bottom exclusive), px. input_width/
    input_height: the network input in px. color: channel order fed to the network. mean/std:
    per channel of that order, on [0, 1] values. outputs: graph columns. throttle_min/
    throttle_max: the range the runtime clips throttle to (normalised). arch: the architecture
    name. created_at: ISO 8601 UTC, or "".
    """

    camera_width: int
    camera_height: int
    crop_top: int
    crop_bottom: int
    input_width: int
    input_height: int
    outputs: tuple[str, ...] = ("steering", "throttle")
    camera: str = "custom"
    color: str = "rgb"
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    throttle_min: float = -1.0
    throttle_max: float = 1.0
    arch: str = "unknown"
    units: str = UNITS
    created_at: str = ""
    version: int = SPEC_VERSION
    extra: Mapping[str, str] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if not (0 < self.camera_width <= MAX_CAMERA_PX and 0 < self.camera_height <= MAX_CAMERA_PX):
            raise UserError(
                f"PilotSpec: camera size must be 1..{MAX_CAMERA_PX} px, got {self.camera_width}x"
                f"{self.camera_height}"
            )
        if not 0 <= self.crop_top < self.crop_bottom <= self.camera_height:
            raise UserError(
                f"PilotSpec: crop rows must satisfy 0 <= crop_top < crop_bottom <= "
                f"camera_height ({self.camera_height}), got {self.crop_top}..{self.crop_bottom}"
            )
        if not (0 < self.input_width <= MAX_INPUT_PX and 0 < self.input_height <= MAX_INPUT_PX):
            raise UserError(
                f"PilotSpec: input size must be 1..{MAX_INPUT_PX} px, got "
                f"{self.input_width}x{self.input_height}"
            )
        if tuple(self.outputs) not in OUTPUT_SETS:
            raise UserError(
                f"PilotSpec: outputs must be one of "
                f"{', '.join(','.join(o) for o in OUTPUT_SETS)}; got {','.join(self.outputs)}"
            )
        if self.color not in COLOR_ORDERS:
            raise UserError(
                f"PilotSpec: color must be one of {', '.join(COLOR_ORDERS)}, got {self.color!r}"
            )
        finite = all(math.isfinite(v) for v in (*self.mean, *self.std))
        if len(self.mean) != 3 or len(self.std) != 3 or not finite or any(s <= 0 for s in self.std):
            raise UserError(f"PilotSpec: mean/std need 3 values, std > 0; got {self.mean}, "
                            f"{self.std}")  # fmt: skip
        if not -1.0 <= self.throttle_min <= self.throttle_max <= 1.0:
            raise UserError(
                f"PilotSpec: throttle range must lie in [-1, 1] with min <= max, got "
                f"{self.throttle_min}..{self.throttle_max}"
            )

    @property
    def has_throttle(self) -> bool:
        return "throttle" in self.outputs

    @property
    def input_spec(self) -> InputSpec:
        """The network input as an :class:`InputSpec` (mean/std in the network's order)."""
        return InputSpec(self.input_width, self.input_height, tuple(self.mean), tuple(self.std))

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """NCHW input shape for batch 1."""
        return (1, 3, self.input_height, self.input_width)

    def to_metadata(self) -> dict[str, str]:
        """String key/values for ONNX ``metadata_props`` (all under :data:`METADATA_PREFIX`)."""
        p = METADATA_PREFIX
        meta = {
            p + "version": str(self.version),
            p + "camera": self.camera,
            p + "camera_width": str(self.camera_width),
            p + "camera_height": str(self.camera_height),
            p + "crop_top": str(self.crop_top),
            p + "crop_bottom": str(self.crop_bottom),
            p + "input_width": str(self.input_width),
            p + "input_height": str(self.input_height),
            p + "color": self.color,
            p + "mean": " ".join(repr(float(v)) for v in self.mean),
            p + "std": " ".join(repr(float(v)) for v in self.std),
            p + "resize": "cv2.INTER_AREA",
            p + "outputs": ",".join(self.outputs),
            p + "throttle_min": repr(float(self.throttle_min)),
            p + "throttle_max": repr(float(self.throttle_max)),
            p + "units": self.units,
            p + "arch": self.arch,
            p + "created_at": self.created_at,
        }
        meta.update({p + k: v for k, v in self.extra.items()})
        return meta

    @classmethod
    def from_metadata(cls, meta: Mapping[str, str], source: str = "model") -> PilotSpec:
        """Inverse of :meth:`to_metadata`; a missing key is a UserError naming ``source`` and
        the key."""
        p = METADATA_PREFIX
        required = (
            "camera_width", "camera_height", "crop_top", "crop_bottom", "input_width",
            "input_height", "color", "mean", "std", "outputs",
        )  # fmt: skip
        for k in required:
            if p + k not in meta:
                raise UserError(
                    f"{source}: no pilot metadata key {p + k!r} (not a pilot exported by "
                    "`edgedrive export pilot`?)"
                )
        known = {*required, "version", "camera", "throttle_min", "throttle_max", "units",
                 "arch", "created_at", "resize"}  # fmt: skip
        arch = meta.get(p + "arch", "unknown")
        try:
            return cls(
                camera_width=int(meta[p + "camera_width"]),
                camera_height=int(meta[p + "camera_height"]),
                crop_top=int(meta[p + "crop_top"]),
                crop_bottom=int(meta[p + "crop_bottom"]),
                input_width=int(meta[p + "input_width"]),
                input_height=int(meta[p + "input_height"]),
                outputs=tuple(meta[p + "outputs"].split(",")),
                camera=meta.get(p + "camera", "custom"),
                color=meta[p + "color"],
                mean=_floats(meta[p + "mean"]),
                std=_floats(meta[p + "std"]),
                throttle_min=float(meta.get(p + "throttle_min", -1.0)),
                throttle_max=float(meta.get(p + "throttle_max", 1.0)),
                arch=ARCH_ALIASES.get(arch, arch),
                units=meta.get(p + "units", UNITS),
                created_at=meta.get(p + "created_at", ""),
                version=int(meta.get(p + "version", SPEC_VERSION)),
                extra={
                    k[len(p) :]: v
                    for k, v in meta.items()
                    if k.startswith(p) and k[len(p) :] not in known
                },
            )
        except ValueError as err:
            if isinstance(err, UserError):
                raise UserError(f"{source}: bad pilot metadata: {err}") from None
            raise UserError(f"{source}: bad pilot metadata value: {err}") from None

    def check_frame_size(self, width: int, height: int, source: str = "model") -> bool:
        """Whether a ``width`` x ``height`` frame needs resizing first; a size of another aspect
        ratio raises a UserError naming ``source`` and both sizes."""
        if (width, height) == (self.camera_width, self.camera_height):
            return False
        if width * self.camera_height == height * self.camera_width:
            return True
        raise UserError(
            f"{source}: trained on {self.camera_width}x{self.camera_height} px frames "
            f"(camera {self.camera!r}); got {width}x{height} px, another aspect ratio. Use a "
            f"camera of the trained size or aspect ratio, or retrain on this camera"
        )


def pilot_input_u8(bgr: np.ndarray, spec: PilotSpec, source: str = "model") -> np.ndarray:
    """A BGR uint8 camera frame -> the network's uint8 image (input_height, input_width, 3) in
    ``spec.color`` order: resize to the trained size if needed, crop, resize (INTER_AREA)."""
    if not isinstance(bgr, np.ndarray) or bgr.dtype != np.uint8 or bgr.ndim != 3:
        raise UserError(f"{source}: expected an HxWx3 uint8 BGR frame, got "
                        f"{getattr(bgr, 'shape', type(bgr).__name__)}")  # fmt: skip
    h, w = bgr.shape[:2]
    if spec.check_frame_size(w, h, source):
        bgr = cv2.resize(
            bgr, (spec.camera_width, spec.camera_height), interpolation=RESIZE_INTERPOLATION
        )
    roi = bgr[spec.crop_top : spec.crop_bottom]
    if roi.shape[1] != spec.input_width or roi.shape[0] != spec.input_height:
        roi = cv2.resize(
            roi, (spec.input_width, spec.input_height), interpolation=RESIZE_INTERPOLATION
        )
    if spec.color == "rgb":
        return cv2.cvtColor(roi, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(roi)


def normalize_u8(img_u8: np.ndarray, spec: PilotSpec) -> np.ndarray:
    """The network's uint8 image (H, W, 3) -> float32 (3, H, W), ``(v / 255 - mean) / std``."""
    lut = normalize_lut(spec.input_spec)
    out = np.empty((3, spec.input_height, spec.input_width), dtype=np.float32)
    for c, plane in enumerate(cv2.split(img_u8)):
        out[c] = lut[c][plane]
    return out


@dataclass(frozen=True, slots=True)
class PilotOutput:
    """One prediction, normalised [-1, 1] (steering > 0 left). throttle: None for a
    steering-only model. latency_s: wall time of the call (s). valid: False when the network
    produced a non-finite value; the values are then 0 and the caller must stop."""

    steering: float
    throttle: float | None
    latency_s: float
    valid: bool = True


class PilotDriver:
    """A pilot ONNX model with its preprocessing, read from the file's metadata.

    ``camera``: the camera this robot has (a ``edgedrive.camera.CameraSpec``); a size whose
    aspect ratio differs from the trained camera's is refused here, at load time.
    ``threads``: ONNX Runtime intra-op threads. ``selfcheck``: what to do when the file's
    stored reference frames come out differently on this CPU: "raise" (the default:
    :class:`~edgedrive.perception.selfcheck.SelfCheckError`, the pilot must not drive),
    "warn" or "off". A file without reference frames loads with a RuntimeWarning (unless
    "off"). ``self.selfcheck``: the result, None without a check.
    """

    def __init__(
        self,
        model_path: str | Path,
        *,
        camera=None,
        threads: int = 1,
        selfcheck: OnFail = "raise",
    ) -> None:
        self.path = Path(model_path)
        if not self.path.is_file():
            raise UserError(f"{self.path}: model file not found")
        self.session = open_session(self.path, threads=threads, expect="pilot")
        meta = dict(self.session.get_modelmeta().custom_metadata_map)
        self.spec = PilotSpec.from_metadata(meta, source=str(self.path))
        inputs = [i.name for i in self.session.get_inputs()]
        if inputs != [INPUT_NAME]:
            raise UserError(f"{self.path}: expected one input {INPUT_NAME!r}, got {inputs}")
        dims = list(self.session.get_inputs()[0].shape)
        want = [1, 3, self.spec.input_height, self.spec.input_width]
        if len(dims) != 4 or any(
            isinstance(d, int) and d != w for d, w in zip(dims[1:], want[1:], strict=True)
        ):
            raise UserError(
                f"{self.path}: the graph's input is {dims}, its metadata says "
                f"{want} (N, C, H, W): re-export it with `edgedrive export pilot`"
            )
        self._width = len(self.spec.outputs)
        if camera is not None:
            self.spec.check_frame_size(int(camera.width), int(camera.height), str(self.path))
        self.selfcheck: SelfCheckResult | None = check_session(
            self.session, str(self.path), selfcheck
        )
        if self.selfcheck is None and selfcheck != "off":
            warnings.warn(
                f"{self.path}: no self-check reference frames stored (exported before the "
                "self-check, or not by `edgedrive export pilot`), so its outputs on this CPU "
                "are unchecked; re-export it to have them checked at load",
                RuntimeWarning,
                stacklevel=2,
            )

    def preprocess(self, frame: np.ndarray | Image) -> np.ndarray:
        """One frame (BGR uint8 HxWx3, or an Image of any encoding to_bgr reads) -> float32
        (3, H, W) network input."""
        if isinstance(frame, Image):
            bgr = to_bgr(frame.data, frame.encoding, frame.width, frame.height)
        else:
            bgr = frame
        return normalize_u8(pilot_input_u8(bgr, self.spec, str(self.path)), self.spec)

    def _decode(self, row: np.ndarray, latency_s: float) -> PilotOutput:
        if row.shape[-1] != self._width or not np.all(np.isfinite(row)):
            return PilotOutput(0.0, 0.0 if self.spec.has_throttle else None, latency_s, False)
        steering = float(np.clip(row[0], -1.0, 1.0))
        throttle = None
        if self.spec.has_throttle:
            throttle = float(np.clip(row[1], self.spec.throttle_min, self.spec.throttle_max))
        return PilotOutput(steering, throttle, latency_s, True)

    def run(self, x: np.ndarray) -> np.ndarray:
        """Raw network outputs (N, len(outputs)) for preprocessed float32 (N, 3, H, W)."""
        return self.session.run([OUTPUT_NAME], {INPUT_NAME: x.astype(np.float32, copy=False)})[0]

    def predict(self, frame: np.ndarray | Image) -> PilotOutput:
        """Steering (and throttle) for one frame; ``valid`` False on a non-finite output."""
        t0 = time.perf_counter()
        out = self.run(self.preprocess(frame)[None])
        return self._decode(np.asarray(out, dtype=np.float64).reshape(-1), time.perf_counter() - t0)

    def predict_batch(self, frames: Sequence[np.ndarray | Image]) -> list[PilotOutput]:
        """:meth:`predict` for several frames in one network call (latency: the call's / N)."""
        if not frames:
            return []
        t0 = time.perf_counter()
        x = np.stack([self.preprocess(f) for f in frames])
        out = np.asarray(self.run(x), dtype=np.float64).reshape(len(frames), -1)
        dt = (time.perf_counter() - t0) / len(frames)
        return [self._decode(row, dt) for row in out]


def load_if_pilot(model_path: str | Path, threads: int = 1) -> PilotDriver | None:
    """A :class:`PilotDriver` for ``model_path`` without its load-time self-check (for a
    caller that runs it itself, as ``edgedrive check model``) when the file carries pilot
    metadata, else None (a line model, say)."""
    if session_kind(open_session(model_path)) != "pilot":
        return None
    return PilotDriver(model_path, threads=threads, selfcheck="off")
