"""When a simulator served to other processes takes its next step, and with which command.

Two modes, as a simulator bridge offers them:

- **lock-step**: after a frame is published, the next step waits for the controller's answer
  (the first command received after that frame), or for ``reply_timeout_s`` of wall time. A
  loaded machine then slows the run down instead of changing its result, as Gazebo's lockstep
  does. A step without an answer is driven with STOP and counted.
- **real time**: a step every ``dt / rate_factor`` s of wall time, with the newest command; a
  command older than ``command_timeout_s`` of simulated time is replaced by STOP, as a robot
  base's watchdog does.

Callers pass wall times (``time.monotonic()``, s) and simulated stamps (s); ROS-free.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from edgedrive.types import STOP, CarCommand, Twist

Command = Twist | CarCommand


@dataclass
class Stepper:
    """The step policy of one simulator run (see the module docstring)."""

    dt: float  # simulated s per step
    lockstep: bool = True
    reply_timeout_s: float = 1.0  # lock-step: wall s to wait for an answer
    rate_factor: float = 1.0  # real time: simulated s per wall s
    command_timeout_s: float = 0.5  # real time: simulated s a command stays valid
    stop: Command = STOP
    timeouts: int = 0  # lock-step steps taken without an answer
    stale: int = 0  # real-time steps whose newest command was too old
    _sent_wall: float | None = field(default=None, repr=False)
    _sent_stamp: float = field(default=0.0, repr=False)
    _answer: Command | None = field(default=None, repr=False)
    _latest: tuple[float, Command] | None = field(default=None, repr=False)

    def frame_sent(self, wall: float, stamp: float) -> None:
        """A frame of simulated time ``stamp`` was published at ``wall``."""
        self._sent_wall, self._sent_stamp, self._answer = wall, stamp, None

    def command(self, cmd: Command, stamp: float | None = None, sent: float | None = None) -> None:
        """A command arrived; ``stamp``: the simulated time it answers (default: the last frame).

        ``sent``: when its publisher sent it, on the clock of ``frame_sent``'s ``wall``. A
        command sent before the last frame went out (a watchdog's stop queued while the frame
        was rendered) is not the answer to that frame.
        """
        stamp = self._sent_stamp if stamp is None else stamp
        self._latest = (stamp, cmd)
        if self._sent_wall is None or self._answer is not None:
            return
        if sent is None or sent >= self._sent_wall:
            self._answer = cmd  # the first command after the frame answers it

    def answered(self) -> bool:
        """Has a command arrived since the last frame?"""
        return self._answer is not None

    def ready(self, wall: float) -> bool:
        """May the next step be taken now?"""
        if self._sent_wall is None:
            return True
        if self.lockstep:
            return self._answer is not None or wall - self._sent_wall >= self.reply_timeout_s
        return wall - self._sent_wall >= self.dt / self.rate_factor

    def take(self) -> Command:
        """The command for the next step; call once ``ready``."""
        if self.lockstep:
            if self._answer is None:
                self.timeouts += 1
                return self.stop
            return self._answer
        if self._latest is None or self._sent_stamp - self._latest[0] > self.command_timeout_s:
            if self._latest is not None:
                self.stale += 1
            return self.stop
        return self._latest[1]
