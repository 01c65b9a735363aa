"""The labelling app's web server (Starlette on uvicorn): the page, frames and label saves.

The page addresses frames by their index in the source's list (``/api/frame/17.jpg``), never by
a path, and the page's own files are a fixed table of names: no request names a file on disk.
POST bodies are JSON (``Content-Type: application/json``, which a cross-site form cannot send
without the browser asking first) and at most :data:`MAX_BODY_BYTES`; the ``Host`` header must
name the address served (so a DNS-rebinding page cannot reach it).

A save returns only after :class:`~edgedrive.label.store.LabelStore` has synced it, and the page
shows the next image only after that answer: every label the page confirmed is on disk.
"""

from __future__ import annotations

import json
import threading
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import cv2
import numpy as np
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

from edgedrive.contract import CROP_HEIGHT
from edgedrive.data.dataset import ImageFileError, LabelError
from edgedrive.errors import UserError
from edgedrive.label.sources import Item, Source, line_crop_top
from edgedrive.label.store import ConflictError, LabelStore
from edgedrive.web.server import LOOPBACK_HOSTS, host_name

MAX_BODY_BYTES = 64 * 1024  # a label with 100 boxes is about 10 kB
MODES: tuple[str, ...] = ("point", "box", "review")
_STATIC = {  # URL name -> (package file, media type)
    "app.js": ("app.js", "text/javascript; charset=utf-8"),
    "app.css": ("app.css", "text/css; charset=utf-8"),
}
_FRAME_CACHE = 16  # decoded frames kept (the page asks for the item and its JPEG in turn)


def _static(name: str) -> bytes:
    return resources.files("edgedrive.label").joinpath("static", name).read_bytes()


