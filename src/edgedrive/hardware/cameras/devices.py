"""V4L2 devices and what they can capture, read with the kernel's own ioctls.

A few ioctls from ``linux/videodev2.h``, packed with :mod:`struct` and sent with
:func:`fcntl.ioctl`: ``VIDIOC_QUERYCAP`` (driver, card, capabilities), ``VIDIOC_ENUM_FMT``
(pixel formats), ``VIDIOC_ENUM_FRAMESIZES`` (sizes per format) and
``VIDIOC_ENUM_FRAMEINTERVALS`` (rates per size). Each enumeration runs until the driver
answers EINVAL. No library: the layouts are fixed by the kernel ABI (the ``_IOC`` numbers
below are those of x86, ARM and ARM64; the V4L2 structs have no pointers, so they are the same
on 32 and 64 bits). ``ioctl`` can be replaced (tests hand in a fake that answers as a UVC
camera's driver does).
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


def _ioc(direction: int, nr: int, size: int) -> int:
    return (direction << 30) | (size << 16) | (ord("V") << 8) | nr


_READ, _READWRITE = 2, 3
CAPABILITY = struct.Struct("=16s32s32sIII12x")  # struct v4l2_capability, 104 bytes
FMTDESC = struct.Struct("=III32sII12x")  # struct v4l2_fmtdesc, 64 bytes
FRMSIZE = struct.Struct("=III6I8x")  # struct v4l2_frmsizeenum, 44 bytes
FRMIVAL = struct.Struct("=IIIII6I8x")  # struct v4l2_frmivalenum, 52 bytes
VIDIOC_QUERYCAP = _ioc(_READ, 0, CAPABILITY.size)
VIDIOC_ENUM_FMT = _ioc(_READWRITE, 2, FMTDESC.size)
VIDIOC_ENUM_FRAMESIZES = _ioc(_READWRITE, 74, FRMSIZE.size)
VIDIOC_ENUM_FRAMEINTERVALS = _ioc(_READWRITE, 75, FRMIVAL.size)

BUF_TYPE_VIDEO_CAPTURE = 1
CAP_VIDEO_CAPTURE = 0x00000001
CAP_DEVICE_CAPS = 0x80000000
FRMSIZE_DISCRETE, FRMSIZE_CONTINUOUS, FRMSIZE_STEPWISE = 1, 2, 3
FRMIVAL_DISCRETE = 1
MAX_ENTRIES = 256  # a driver that never answers EINVAL is not enumerated for ever

Ioctl = Callable[[int, int, bytearray], Any]


def _text(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


def fourcc_of(code: int) -> str:
    return "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4)).rstrip()


@dataclass
class FrameSize:
    """One size (px) and the rates (Hz) the driver offers at it; ``stepwise`` gives a range."""

    width: int
    height: int
    fps: list[float] = field(default_factory=list)
    stepwise: str = ""  # "min..max step" text of a continuous/stepwise size range

    def text(self) -> str:
        rates = ", ".join(f"{r:g}" for r in self.fps) or "rates not listed"
        size = self.stepwise or f"{self.width}x{self.height}"
        return f"{size} @ {rates} fps"


@dataclass
class PixelFormat:
    fourcc: str
    description: str
    compressed: bool
    sizes: list[FrameSize] = field(default_factory=list)


@dataclass
class Device:
    """A V4L2 device node and what it captures (``capture``: false for metadata nodes)."""

    path: str
    driver: str = ""
    card: str = ""
    bus: str = ""
    capture: bool = False
    formats: list[PixelFormat] = field(default_factory=list)
    error: str = ""


def _enum(ioctl: Ioctl, fd: int, request: int, layout: struct.Struct, *head: int) -> list[tuple]:
    """Every entry of one V4L2 enumeration (index 0, 1, ... until EINVAL)."""
    out = []
    for index in range(MAX_ENTRIES):
        # Every one of these structs starts with u32 index and the u32 keys that are asked
        # about (buffer type; pixel format; pixel format, width, height); the rest is zero.
        buf = bytearray(layout.size)
        struct.pack_into(f"={1 + len(head)}I", buf, 0, index, *head)
        try:
            ioctl(fd, request, buf)
        except OSError as err:
            if err.errno == errno.EINVAL:
                break
            raise
        out.append(layout.unpack_from(buf))
    return out


def _rates(ioctl: Ioctl, fd: int, fourcc: int, w: int, h: int) -> list[float]:
    rates = []
    for entry in _enum(ioctl, fd, VIDIOC_ENUM_FRAMEINTERVALS, FRMIVAL, fourcc, w, h):
        kind, num, den = entry[4], entry[5], entry[6]
        if kind == FRMIVAL_DISCRETE and num:
            rates.append(round(den / num, 3))
        elif num:  # continuous or stepwise: min..max interval
            rates.append(round(den / num, 3))
            break
    return rates


def _open(path: str) -> int:
    return os.open(path, os.O_RDWR | os.O_NONBLOCK)


def query(
    path: str,
    ioctl: Ioctl = fcntl.ioctl,
    opener: Callable[[str], int] = _open,
    closer: Callable[[int], None] = os.close,
) -> Device:
    """What the device at ``path`` is and captures; ``error`` says why not when it cannot be
    read (busy devices answer these ioctls all the same)."""
    dev = Device(path=path)
    try:
        fd = opener(path)
    except OSError as err:
        dev.error = f"cannot open: {err.strerror}"
        return dev
    try:
        buf = bytearray(CAPABILITY.size)
        ioctl(fd, VIDIOC_QUERYCAP, buf)
        driver, card, bus, _version, caps, device_caps = CAPABILITY.unpack_from(buf)
        dev.driver, dev.card, dev.bus = _text(driver), _text(card), _text(bus)
        own = device_caps if caps & CAP_DEVICE_CAPS else caps
        dev.capture = bool(own & CAP_VIDEO_CAPTURE)
        if not dev.capture:
            return dev
        for entry in _enum(ioctl, fd, VIDIOC_ENUM_FMT, FMTDESC, BUF_TYPE_VIDEO_CAPTURE):
            _i, _t, flags, desc, pixfmt = entry[:5]
            fmt = PixelFormat(fourcc_of(pixfmt), _text(desc), bool(flags & 1))
            for s in _enum(ioctl, fd, VIDIOC_ENUM_FRAMESIZES, FRMSIZE, pixfmt):
                kind, v = s[2], s[3:]
                if kind == FRMSIZE_DISCRETE:
                    w, h = v[0], v[1]
                    fmt.sizes.append(FrameSize(w, h, _rates(ioctl, fd, pixfmt, w, h)))
                else:  # min_w, max_w, step_w, min_h, max_h, step_h
                    text = f"{v[0]}x{v[3]}..{v[1]}x{v[4]} step {v[2]}x{v[5]}"
                    rates = _rates(ioctl, fd, pixfmt, v[1], v[4])
                    fmt.sizes.append(FrameSize(v[1], v[4], rates, stepwise=text))
                    break
            dev.formats.append(fmt)
    except OSError as err:
        dev.error = f"ioctl failed: {err.strerror or err}"
    finally:
        closer(fd)
    return dev


def device_paths(root: str | Path = "/dev") -> list[str]:
    """The ``videoN`` nodes under ``root``, by number."""
    found = [p for p in Path(root).glob("video*") if re.fullmatch(r"video\d+", p.name)]
    return [str(p) for p in sorted(found, key=lambda p: int(p.name[5:]))]


def list_devices(root: str | Path = "/dev", **kw: Any) -> list[Device]:
    """Every V4L2 device node under ``root`` with what it captures (``kw``: :func:`query`'s
    ``ioctl``, ``opener`` and ``closer``)."""
    return [query(p, **kw) for p in device_paths(root)]


def describe(devices: list[Device]) -> list[str]:
    """Lines for ``edgedrive camera list``."""
    if not devices:
        return [
            "no V4L2 devices found (no /dev/video* nodes: is a camera plugged in, and is "
            "its driver loaded? a CSI camera on a Pi is `picamera2`)"
        ]
    lines = []
    for d in devices:
        head = f"{d.path}: {d.card or '?'} ({d.driver or '?'}{', ' + d.bus if d.bus else ''})"
        if d.error:
            lines.append(f"{head}: {d.error}")
            continue
        if not d.capture:
            lines.append(f"{head}: not a capture device (metadata or output node)")
            continue
        lines.append(head)
        for f in d.formats:
            kind = "compressed" if f.compressed else "raw"
            lines.append(f"  {f.fourcc} ({f.description}, {kind})")
            lines += [f"    {s.text()}" for s in f.sizes]
    return lines
