"""The teleop websocket under hostile messages (issue 28): deep nesting and size are refused
before the JSON is parsed, counted, the robot stopped, and the connection lives on."""

from __future__ import annotations

import json
import time
import warnings

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note about httpx2
    from starlette.testclient import TestClient

from edgedrive.web import drive_session  # noqa: E402
from edgedrive.web.drive_app import create_app  # noqa: E402
from edgedrive.web.drive_session import (  # noqa: E402
    MAX_MESSAGE_BYTES,
    MAX_MESSAGE_DEPTH,
    BadMessage,
    DriveSession,
    json_depth,
    parse_page_input,
)
from edgedrive.web.sources import SimSource  # noqa: E402

BASE = "http://127.0.0.1:8887"
WS = "ws://127.0.0.1:8887/ws"

HOSTILE = [
    ("array-1500", "[" * 1500 + "]" * 1500, "nested more than"),
    ("object-800", '{"":' * 800 + "1" + "}" * 800, "nested more than"),
    ("unclosed-100000", "[" * 100_000, "bytes: the limit"),
    ("deep-in-a-field", '{"actions": ' + "[" * 50 + "]" * 50 + "}", "nested more than"),
    ("multibyte-size", '{"x": "' + "\u00e9" * 3000 + '"}', "bytes: the limit"),
]


@pytest.mark.parametrize(("text", "why"), [h[1:] for h in HOSTILE], ids=[h[0] for h in HOSTILE])
def test_deep_or_large_messages_are_refused_before_parsing(text, why, monkeypatch) -> None:
    def no_parse(*a, **kw):
        raise AssertionError("json.loads ran on a message that should be refused before it")

    monkeypatch.setattr(drive_session.json, "loads", no_parse)
    with pytest.raises(BadMessage, match=why):
        parse_page_input(text)


def test_brackets_inside_strings_do_not_count_and_real_messages_pass() -> None:
    assert json_depth('{"a": "[[[[[[[[[[\\"{{{{{{"}', 10) == 1
    assert json_depth('{"actions": ["stop"]}', 10) == 2
    ok = parse_page_input(json.dumps({"steering": 0.1, "throttle": 0.2, "actions": []}))
    assert ok.throttle == 0.2
    assert MAX_MESSAGE_DEPTH >= 2 and MAX_MESSAGE_BYTES >= 1024


def _wait(pred, timeout=10.0):  # s; generous: a loaded 2-core CI machine
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_a_1500_deep_message_on_the_websocket_is_counted_and_the_page_lives_on() -> None:
    session = DriveSession(SimSource("oval"))
    client = TestClient(create_app(session), base_url=BASE)
    with client.websocket_connect(WS, headers={"origin": BASE}) as ws:
        ws.send_text(json.dumps({"throttle": 0.5}))
        assert _wait(lambda: session.mux.last_input and session.mux.last_input.throttle == 0.5)
        ws.send_text("[" * 1500 + "]" * 1500)
        errors = []
        for _ in range(200):  # the error reply among the state and frame messages
            m = ws.receive()
            if m.get("text") and json.loads(m["text"]).get("type") == "error":
                errors.append(json.loads(m["text"])["message"])
                break
        assert errors and "nested more than" in errors[0], errors
        assert session.counts["bad_messages"] == 1
        session.tick()
        assert session.command().throttle == 0.0  # garbage from the driver is a stop
        # The connection lives on: the next good message drives again.
        ws.send_text(json.dumps({"throttle": 0.3}))
        assert _wait(lambda: session.mux.last_input and session.mux.last_input.throttle == 0.3)
        assert session.state()["pages"] == 1