@dataclass
class LabelApp:
    """One labelling session: a source, a store and a mode.

    ``mode`` is ``point`` (line task), ``box`` (boxes task) or ``review`` (the store's task,
    pre-labels on the items, shown lowest confidence first). ``grab`` (live ROS) returns a new
    item appended to the source, or None when no frame has arrived.
    """

    source: Source
    store: LabelStore
    mode: str
    classes: list[str] = field(default_factory=list)
    grab: Callable[[], Item | None] | None = None
    order: list[int] = field(default_factory=list)
    started: float = field(default_factory=time.time)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise UserError(f"--mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        if not self.order:
            self.order = list(range(len(self.source.items)))
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._lock = threading.Lock()
        if self.mode != "review":
            # Pre-labels are review's: the other modes start from what was saved, or nothing.
            for item in self.source.items:
                item.prelabel = None

    @property
    def task(self) -> str:
        return self.store.task.value

    def item(self, i: int) -> Item:
        if not 0 <= i < len(self.source.items):
            raise KeyError(i)
        return self.source.items[i]

    def frame(self, i: int) -> np.ndarray:
        """The decoded frame of item ``i`` (cached); raises :class:`ImageFileError`."""
        with self._lock:
            if i in self._cache:
                self._cache.move_to_end(i)
                return self._cache[i]
        img = self.source.load(self.item(i))
        if self.task == "line" and line_crop_top((img.shape[1], img.shape[0])) is None:
            why = (
                f"{img.shape[1]}x{img.shape[0]} px; point mode needs the 960x544 camera frame "
                "or its 960x224 crop"
            )
            self.source.mark_bad(self.item(i), "wrong_size", why)
            raise ImageFileError(self.item(i).name, "wrong_size", why)
        with self._lock:
            self._cache[i] = img
            while len(self._cache) > _FRAME_CACHE:
                self._cache.popitem(last=False)
        return img

    def counts(self) -> dict[str, int]:
        """Items by status; ``unlabelled``: this source's items with no label yet."""
        return self.store.counts(it.key for it in self.source.items)

    def summary(self) -> dict[str, Any]:
        items = []
        for i, it in enumerate(self.source.items):
            st = self.store.state(it.key)
            items.append(
                {
                    "i": i,
                    "name": it.name,
                    "status": st.status,
                    "rev": st.rev,
                    "bad": it.bad,
                    "confidence": (it.prelabel or {}).get("confidence"),
                }
            )
        return {
            "mode": self.mode,
            "task": self.task,
            "classes": self.classes,
            "source": self.source.describe(),
            "out": str(self.store.root),
            "live": self.grab is not None,
            "order": self.order,
            "items": items,
            "counts": self.counts(),
            "problems": [
                {"file": p.file, "reason": p.reason, "detail": p.detail}
                for p in self.source.problems
            ],
        }

    def item_info(self, i: int) -> dict[str, Any]:
        it = self.item(i)
        img = self.frame(i)
        h, w = img.shape[:2]
        top = line_crop_top((w, h)) if self.task == "line" else None
        return {
            "i": i,
            "name": it.name,
            "session": it.session,
            "width": w,
            "height": h,
            "crop_top": top,
            "crop_height": CROP_HEIGHT if top is not None else None,
            "state": self.store.state(it.key).public(),
            "prelabel": it.prelabel,
        }

    def save(self, body: dict[str, Any]) -> dict[str, Any]:
        i, rev = _int(body, "i"), _int(body, "rev")
        status = body.get("status", "labelled")
        it = self.item(i)
        img = self.frame(i)
        if self.task == "line":
            top = line_crop_top((img.shape[1], img.shape[0])) or 0
            img = np.ascontiguousarray(img[top : top + CROP_HEIGHT])
        label = body.get("label")
        pre = it.prelabel or {}
        by, model, prov = "human", None, dict(it.provenance)
        verified = bool(body.get("verified", self.task == "line"))
        if self.mode == "review":
            verified = True  # a person looked at it and pressed a key
            if body.get("accepted") and pre:
                by, model = pre.get("by", "auto"), pre.get("model")
                prov["prelabel_confidence"] = pre.get("confidence")
            elif pre:
                prov["corrected_from"] = pre.get("model")
                prov["prelabel_confidence"] = pre.get("confidence")
        if isinstance(label, dict) and self.task == "boxes":
            # The page may carry a detection's confidence along; the dataset keeps the box only.
            label = {
                "boxes": [
                    {k: b.get(k) for k in ("class_id", "x1", "y1", "x2", "y2")}
                    if isinstance(b, dict)
                    else b
                    for b in label.get("boxes", [])
                ]
            }
        st = self.store.save(
            it.key,
            rev,
            status,
            label if status == "labelled" else None,
            image=img,
            session=it.session,
            provenance=prov,
            labelled_by=by,
            verified=verified,
            model=model,
        )
        return {"state": st.public(), "counts": self.counts()}

    def undo(self, body: dict[str, Any]) -> dict[str, Any]:
        i, rev = _int(body, "i"), _int(body, "rev")
        st = self.store.undo(self.item(i).key, rev)
        return {"state": st.public(), "counts": self.counts()}


def _int(body: dict[str, Any], name: str) -> int:
    v = body.get(name)
    if not isinstance(v, int) or isinstance(v, bool):
        raise UserError(f"{name}: expected an integer, got {v!r}")
    return v


def _error(status: int, message: str, **extra: Any) -> JSONResponse:
    return JSONResponse({"error": message, **extra}, status_code=status)


class _Limits:
    """ASGI middleware: the body size limit, JSON-only POSTs and the Host check."""

    def __init__(self, app: Any, allowed_hosts: Sequence[str]) -> None:
        self.app = app
        self.allowed = {h.lower() for h in allowed_hosts}

    async def __call__(self, scope: dict, receive: Callable[[], Awaitable[dict]], send: Any):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        host = headers.get("host", "")
        if "*" not in self.allowed and host_name(host) not in self.allowed:
            return await _error(421, f"host {host!r} is not served here")(scope, receive, send)
        if scope["method"] == "POST":
            if headers.get("content-type", "").split(";")[0].strip() != "application/json":
                return await _error(415, "expected Content-Type: application/json")(
                    scope, receive, send
                )
            declared = headers.get("content-length")
            if declared is not None and (
                not (declared.isascii() and declared.isdigit()) or int(declared) > MAX_BODY_BYTES
            ):
                return await _error(413, f"request body over {MAX_BODY_BYTES} bytes")(
                    scope, receive, send
                )
            # The body is read here, whole, before the app sees it: a chunked upload without
            # a Content-Length meets the same limit.
            body = b""
            more = True
            while more:
                msg = await receive()
                if msg["type"] != "http.request":
                    return None  # the client went away
                body += msg.get("body", b"")
                more = msg.get("more_body", False)
                if len(body) > MAX_BODY_BYTES:
                    return await _error(413, f"request body over {MAX_BODY_BYTES} bytes")(
                        scope, receive, send
                    )
            sent = False

            async def replay() -> dict:
                nonlocal sent
                if sent:
                    return await receive()
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}

            return await self.app(scope, replay, send)
        return await self.app(scope, receive, send)


