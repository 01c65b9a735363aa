"""The one definition of network input preprocessing, shared by training, export checks and runtime.

Robot-side code: numpy and OpenCV only, no torch. Training (``edgedrive.learn``) calls
:func:`crop` and :func:`resize_rgb` from here, runs its colour augmentation on the resized uint8 RGB
image, then normalizes with the same mean/std as :func:`normalize`, so a frame seen on the robot
reaches the network exactly as a training frame did.

Pipeline, for one camera frame (960x544 px, or an already-cropped 960x224 px image):

1. :func:`to_bgr` decodes the message encoding (bgr8, rgb8, mono8, nv12, jpeg) to HxWx3 BGR uint8;
2. :func:`crop` keeps rows ``CROP_TOP..CROP_BOTTOM`` (the contract's crop, ``edgedrive.contract``);
3. :func:`resize_rgb` resizes to the model's input (``InputSpec``) with ``cv2.INTER_AREA`` and
   swaps to RGB. INTER_AREA averages the source pixels under each output pixel, so a large
   downscale (960 -> 160 columns) does not alias a thin guide line away;
4. :func:`normalize` scales to [0, 1], subtracts the RGB mean, divides by the RGB std, and returns
   CHW float32.

Labels do not depend on the input size: the network always regresses the contract's normalized
point (``edgedrive.contract.crop_to_norm``), so any ``InputSpec`` keeps the same label convention.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from edgedrive.compat import StrEnum
from edgedrive.config import parse_choice
from edgedrive.contract import (
    CROP_BOTTOM,
    CROP_HEIGHT,
    CROP_TOP,
    CROP_WIDTH,
    FRAME_HEIGHT,
    FRAME_WIDTH,
    IMAGENET_MEAN,
    IMAGENET_STD,
    LINE_INPUT_SIZE,
)
from edgedrive.errors import UserError

#: The one interpolation used to resize the crop to the network input (see module docstring).
RESIZE_INTERPOLATION: int = cv2.INTER_AREA


class Encoding(StrEnum):
    """Image encodings accepted by :func:`to_bgr` (ROS ``sensor_msgs`` names, plus ``jpeg``)."""

    BGR8 = "bgr8"
    RGB8 = "rgb8"
    MONO8 = "mono8"
    NV12 = "nv12"
    JPEG = "jpeg"

    @classmethod
    def parse(cls, value: str | Encoding) -> Encoding:
        """Parse an encoding name; an unknown one raises ValueError listing the allowed names."""
        return parse_choice(cls, value, "image encoding", fold_case=True)


@dataclass(frozen=True)
class InputSpec:
    """A network input: width x height in px, RGB mean and std (on [0, 1] values, RGB order)."""

    width: int
    height: int
    mean: tuple = IMAGENET_MEAN
    std: tuple = IMAGENET_STD

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(
                f"InputSpec: width and height must be > 0 px, got {self.width}x{self.height}"
            )
        if len(self.mean) != 3 or len(self.std) != 3:
            raise ValueError("InputSpec: mean and std must have 3 values (R, G, B)")
        if any(s <= 0 for s in self.std):
            raise ValueError(f"InputSpec: std must be > 0, got {self.std}")

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """The NCHW input tensor shape for batch 1."""
        return (1, 3, self.height, self.width)

    def to_metadata(self) -> dict[str, str]:
        """String key/values to store in a model file (ONNX metadata_props, checkpoints)."""
        return {
            "edgedrive.input_width": str(self.width),
            "edgedrive.input_height": str(self.height),
            "edgedrive.input_mean": " ".join(repr(float(m)) for m in self.mean),
            "edgedrive.input_std": " ".join(repr(float(s)) for s in self.std),
            "edgedrive.input_color": "rgb",
            "edgedrive.input_resize": "cv2.INTER_AREA",
        }

    @classmethod
    def from_metadata(cls, meta: Mapping[str, str]) -> InputSpec:
        """Inverse of :meth:`to_metadata` (e.g. ``session.get_modelmeta().custom_metadata_map``)."""
        try:
            return cls(
                width=int(meta["edgedrive.input_width"]),
                height=int(meta["edgedrive.input_height"]),
                mean=tuple(float(v) for v in meta["edgedrive.input_mean"].split()),
                std=tuple(float(v) for v in meta["edgedrive.input_std"].split()),
            )
        except KeyError as err:
            raise UserError(
                f"model metadata has no {err.args[0]!r}; not an edgedrive model?"
            ) from None


#: The ResNet18 line model's input: the 960x224 crop squashed to 224x224.
RESNET18_224_SPEC = InputSpec(LINE_INPUT_SIZE, LINE_INPUT_SIZE)
SEED_SPEC = RESNET18_224_SPEC  # the older name
#: The fast default: 160x64 keeps 6 frame px per input column (the accuracy target is 19.2 px)
#: at 1/5 of the 224x224 input's pixels; docs/models.md has the measurements.
FAST_SPEC = InputSpec(160, 64)

SPECS: dict[str, InputSpec] = {"resnet18_224": RESNET18_224_SPEC, "fast": FAST_SPEC}
#: Older spec names, still accepted (models on disk may name their spec "seed").
SPEC_ALIASES: dict[str, str] = {"seed": "resnet18_224"}


def get_spec(name: str) -> InputSpec:
    """Look up a named input spec (``resnet18_224``, ``fast``, or an alias in
    :data:`SPEC_ALIASES`); an unknown name lists the known ones."""
    try:
        return SPECS[SPEC_ALIASES.get(name, name)]
    except KeyError:
        raise UserError(f"unknown input spec {name!r}; known: {', '.join(sorted(SPECS))}") from None


def _require_u8(data: np.ndarray, what: str) -> np.ndarray:
    if not isinstance(data, np.ndarray):
        raise TypeError(f"{what}: expected a numpy array, got {type(data).__name__}")
    if data.dtype != np.uint8:
        raise ValueError(f"{what}: expected dtype uint8, got {data.dtype}")
    return data


def to_bgr(
    data: np.ndarray,
    encoding: str | Encoding,
    width: int | None = None,
    height: int | None = None,
) -> np.ndarray:
    """Decode an image buffer to an HxWx3 BGR uint8 array.

    ``bgr8``/``rgb8``: HxWx3; ``mono8``: HxW (or HxWx1); ``nv12``: a (H*3/2, W) array, or a flat
    buffer with ``width``/``height`` in px; ``jpeg``: 1-D uint8 encoded bytes.
    """
    enc = Encoding.parse(encoding)
    data = _require_u8(np.asarray(data) if not isinstance(data, np.ndarray) else data, enc.value)
    if enc is Encoding.JPEG:
        out = cv2.imdecode(data.reshape(-1), cv2.IMREAD_COLOR)
        if out is None:
            raise ValueError("jpeg: the buffer could not be decoded as an image")
        return out
    if enc is Encoding.NV12:
        if data.ndim == 1:
            if width is None or height is None:
                raise ValueError("nv12: a flat buffer needs width and height (px)")
            if data.size != width * height * 3 // 2:
                raise ValueError(
                    f"nv12: a {width}x{height} frame needs {width * height * 3 // 2} bytes, "
                    f"got {data.size}"
                )
            data = data.reshape(height * 3 // 2, width)
        if data.ndim != 2 or data.shape[0] % 3 != 0 or data.shape[1] % 2 != 0:
            raise ValueError(
                f"nv12: expected a (H*3/2, W) array with even H and W, got {data.shape}"
            )
        return cv2.cvtColor(data, cv2.COLOR_YUV2BGR_NV12)
    if enc is Encoding.MONO8:
        if data.ndim == 3 and data.shape[2] == 1:
            data = data[:, :, 0]
        if data.ndim != 2:
            raise ValueError(f"mono8: expected an HxW array, got shape {data.shape}")
        return cv2.cvtColor(data, cv2.COLOR_GRAY2BGR)
    if data.ndim != 3 or data.shape[2] != 3:
        raise ValueError(f"{enc.value}: expected an HxWx3 array, got shape {data.shape}")
    if enc is Encoding.RGB8:
        return cv2.cvtColor(data, cv2.COLOR_RGB2BGR)
    return data


def bgr_to_nv12(bgr: np.ndarray) -> np.ndarray:
    """Encode HxWx3 BGR uint8 (even H, W) as NV12: a (H*3/2, W) uint8 array (Y plane, then UV)."""
    _require_u8(bgr, "bgr_to_nv12")
    h, w = bgr.shape[:2]
    if h % 2 or w % 2:
        raise ValueError(f"bgr_to_nv12: width and height must be even, got {w}x{h}")
    i420 = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)  # Y, then U plane, then V plane
    y = i420[:h]
    u = i420[h : h + h // 4].reshape(-1)
    v = i420[h + h // 4 :].reshape(-1)
    uv = np.empty(u.size * 2, dtype=np.uint8)
    uv[0::2] = u
    uv[1::2] = v
    return np.concatenate([y.reshape(-1), uv]).reshape(h * 3 // 2, w)


def crop(bgr: np.ndarray) -> np.ndarray:
    """The contract crop: rows CROP_TOP..CROP_BOTTOM of a 960x544 frame -> 960x224.

    A 960x224 image (already cropped, as stored in line datasets) passes through unchanged.
    """
    h, w = bgr.shape[:2]
    if (w, h) == (CROP_WIDTH, CROP_HEIGHT):
        return bgr
    if (w, h) == (FRAME_WIDTH, FRAME_HEIGHT):
        return bgr[CROP_TOP:CROP_BOTTOM]
    raise ValueError(
        f"crop: expected a {FRAME_WIDTH}x{FRAME_HEIGHT} camera frame or a {CROP_WIDTH}x{CROP_HEIGHT} "
        f"crop, got {w}x{h} (width x height, px)"
    )


def _resize(crop_bgr: np.ndarray, spec: InputSpec) -> np.ndarray:
    """A BGR uint8 crop resized to ``spec`` with :data:`RESIZE_INTERPOLATION` (still BGR)."""
    _require_u8(crop_bgr, "resize_rgb")
    if crop_bgr.shape[1] == spec.width and crop_bgr.shape[0] == spec.height:
        return crop_bgr
    return cv2.resize(crop_bgr, (spec.width, spec.height), interpolation=RESIZE_INTERPOLATION)


def resize_rgb(crop_bgr: np.ndarray, spec: InputSpec) -> np.ndarray:
    """Resize a BGR crop to ``spec`` (cv2.INTER_AREA) and return HxWx3 uint8 RGB."""
    return cv2.cvtColor(_resize(crop_bgr, spec), cv2.COLOR_BGR2RGB)


def normalize_lut(spec: InputSpec) -> np.ndarray:
    """The per-channel table uint8 -> float32 that :func:`normalize` applies: (3, 256), RGB rows.

    ``lut[c, v] = (float32(v) / 255 - mean[c]) / std[c]``, evaluated in float32 in that order,
    so a lookup returns bit for bit what the arithmetic (and training's torch version of it)
    gives; a lookup costs a memory read per pixel instead of a convert, a divide, a subtract
    and a divide over full-image temporaries. Read-only: it is shared between callers.
    """
    return _normalize_lut(tuple(spec.mean), tuple(spec.std))


@lru_cache(maxsize=16)
def _normalize_lut(mean_rgb: tuple, std_rgb: tuple) -> np.ndarray:
    # Keyed on plain tuples: an InputSpec built with lists is not hashable.
    v = np.arange(256, dtype=np.float32)
    mean = np.asarray(mean_rgb, dtype=np.float32).reshape(3, 1)
    std = np.asarray(std_rgb, dtype=np.float32).reshape(3, 1)
    lut = (v[None, :] / np.float32(255.0) - mean) / std
    lut.setflags(write=False)
    return lut


def _lut_planes(img_u8: np.ndarray, lut: np.ndarray, out_chw: np.ndarray, order: tuple) -> None:
    """Look up each channel of an HxWx3 uint8 image into the (3, H, W) float32 ``out_chw``.

    ``order[c]``: the image channel that becomes output channel c (RGB); (2, 1, 0) reads a BGR
    image, which saves the colour swap.
    """
    planes = cv2.split(img_u8)
    for c in range(3):
        dst = out_chw[c]
        # cv2.LUT with a float32 table writes float32 straight into the output plane; OpenCV
        # silently allocates a new array instead when dst does not fit, so check it was used.
        if cv2.LUT(planes[order[c]], lut[c], dst=dst) is not dst:
            raise RuntimeError("normalize: cv2.LUT did not write into the output plane")


def normalize(rgb_u8: np.ndarray, spec: InputSpec) -> np.ndarray:
    """HxWx3 uint8 RGB -> float32 (3, H, W): ``(v / 255 - mean) / std`` per channel.

    Computed through :func:`normalize_lut`, which is bit-identical to the arithmetic.
    """
    _require_u8(rgb_u8, "normalize")
    if rgb_u8.shape != (spec.height, spec.width, 3):
        raise ValueError(
            f"normalize: expected a {spec.height}x{spec.width}x3 RGB image, got {rgb_u8.shape}"
        )
    out = np.empty((3, spec.height, spec.width), dtype=np.float32)
    _lut_planes(rgb_u8, normalize_lut(spec), out, (0, 1, 2))
    return out


def frame_to_rgb(
    data: np.ndarray,
    encoding: str | Encoding,
    spec: InputSpec,
    width: int | None = None,
    height: int | None = None,
) -> np.ndarray:
    """Decode, crop and resize a frame: the uint8 RGB image training augments (HxWx3)."""
    return resize_rgb(crop(to_bgr(data, encoding, width, height)), spec)


def preprocess(
    data: np.ndarray,
    encoding: str | Encoding,
    spec: InputSpec,
    width: int | None = None,
    height: int | None = None,
) -> np.ndarray:
    """One frame to the network input: float32 (1, 3, H, W).

    Equal, bit for bit, to ``normalize(frame_to_rgb(...), spec)[None]``, without its
    intermediates: the BGR resize output is looked up channel by channel (B, G, R planes to
    the R, G, B rows of :func:`normalize_lut`) straight into the result, so the colour swap
    and the float temporaries disappear.
    """
    out = np.empty((1, 3, spec.height, spec.width), dtype=np.float32)
    bgr = crop(to_bgr(data, encoding, width, height))
    _lut_planes(_resize(bgr, spec), normalize_lut(spec), out[0], (2, 1, 0))
    return out


def preprocess_batch(
    frames: Iterable[np.ndarray], encoding: str | Encoding, spec: InputSpec
) -> np.ndarray:
    """Several frames of one encoding to float32 (N, 3, H, W)."""
    out = [normalize(frame_to_rgb(f, encoding, spec), spec) for f in frames]
    if not out:
        return np.empty((0, 3, spec.height, spec.width), dtype=np.float32)
    return np.stack(out)


def normalize_batch(rgb_u8: np.ndarray, spec: InputSpec) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB -> float32 (N, 3, H, W); the batch form of :func:`normalize`."""
    _require_u8(rgb_u8, "normalize_batch")
    if rgb_u8.ndim != 4 or rgb_u8.shape[1:] != (spec.height, spec.width, 3):
        raise ValueError(
            f"normalize_batch: expected (N, {spec.height}, {spec.width}, 3), got {rgb_u8.shape}"
        )
    out = np.empty((rgb_u8.shape[0], 3, spec.height, spec.width), dtype=np.float32)
    lut = normalize_lut(spec)
    for img, o in zip(rgb_u8, out, strict=True):
        _lut_planes(img, lut, o, (0, 1, 2))
    return out
