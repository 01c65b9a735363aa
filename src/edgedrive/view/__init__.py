"""The live view: edgedrive's topics in Foxglove, through foxglove-sdk's WebSocket server.

:mod:`edgedrive.view.channels` turns edgedrive types into Foxglove messages (ROS-free: the
simulator loop and the ROS bridge node share it); :mod:`edgedrive.view.server` serves them on
127.0.0.1:8765 by default; :mod:`edgedrive.view.layout` is the saved Foxglove layout for the
channels; :mod:`edgedrive.view.sim` is the simulator loop's hook (``edgedrive sim --view``),
:mod:`edgedrive.view.drive` the drive page's (``edgedrive drive --view``).
The ``view`` extra (``pip install 'edgedrive[view]'``) installs foxglove-sdk. docs/view.md.
"""

from __future__ import annotations

from edgedrive.errors import UserError

INSTALL_HINT = "pip install 'edgedrive[view]' (foxglove-sdk)"


def require_sdk() -> None:
    """Raise a UserError with the install command when foxglove-sdk is not installed."""
    try:
        import foxglove  # noqa: F401
    except ImportError as err:
        raise UserError(f"the live view needs foxglove-sdk ({err}): {INSTALL_HINT}") from None
