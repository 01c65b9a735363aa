"""The view's WebSocket server: foxglove-sdk's, on its own context, loopback by default.

Each :class:`ViewServer` has a ``foxglove.Context`` of its own, so two servers in one process
(tests, a benchmark) never share channels, and its :class:`~edgedrive.view.channels.ViewChannels`
are made with it, before it serves: a channel added while a client connects could be missed
by that client's first advertise (seen once: a client got every channel but the camera). ``port=0`` lets the OS pick a free port
(:attr:`ViewServer.port` says which). Any address that is not loopback prints the same
warning as the web apps (:func:`edgedrive.web.server.network_warning`).
"""

from __future__ import annotations

import sys
import threading
from typing import Any

from edgedrive.errors import UserError
from edgedrive.view import require_sdk
from edgedrive.view.channels import JPEG_QUALITY, ViewChannels
from edgedrive.web.server import LOOPBACK, network_warning

DEFAULT_PORT = 8765  # Foxglove's usual WebSocket port
VIEW_RISK = "anyone who can reach it sees the camera, the map and every channel"
#: Outgoing messages buffered per client before the oldest is dropped (the SDK's default is
#: 1024: 30 s of camera frames for a client that stalls; two seconds' worth is enough).
BACKLOG = 256


def view_warning(host: str, port: int) -> str | None:
    """The network warning for the view at ``host:port`` (None on loopback)."""
    return network_warning(host, port, what="the live view", risk=VIEW_RISK)


#: How long :meth:`ViewServer.stop` waits for the SDK's server to stop, s.
STOP_TIMEOUT_S = 2.0


class ViewServer:
    """A Foxglove WebSocket server on ``host:port`` (``port=0``: a free one) and its
    :attr:`channels` (``jpeg_quality``: the camera's). Use as a context manager, or
    :meth:`start` and :meth:`stop`."""

    def __init__(
        self,
        host: str = LOOPBACK,
        port: int = DEFAULT_PORT,
        name: str = "edgedrive",
        jpeg_quality: int = JPEG_QUALITY,
    ) -> None:
        require_sdk()
        import foxglove

        if not 0 <= int(port) <= 65535:
            raise UserError(f"view port must be in 0..65535 (0: a free one), got {port}")
        self.host, self.name = host, name
        self.requested_port = int(port)
        self.context = foxglove.Context()
        #: The view's channels on :attr:`context`, advertised to every client from its start.
        self.channels = ViewChannels(self.context, jpeg_quality)
        self._server: Any = None

    def start(self, warn: bool = True) -> ViewServer:
        """Bind and serve; prints the network warning on stderr for a non-loopback host."""
        import foxglove

        warning = view_warning(self.host, self.requested_port)
        if warn and warning:
            print(warning, file=sys.stderr)
        try:
            self._server = foxglove.start_server(
                name=self.name,
                host=self.host,
                port=self.requested_port,
                context=self.context,
                message_backlog_size=BACKLOG,
            )
        except Exception as err:  # the SDK raises its own error type for a taken port
            raise UserError(
                f"the live view cannot listen on {self.host}:{self.requested_port}: {err} "
                "(another view running? choose another --port, or 0 for a free one)"
            ) from None
        return self

    @property
    def port(self) -> int:
        """The port it listens on (the OS's pick for port 0)."""
        if self._server is None:
            raise RuntimeError("the view server is not started")
        return int(self._server.port)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    @property
    def running(self) -> bool:
        return self._server is not None

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop serving (idempotent); clients see the connection close. The SDK's stop can
        wait without end for a client that is being sent to (seen with a subscribed client
        at 100+ messages/s): it runs in a thread of its own, and after ``timeout_s`` the
        caller goes on (the process's exit closes the socket)."""
        server, self._server = self._server, None
        if server is None:
            return
        done = threading.Thread(target=server.stop, name="view-stop", daemon=True)
        done.start()
        done.join(timeout_s)
        if done.is_alive():
            print(
                f"edgedrive view: the server did not stop within {timeout_s:g} s; "
                "leaving it to the process's exit",
                file=sys.stderr,
            )

    def __enter__(self) -> ViewServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
