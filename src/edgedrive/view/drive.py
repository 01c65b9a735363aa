"""``edgedrive drive --view``: the drive page's simulator, also served live to Foxglove.

:class:`ViewedSimSource` is the drive page's :class:`~edgedrive.web.sources.SimSource` whose
every step also goes through :class:`~edgedrive.view.sim.SimView`, as ``sim --view``'s does:
each observation with the command the drive loop chose on it (the mux's: the human's, the
pilot's, or the stop). The drive loop keeps its own pace (the camera period), so the view
adds none (``speed`` 0) and waits for no viewer. A car's command (steering, throttle) is no
Twist: for a car robot (``donkey``, the default) the ``/cmd_vel`` channels and the shadow
collision monitor's state stay empty; a differential robot's Twist fills them.
"""

from __future__ import annotations

from typing import Any

from edgedrive.types import CarCommand
from edgedrive.view.server import ViewServer
from edgedrive.view.sim import SimView
from edgedrive.web.sources import Frame, SimSource


class ViewedSimSource(SimSource):
    """A :class:`~edgedrive.web.sources.SimSource` logging each step on ``server``."""

    def __init__(self, *args: Any, server: ViewServer, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.view = SimView(self.sim, server, speed=0.0)
        self._obs: Any = None

    def first(self) -> Frame:
        self._obs = self.sim.reset()
        return self._frame(self._obs)

    def step(self, cmd: CarCommand) -> Frame:
        sent = self.command(cmd)
        if self._obs is not None:  # the observation the command was chosen on, with it
            self.view.step(self._obs, sent)
        self._obs = self.sim.step(sent)
        return self._frame(self._obs)

    def close(self) -> None:
        self.view.close()
        super().close()
