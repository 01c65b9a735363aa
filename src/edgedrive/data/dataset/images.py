"""Reading image files: header sizes, full decodes and the pixel limit (decompression bombs)."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import cv2
import numpy as np
from PIL import Image as PILImage

from edgedrive.data.dataset.schema import ImageFileError

# The most pixels an image may declare: 8K video is 33 MP; a 200-byte PNG can declare 900 MP
# (a decompression bomb: gigabytes when decoded), so the header is checked before decoding.
MAX_IMAGE_PIXELS = 50_000_000


def _check_pixels(p: Path, width: int, height: int) -> None:
    if width * height > MAX_IMAGE_PIXELS:
        raise ImageFileError(
            p,
            "image_too_large",
            f"declares {width}x{height} px, more than the {MAX_IMAGE_PIXELS} px edgedrive "
            "decodes (a decompression bomb, or not a camera frame)",
        )


def _open_pil(p: Path | io.BytesIO, name: Path) -> PILImage.Image:
    """PIL's ``Image.open`` (reads the header only), with the pixel limit checked."""
    try:
        with warnings.catch_warnings():
            # Our own, lower limit applies below; PIL's warning would only be noise.
            warnings.simplefilter("ignore", PILImage.DecompressionBombWarning)
            im = PILImage.open(p)
    except PILImage.DecompressionBombError as err:
        raise ImageFileError(name, "image_too_large", str(err)) from None
    except (OSError, SyntaxError, ValueError) as err:  # header unreadable: not an image
        raise ImageFileError(name, "corrupt_image", str(err) or type(err).__name__) from None
    try:
        _check_pixels(name, int(im.width), int(im.height))
    except ImageFileError:
        im.close()
        raise
    return im


def image_header_size(path: str | Path) -> tuple[int, int]:
    """The (width, height) px an image file's header declares, without decoding the pixels.

    Raises :class:`ImageFileError` (``missing_image``, ``corrupt_image``, ``image_too_large``).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageFileError(p, "missing_image", "file not found")
    with _open_pil(p, p) as im:
        return int(im.width), int(im.height)


def probe_image(path: str | Path) -> tuple[int, int]:
    """Fully decode an image file and return its (width, height) in px.

    Raises :class:`ImageFileError` with reason ``missing_image``, ``corrupt_image``,
    ``truncated_image`` or ``image_too_large`` (over :data:`MAX_IMAGE_PIXELS`, checked from the
    header before decoding). PIL is used because it refuses truncated JPEGs (OpenCV decodes
    them with a grey tail and only a warning).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageFileError(p, "missing_image", "file not found")
    im = _open_pil(p, p)
    try:
        with im:
            im.load()
            return int(im.width), int(im.height)
    except OSError as err:
        msg = str(err)
        reason = "truncated_image" if "truncated" in msg.lower() else "corrupt_image"
        raise ImageFileError(p, reason, msg) from None
    except (SyntaxError, ValueError) as err:  # PIL raises these for some malformed streams
        raise ImageFileError(p, "corrupt_image", str(err)) from None


def read_image_bgr(path: str | Path) -> np.ndarray:
    """Read an image as BGR uint8 HxWx3 with OpenCV; raises :class:`ImageFileError`.

    The header's size is checked against :data:`MAX_IMAGE_PIXELS` before decoding (OpenCV's
    own limit is 2^30 px, gigabytes of memory).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageFileError(p, "missing_image", "file not found")
    data = np.fromfile(p, dtype=np.uint8)
    if data.size:
        _open_pil(io.BytesIO(data.tobytes()), p).close()
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise ImageFileError(p, "corrupt_image", "OpenCV could not decode it")
    return img


def _as_bgr(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError(
            f"image must be a uint8 numpy array (got {getattr(image, 'dtype', type(image))})"
        )
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3)):
        return image
    raise ValueError(f"image must be HxW or HxWx3 (BGR), got shape {image.shape}")
