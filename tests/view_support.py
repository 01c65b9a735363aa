"""A Foxglove WebSocket client for the view tests: connects to 127.0.0.1, subscribes to every
channel the server advertises, and decodes each message by its advertised schema (protobuf
from the FileDescriptorSet, JSON checked against its JSON Schema)."""

from __future__ import annotations

import base64
import contextlib
import json
import struct
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server binary opcode


def _protobuf_class(schema_name: str, schema_b64: str) -> Callable[[bytes], Any]:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:  # dependencies first, in whatever order the set lists them
        left = []
        for f in pending:
            try:
                pool.Add(f)
            except TypeError:
                left.append(f)
        if len(left) == len(pending):
            raise AssertionError(f"{schema_name}: unresolvable FileDescriptorSet")
        pending = left
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    return cls.FromString


def _json_decoder(schema_text: str) -> Callable[[bytes], Any]:
    schema = json.loads(schema_text) if schema_text else {}

    def decode(data: bytes) -> Any:
        msg = json.loads(data)
        try:
            import jsonschema
        except ImportError:  # the required keys at least
            missing = set(schema.get("required", ())) - set(msg)
            assert not missing, f"missing {missing} in {msg}"
        else:
            jsonschema.validate(msg, schema)
        return msg

    return decode


class ViewClient:
    """Subscribes to every advertised channel; :attr:`messages` holds decoded messages by topic."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout_s: float = 20.0) -> None:
        from websockets.sync.client import connect

        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(
            connect(
                f"ws://{host}:{port}", subprotocols=[SUBPROTOCOL], open_timeout=timeout_s,
                max_size=None,
            )
        )  # fmt: skip
        assert self.ws.subprotocol == SUBPROTOCOL, self.ws.subprotocol
        self.channels: dict[int, dict[str, Any]] = {}
        self.decoders: dict[int, Callable[[bytes], Any]] = {}
        self.subs: dict[int, int] = {}  # subscription id -> channel id
        self.messages: dict[str, list[Any]] = defaultdict(list)
        self.server_info: dict[str, Any] | None = None
        self.closed = False

    def _advertised(self, channels: list[dict[str, Any]]) -> None:
        new = []
        for c in channels:
            cid = c["id"]
            if cid in self.channels:  # advertised again: one subscription per channel
                continue
            self.channels[cid] = c
            if c["encoding"] == "protobuf":
                self.decoders[cid] = _protobuf_class(c["schemaName"], c["schema"])
            elif c["encoding"] == "json":
                self.decoders[cid] = _json_decoder(c["schema"])
            else:
                raise AssertionError(f"unexpected encoding {c['encoding']} on {c['topic']}")
            sub = len(self.subs) + 1
            self.subs[sub] = cid
            new.append({"id": sub, "channelId": cid})
        if new:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def poll(self, timeout_s: float) -> bool:
        """Handle one frame from the server (False on timeout or a closed connection)."""
        from websockets.exceptions import ConnectionClosed

        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return False
        except ConnectionClosed:
            self.closed = True
            return False
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                self._advertised(msg["channels"])
            return True
        assert frame[0] == MESSAGE_DATA, frame[:1]
        sub, _log_ns = struct.unpack_from("<IQ", frame, 1)
        cid = self.subs[sub]
        topic = self.channels[cid]["topic"]
        self.messages[topic].append(self.decoders[cid](frame[13:]))
        return True

    def wait_for(self, done: Callable[[ViewClient], bool], timeout_s: float = 60.0) -> bool:
        """Handle frames until ``done(self)`` or the connection closes; whether it was done."""
        end = time.monotonic() + timeout_s
        while not done(self):
            if self.closed or time.monotonic() > end:
                return False
            self.poll(min(0.5, max(end - time.monotonic(), 0.01)))
        return True

    def topics(self) -> dict[str, str]:
        """Advertised topic -> schema name."""
        return {c["topic"]: c["schemaName"] for c in self.channels.values()}

    def close(self) -> None:
        self._stack.close()
