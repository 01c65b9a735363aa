"""Out-of-order header stamps: a frame or scan older than the last one used is not used.

DDS delivers each topic in order from one publisher, but a camera driver with two threads, a
relay, a bag played over a live topic or a clock step can put a message on a topic whose
header stamp is older than one already used. Acting on it would drive the robot on an old
view of the world, and a controller stepped backwards in time sees a negative dt.

:class:`StampGuard` is ROS-free. :meth:`StampGuard.accept` takes a message's stamp and the
node's clock (both s) and says whether to use it. A stamp equal to the last one is used (a
frame sent twice is not older). When nothing has been accepted for ``rearm_after_s`` of the
node's clock, by then the node's own watchdog has stopped the robot, and the next message is
accepted whatever its stamp: a publisher whose clock jumped back for good (a restarted
simulator, a bag looped) is followed again after one stop, instead of never. So is one whose
node clock went back too (simulated time restarted under ``use_sim_time``). A non-finite
stamp is never used.

A stamp more than ``future_tolerance_s`` ahead of the node's clock is never used either
(``future_stamp``): a sensor whose clock runs ahead would otherwise never look stale, and one
such message would make every true one after it look old. It is not recorded, so it changes
nothing for the messages after it. Under ``use_sim_time`` the node clock is the simulated
one, which the stamps of a simulator follow; the tolerance covers a node whose ``/clock``
lags its frames by a few steps. :meth:`StampGuard.check` says why a message is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class StampGuard:
    """Accepts stamps that do not go backwards (see the module docstring); times in s."""

    rearm_after_s: float
    future_tolerance_s: float = math.inf  # s a stamp may be ahead of the node's clock
    last_stamp: float = -math.inf
    last_accept: float = -math.inf  # the node's clock when the last stamp was accepted
    rejected: int = 0  # stamps older than ``last_stamp``
    rearmed: int = 0  # older stamps accepted after ``rearm_after_s`` without any accepted
    future: int = 0  # stamps more than ``future_tolerance_s`` ahead of the node's clock

    def check(self, stamp: float, now: float) -> str | None:
        """None to use this message (``stamp`` is then the newest), or why not:
        ``bad_stamp`` (not finite), ``future_stamp`` or ``out_of_order``."""
        if not math.isfinite(stamp):
            self.rejected += 1
            return "bad_stamp"
        if stamp - now > self.future_tolerance_s:
            self.future += 1
            return "future_stamp"
        if stamp < self.last_stamp:
            # A node clock that itself went back (simulated time restarted) rearms at once.
            if 0.0 <= now - self.last_accept < self.rearm_after_s:
                self.rejected += 1
                return "out_of_order"
            self.rearmed += 1
        self.last_stamp, self.last_accept = stamp, now
        return None

    def accept(self, stamp: float, now: float) -> bool:
        """Use this message? True records ``stamp`` as the newest."""
        return self.check(stamp, now) is None

    def behind_s(self, stamp: float) -> float:
        """How far ``stamp`` is behind the newest accepted one, s (for log messages)."""
        return self.last_stamp - stamp
