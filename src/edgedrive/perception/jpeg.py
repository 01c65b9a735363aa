"""JPEG frames decoded straight to a smaller size (libjpeg's DCT scaling), for small models.

A model whose camera is 160x120 px fed 640x480 JPEG frames need not decode every pixel and
then average them away: libjpeg can run the inverse DCT at 1/2, 1/4 or 1/8 of the size
(OpenCV's ``IMREAD_REDUCED_*`` flags), which is close to the 2x2, 4x4 or 8x8 box average that
an INTER_AREA resize by the same integer factor computes. :func:`reduction_for` picks the
largest factor that still gives at least the wanted size (px), never an upsampling; a frame
whose size the factor does not divide is decoded in full.

:func:`encoded_size` reads a JPEG's or PNG's size from its header, and
:func:`check_frame_size` refuses a frame larger than a node expects, before any pixel is
decoded: a 629-byte JPEG whose header says 16000x16000 px would otherwise make OpenCV
allocate 768 MB. Robot-side: numpy and OpenCV only.
"""

from __future__ import annotations

import cv2
import numpy as np

from edgedrive.errors import UserError

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: Factor -> (colour flag, greyscale flag) of OpenCV's reduced decodes.
REDUCED_FLAGS = {
    2: (cv2.IMREAD_REDUCED_COLOR_2, cv2.IMREAD_REDUCED_GRAYSCALE_2),
    4: (cv2.IMREAD_REDUCED_COLOR_4, cv2.IMREAD_REDUCED_GRAYSCALE_4),
    8: (cv2.IMREAD_REDUCED_COLOR_8, cv2.IMREAD_REDUCED_GRAYSCALE_8),
}
# Start-of-frame markers of baseline, extended, progressive and lossless Huffman JPEG.
_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3})
# Markers without a length field (TEM, RSTn); everything else carries one.
_NO_LENGTH = frozenset({0x01, *range(0xD0, 0xD8)})


def jpeg_size(data: bytes | bytearray | memoryview) -> tuple[int, int] | None:
    """(width, height) in px from a JPEG's start-of-frame header, or None when ``data`` is
    not a JPEG this can read (PNG, truncated, arithmetic-coded). Reads headers only."""
    buf = memoryview(data).cast("B") if not isinstance(data, bytes) else data
    n = len(buf)
    if n < 4 or buf[0] != 0xFF or buf[1] != 0xD8:
        return None
    i = 2
    while i + 4 <= n:
        if buf[i] != 0xFF:
            return None
        marker = buf[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _NO_LENGTH:
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            return None
        length = (buf[i + 2] << 8) | buf[i + 3]
        if marker in _SOF:
            if i + 9 > n:
                return None
            height = (buf[i + 5] << 8) | buf[i + 6]
            width = (buf[i + 7] << 8) | buf[i + 8]
            return (width, height) if width and height else None
        i += 2 + length
    return None


def png_size(data: bytes | bytearray | memoryview) -> tuple[int, int] | None:
    """(width, height) in px from a PNG's IHDR chunk, or None when ``data`` is not a PNG."""
    head = bytes(memoryview(data).cast("B")[:24])
    if len(head) < 24 or head[:8] != _PNG_MAGIC or head[12:16] != b"IHDR":
        return None
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return (width, height) if width and height else None


def encoded_size(data: bytes | bytearray | memoryview | np.ndarray) -> tuple[int, int] | None:
    """(width, height) in px of an encoded JPEG or PNG frame from its header, or None."""
    if isinstance(data, np.ndarray):
        data = np.ascontiguousarray(data, dtype=np.uint8).data
    return jpeg_size(data) or png_size(data)


class FrameTooLarge(UserError):
    """A frame wider or taller than the reader expects (see :func:`check_frame_size`)."""


def check_frame_size(size: tuple[int, int], max_size: tuple[int, int], what: str) -> None:
    """FrameTooLarge when ``size`` (w, h px) is wider or taller than ``max_size`` (w, h px)."""
    w, h = size
    if w <= 0 or h <= 0 or w > max_size[0] or h > max_size[1]:
        raise FrameTooLarge(
            f"{what} of {w}x{h} px: expected at most {max_size[0]}x{max_size[1]} px "
            "(width x height)"
        )


def reduction_for(size: tuple[int, int], wanted: tuple[int, int]) -> int:
    """The largest factor of 8, 4, 2 that divides both sides of ``size`` (w, h px) and keeps
    them at least ``wanted`` (w, h px); 1 when none does."""
    w, h = size
    for k in (8, 4, 2):
        if w % k == 0 and h % k == 0 and w // k >= wanted[0] and h // k >= wanted[1]:
            return k
    return 1


def decode_reduced(data: bytes | np.ndarray, factor: int, grey: bool = False) -> np.ndarray | None:
    """``data`` (JPEG or PNG bytes, or a uint8 array of them) decoded at 1/``factor`` of its
    size (1: full size), BGR uint8 (or greyscale with ``grey``); None when OpenCV cannot
    decode it."""
    if factor == 1:
        flag = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    elif factor in REDUCED_FLAGS:
        flag = REDUCED_FLAGS[factor][1 if grey else 0]
    else:
        raise ValueError(f"reduction factor must be 1, 2, 4 or 8, got {factor}")
    buf = data if isinstance(data, np.ndarray) else np.frombuffer(data, dtype=np.uint8)
    return cv2.imdecode(buf, flag)