def build_app(app: LabelApp, allowed_hosts: Sequence[str] = LOOPBACK_HOSTS) -> Any:
    """The ASGI application serving ``app``."""

    async def index(request: Request) -> Response:
        return Response(
            _static("index.html"),
            media_type="text/html; charset=utf-8",
            headers={"Cache-Control": "no-store"},
        )

    async def static(request: Request) -> Response:
        entry = _STATIC.get(request.path_params["name"])
        if entry is None:
            return _error(404, "not found")
        return Response(_static(entry[0]), media_type=entry[1])

    async def session(request: Request) -> Response:
        return JSONResponse(app.summary())

    def _index(request: Request) -> int | None:
        raw = request.path_params["i"]
        # isascii: str.isdigit() is also true for "²" and other digits int() refuses.
        return int(raw) if raw.isascii() and raw.isdigit() and len(raw) < 10 else None

    async def item(request: Request) -> Response:
        i = _index(request)
        try:
            if i is None:
                raise KeyError(i)
            return JSONResponse(app.item_info(i))
        except KeyError:
            return _error(404, "no such item")
        except ImageFileError as err:
            return _error(422, str(err), reason=err.reason)

    async def frame(request: Request) -> Response:
        i = _index(request)
        try:
            if i is None:
                raise KeyError(i)
            img = app.frame(i)
        except KeyError:
            return _error(404, "no such item")
        except ImageFileError as err:
            return _error(422, str(err), reason=err.reason)
        own = app.source.encoded(app.item(i))
        if own is None:
            ok, buf = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), 92])
            own = (buf.tobytes(), "image/jpeg")
        return Response(
            own[0], media_type=own[1], headers={"Cache-Control": "private, max-age=3600"}
        )

    async def _json(request: Request) -> dict[str, Any]:
        raw = await request.body()
        try:
            body = json.loads(raw)
        except (ValueError, RecursionError):
            raise UserError("body: not valid JSON") from None
        if not isinstance(body, dict):
            raise UserError("body: expected a JSON object")
        return body

    def _post(fn: Callable[[dict[str, Any]], dict[str, Any]]):
        async def handler(request: Request) -> Response:
            try:
                return JSONResponse(fn(await _json(request)))
            except ConflictError as err:
                return _error(409, str(err), current=err.current.public())
            except KeyError:
                return _error(404, "no such item")
            except ImageFileError as err:
                return _error(422, str(err), reason=err.reason)
            except LabelError as err:
                return _error(400, str(err))
            except UserError as err:
                return _error(400, str(err))

        return handler

    def do_grab(body: dict[str, Any]) -> dict[str, Any]:
        if app.grab is None:
            raise UserError("this session has no live topic (--ros)")
        item = app.grab()
        if item is None:
            raise UserError(
                "no frame from the topic in the last 2 s: is the camera publishing? (the page "
                "grabs only a current frame, never an old one twice)"
            )
        i = len(app.source.items) - 1
        app.order.append(i)
        return {"i": i, "name": item.name}

    routes = [
        Route("/", index),
        Route("/static/{name}", static),
        Route("/api/session", session),
        Route("/api/item/{i}", item),
        Route("/api/frame/{i}.jpg", frame),
        Route("/api/save", _post(app.save), methods=["POST"]),
        Route("/api/undo", _post(app.undo), methods=["POST"]),
        Route("/api/grab", _post(do_grab), methods=["POST"]),
    ]
    return _Limits(Starlette(routes=routes), allowed_hosts)
