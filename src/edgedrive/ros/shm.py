"""Fast DDS shared-memory segments left behind by processes that died.

Each Fast DDS participant with the shared-memory transport maps a segment
``/dev/shm/fastrtps_<16 hex>`` (edgedrive's profile makes it ``context.SHM_SEGMENT_BYTES``, 64 MB)
and holds an exclusive ``flock`` on its ``..._el`` file while it lives. A clean exit removes
both; a process that is killed (SIGKILL, SIGTERM without a handler, a crash, the OOM killer)
leaves them, and nothing in Fast DDS removes them: they stay in RAM (``/dev/shm`` is tmpfs)
until the machine reboots. A robot whose node is restarted after crashes fills its memory
64 MB at a time. :func:`remove_stale_segments` removes the segments whose lock nobody holds,
the rule of Fast DDS's own ``fastdds shm clean``. Port files (``fastrtps_port*``, about
0.5 MB each, reused by the next participant on the same port) are left alone.
"""

from __future__ import annotations

import fcntl
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

SHM_DIR = Path("/dev/shm")
#: A lock file younger than this may belong to a participant between creating and locking it.
MIN_AGE_S = 10.0
_LOCK_NAME = re.compile(r"^fastrtps_[0-9a-f]{16}_el$")


@dataclass
class StaleSegments:
    """What :func:`remove_stale_segments` found: segments removed, their size (bytes), and
    stale ones it could not remove (``failed``: name and why), e.g. another user's."""

    removed: int = 0
    size_bytes: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)

    def message(self) -> str | None:
        """One line for the user, or None when there was nothing to say."""
        parts = []
        if self.removed:
            parts.append(
                f"removed {self.removed} stale Fast DDS shared-memory segment"
                f"{'s' if self.removed != 1 else ''} ({self.size_bytes / 2**20:.0f} MB of RAM) "
                "left in /dev/shm by processes that were killed"
            )
        if self.failed:
            name, why = self.failed[0]
            parts.append(
                f"could not remove {len(self.failed)} stale segment"
                f"{'s' if len(self.failed) != 1 else ''} (first: {name}: {why}); "
                "`fastdds shm clean` as their owner removes them"
            )
        return "; ".join(parts) or None


def _held(lock: Path) -> bool:
    """Whether a live process holds ``lock`` (an exclusive flock, as Fast DDS takes it)."""
    fd = os.open(lock, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing drops the lock this check took
    return False


def remove_stale_segments(
    directory: Path = SHM_DIR, min_age_s: float = MIN_AGE_S, now: float | None = None
) -> StaleSegments:
    """Remove each Fast DDS segment in ``directory`` whose ``_el`` lock no process holds and
    that is older than ``min_age_s`` (s); segments in use are never touched."""
    found = StaleSegments()
    try:
        names = os.listdir(directory)
    except OSError:  # no /dev/shm (not Linux), or unreadable: nothing of ours to tidy
        return found
    now = time.time() if now is None else now
    for name in names:
        if not _LOCK_NAME.match(name):
            continue
        lock = directory / name
        segment = directory / name.removesuffix("_el")
        try:
            if now - lock.stat().st_mtime < min_age_s or _held(lock):
                continue
        except OSError:  # tidied by another process meanwhile, or another user's lock file:
            continue  # not ours to judge
        try:
            size = segment.stat().st_size if segment.exists() else 0
            segment.unlink(missing_ok=True)
            lock.unlink(missing_ok=True)
        except FileNotFoundError:  # another process tidied it first
            continue
        except OSError as err:  # stale, but in a /dev/shm shared with another user
            found.failed.append((segment.name, err.strerror or str(err)))
            continue
        found.removed += 1
        found.size_bytes += size
    return found
