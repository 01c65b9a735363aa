"""glibc's allocator and camera frames: frame-sized buffers stay in the heap.

A raw frame (960x544 bgr8, 1.5 MB) that crosses from one process to another passes through
several buffers of its size on each side: the C message, the serialized one, Fast DDS's sample,
the Python message. glibc serves an allocation of 128 KB or more with its own ``mmap`` and gives
it back with ``munmap`` on free, so each of those buffers is fresh pages: a page fault and a
page of zeroing for every 4 KB, and a TLB shootdown for every free, which together cost a raw
frame most of its time between processes (docs/ros.md, "Frame buffers").

:func:`keep_frame_buffers_in_heap` raises glibc's mmap threshold to
:data:`MMAP_THRESHOLD_BYTES` and its trim threshold to :data:`TRIM_THRESHOLD_BYTES` with
``mallopt``, in this process only, unless the user chose glibc's malloc settings themselves
(``GLIBC_TUNABLES`` with ``glibc.malloc.*``, or the ``MALLOC_*_`` variables). The price is
memory a process freed and keeps for its next frames (up to the trim threshold per arena).
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Mapping

#: Allocations below this come from the heap, not their own mmap: a 1920x1080 bgr8 frame
#: (6.2 MB) and its copies fit. glibc's ceiling for the setting is 32 MB on 64-bit.
MMAP_THRESHOLD_BYTES = 16 * 1024 * 1024
#: Free memory at the top of a heap kept for reuse before glibc returns it to the system.
TRIM_THRESHOLD_BYTES = 64 * 1024 * 1024
#: ``mallopt`` parameters (glibc's malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: glibc's own variables for the same settings: set by the user, they win.
USER_MALLOC_VARS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_")


def glibc_version() -> str | None:
    """``glibc 2.36`` where this process runs on glibc, else None (musl, macOS)."""
    try:
        return os.confstr("CS_GNU_LIBC_VERSION")
    except (ValueError, OSError, AttributeError):
        return None


def user_malloc_settings(env: Mapping[str, str]) -> list[str]:
    """The glibc malloc settings the user made in ``env``, as ``NAME=value`` strings."""
    said = [f"{v}={env[v]}" for v in USER_MALLOC_VARS if env.get(v)]
    tunables = [
        t for t in env.get("GLIBC_TUNABLES", "").split(":") if t.startswith("glibc.malloc.")
    ]
    if tunables:
        said.append(f"GLIBC_TUNABLES={':'.join(tunables)}")
    return said


def keep_frame_buffers_in_heap(env: Mapping[str, str] | None = None) -> str:
    """Set glibc's mmap and trim thresholds for frames in this process; say what is in force.

    Returns the line to print. Nothing is changed under another C library, or when the user
    set glibc's malloc settings (``env``, default ``os.environ``).
    """
    env = os.environ if env is None else env
    user = user_malloc_settings(env)
    if user:
        return f"memory: the user's malloc settings ({', '.join(user)})"
    version = glibc_version()
    if version is None:
        return "memory: not glibc; frame buffers are left to this C library's allocator"
    libc = ctypes.CDLL(None)
    done = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
    done = libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1 and done
    if not done:
        return f"memory: {version} refused mallopt; frame buffers are mmapped one by one"
    return (
        f"memory: buffers under {MMAP_THRESHOLD_BYTES >> 20} MB (camera frames) come from the "
        f"heap and up to {TRIM_THRESHOLD_BYTES >> 20} MB freed stays for reuse (mallopt; "
        "docs/ros.md, 'Frame buffers'); set GLIBC_TUNABLES=glibc.malloc.mmap_threshold=... "
        "to choose"
    )
