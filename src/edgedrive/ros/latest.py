"""A one-item mailbox where the newest item wins: a camera consumer that cannot keep up.

ROS-free. A node whose work per frame (a sign detector's 8-35 ms) can exceed the camera's
period puts each frame here from its subscription callback and works on :meth:`LatestSlot.take`
in a thread of its own: a frame that arrives while the previous one waits replaces it, and is
counted (:attr:`LatestSlot.superseded`), so the work always runs on the newest frame and every
frame left out is a number in /diagnostics, not a queue growing behind the camera.
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class LatestSlot(Generic[T]):
    """Holds at most one item; :meth:`put` replaces a waiting one (counted)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self._full = False
        self.superseded = 0  # items replaced before anyone took them
        self.closed = False

    def put(self, item: T) -> bool:
        """Offer ``item``; True when it replaced one nobody had taken."""
        with self._cond:
            replaced = self._full
            if replaced:
                self.superseded += 1
            self._item, self._full = item, True
            self._cond.notify()
            return replaced

    def take(self, timeout_s: float | None = None) -> T | None:
        """The newest item, waiting up to ``timeout_s`` s for one; None on timeout or close."""
        with self._cond:
            self._cond.wait_for(lambda: self._full or self.closed, timeout_s)
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item

    def close(self) -> None:
        """Wake a waiting :meth:`take` for good (it returns None)."""
        with self._cond:
            self.closed = True
            self._cond.notify_all()
