"""An HTTP MJPEG stream (``multipart/x-mixed-replace``: an IP camera, a phone app, mjpg-streamer).

Each part of the multipart response is one JPEG, kept as the bytes that came (``encoding``
``jpeg``), so a node publishes it without a decode and re-encode. A part's size comes from its
``Content-Length`` or, without one, from the next boundary. The stamp is the part's
``X-Timestamp`` header (the capture time mjpg-streamer sends, s on the system clock) when it
is a recent one, else the time its last byte arrived. No data for ``timeout_s`` s is a stall
(:class:`SourceLost`), as is the end of the response.
"""

from __future__ import annotations

import contextlib
import urllib.error
import urllib.request
from typing import Any

from edgedrive.hardware.cameras.base import BadFrame, Frame, FrameSource, SourceLost, jpeg_size

MAX_LINE = 64 * 1024  # bytes: a part header or boundary line longer than this is not MJPEG
MAX_FRAME = 32 * 1024 * 1024  # bytes: a JPEG larger than this is a broken stream


class HttpMjpegSource(FrameSource):
    """An ``http://`` or ``https://`` MJPEG URL; ``timeout_s``: s without data = stalled."""

    kind = "http mjpeg"

    def __init__(self, url: str, timeout_s: float = 2.0, **kw: Any) -> None:
        super().__init__(**kw)
        self.url = url
        self.timeout_s = float(timeout_s)
        self.resp: Any = None
        self.boundary = b""
        self.seq = 0
        self._in_part = False  # the last read consumed the next part's boundary line

    def open(self) -> None:
        req = urllib.request.Request(self.url, headers={"User-Agent": "edgedrive-camera"})
        try:
            resp = urllib.request.urlopen(req, timeout=self.timeout_s)
        except urllib.error.HTTPError as err:
            raise SourceLost(f"{self.url}: HTTP {err.code} {err.reason}") from None
        except (urllib.error.URLError, OSError) as err:
            reason = getattr(err, "reason", err)
            raise SourceLost(f"{self.url}: cannot connect ({reason})") from None
        ctype = resp.headers.get_content_type()
        boundary = resp.headers.get_param("boundary")
        if ctype != "multipart/x-mixed-replace" or not boundary:
            resp.close()
            raise SourceLost(
                f"{self.url}: not an MJPEG stream (Content-Type {ctype!r}, expected "
                "multipart/x-mixed-replace with a boundary)"
            )
        # Some servers put the two leading dashes into the parameter as well.
        self.boundary = b"--" + str(boundary).strip('"').removeprefix("--").encode()
        self.resp = resp
        self.seq = 0
        self._in_part = False
        self.negotiated = {"url": self.url, "boundary": self.boundary.decode(errors="replace")}

    def _line(self) -> bytes:
        try:
            line = self.resp.readline(MAX_LINE + 1)
        except (TimeoutError, OSError) as err:
            raise SourceLost(
                f"{self.url}: stalled (no data for {self.timeout_s:g} s: {err})"
            ) from None
        if not line:
            raise SourceLost(f"{self.url}: the stream ended")
        if len(line) > MAX_LINE:
            raise SourceLost(f"{self.url}: a line of over {MAX_LINE} bytes: not an MJPEG stream")
        return line

    def _is_boundary(self, line: bytes) -> bool:
        s = line.rstrip(b"\r\n")
        if s == self.boundary + b"--":
            raise SourceLost(f"{self.url}: the stream ended (closing boundary)")
        return s == self.boundary

    def read(self) -> Frame | None:
        if self.resp is None:
            raise SourceLost(f"{self.url}: not open")
        if not self._in_part:
            while not self._is_boundary(self._line()):
                pass  # the preamble, or the blank line after the last part
        headers: dict[str, str] = {}
        while (line := self._line()).strip():
            name, _, value = line.decode("latin-1").partition(":")
            headers[name.strip().lower()] = value.strip()
        self._in_part = False
        length = headers.get("content-length", "")
        if length.isdigit():
            n = int(length)
            if n > MAX_FRAME:
                raise SourceLost(f"{self.url}: a part of {n} bytes (over {MAX_FRAME})")
            try:
                data = self.resp.read(n)
            except (TimeoutError, OSError) as err:
                raise SourceLost(f"{self.url}: stalled inside a frame ({err})") from None
            if len(data) < n:
                raise SourceLost(f"{self.url}: the stream ended inside a frame")
        else:  # no length: the part runs up to the next boundary line
            chunks, size = [], 0
            while not self._is_boundary(line := self._line()):
                chunks.append(line)
                size += len(line)
                if size > MAX_FRAME:
                    raise SourceLost(f"{self.url}: no boundary within {MAX_FRAME} bytes")
            data = b"".join(chunks)
            data = data[:-2] if data.endswith(b"\r\n") else data.removesuffix(b"\n")
            self._in_part = True
        stamp = self._stamp(headers.get("x-timestamp", ""))
        seq = self.seq
        self.seq += 1
        ctype = headers.get("content-type", "image/jpeg").split(";")[0].strip().lower()
        if ctype not in ("image/jpeg", "image/jpg"):
            raise BadFrame("not_jpeg", f"{self.url}: a part of type {ctype!r}, not image/jpeg")
        w, h = jpeg_size(data)
        return Frame(stamp=stamp, width=w, height=h, encoding="jpeg", jpeg=data, seq=seq)

    def _stamp(self, header: str) -> float:
        now = self.clock()
        try:
            t = float(header)
        except ValueError:
            return now
        # The sender's clock: used only when it is plausibly the same clock as ours.
        return t if 0.0 <= now - t <= 2.0 else now

    def close(self) -> None:
        if self.resp is not None:
            with contextlib.suppress(OSError):
                self.resp.close()
            self.resp = None
