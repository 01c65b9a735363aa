"""The drive app's core (web/drive_session.py, data/teleop_record.py) on the simulator, with a
test clock: pages' messages, the heartbeat, pilots, recording and the dataset built from it."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass

import pytest

pytest.importorskip("starlette")

from edgedrive.control.teleop import TeleopMux  # noqa: E402
from edgedrive.data.bag import read_bag, recover_bag  # noqa: E402
from edgedrive.data.build import BuildOptions, build_from_bags  # noqa: E402
from edgedrive.data.teleop_record import TeleopRecorder  # noqa: E402
from edgedrive.errors import UserError  # noqa: E402
from edgedrive.web.drive_session import DriveSession, parse_page_input  # noqa: E402
from edgedrive.web.sources import SimSource  # noqa: E402


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@dataclass
class Out:
    steering: float
    throttle: float | None
    latency_s: float = 0.001
    valid: bool = True


class StandInPilot:
    """PilotDriver's predict(bgr) -> PilotOutput shape, with fixed answers."""

    def __init__(self, out: Out) -> None:
        self.out = out
        self.frames = 0

    def predict(self, bgr):
        assert bgr.ndim == 3 and bgr.shape[2] == 3
        self.frames += 1
        return self.out


@pytest.fixture(scope="module")
def source_factory():
    # One simulator for the module (its floor texture takes most of a second to bake); each
    # DriveSession resets it.
    source = SimSource("oval", "donkey", "donkey_160x120", "nominal", 0)
    return lambda: source


def _session(source_factory, **kw):
    clock = Clock()
    s = DriveSession(source_factory(), TeleopMux(), clock=clock, **kw)
    return s, clock


def _drive(s, clock, n, **msg):
    """n ticks with a page message before each (a live page), clock advancing 50 ms."""
    cid = s.controller() or s.connect()
    for _ in range(n):
        assert s.on_message(cid, json.dumps(msg)) is None
        s.tick()
        clock.t += 0.05
    return cid


def test_user_mode_drives_the_simulator_and_shows_a_frame(source_factory):
    s, clock = _session(source_factory)
    assert s.camera_jpeg[:2] == b"\xff\xd8" and s.topdown_jpeg[:2] == b"\xff\xd8"
    assert s.state()["stop_reason"] == "no_input"
    _drive(s, clock, 20, steering=0.2, throttle=0.5)
    st = s.state()
    assert st["stop_reason"] == "" and st["throttle"] == 0.5 and st["steering"] == 0.2
    assert st["speed_m_s"] > 0.1
    json.dumps(st, allow_nan=False)  # the page gets strict JSON


def test_no_heartbeat_for_half_a_second_stops(source_factory):
    s, clock = _session(source_factory)
    _drive(s, clock, 5, throttle=0.5)
    clock.t += 0.45  # the last message is 0.5 s old at the next tick
    assert s.tick().throttle == 0.5
    clock.t += 0.06
    assert s.tick().throttle == 0.0
    assert s.state()["stop_reason"] == "stale_input"


def test_the_driving_page_closing_stops_at_once_and_others_only_watch(source_factory):
    s, clock = _session(source_factory)
    first = _drive(s, clock, 3, throttle=0.5)
    second = s.connect()
    assert "another page is driving" in s.on_message(second, json.dumps({"throttle": 1.0}))
    assert s.counts["refused_inputs"] == 1
    assert s.tick().throttle == 0.5
    s.disconnect(first)
    assert s.tick().throttle == 0.0
    assert s.state()["stop_reason"] == "deadman"
    assert s.controller() == second  # the watching page drives next
    assert s.on_message(second, json.dumps({"throttle": 0.3})) is None
    assert s.tick().throttle == 0.3


def test_max_throttle_from_the_page_clamps(source_factory):
    s, clock = _session(source_factory)
    _drive(s, clock, 1, throttle=0.9, max_throttle=0.25)
    assert s.tick().throttle == pytest.approx(0.25)
    _drive(s, clock, 1, throttle=-0.9)
    assert s.tick().throttle == pytest.approx(-0.25)
    assert s.state()["max_throttle"] == 0.25


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('{"throttle": NaN}', "throttle"),
        ('{"steering": 2}', "steering"),
        ('{"throttle": 0.1, "speed": 3}', "speed"),
        ('{"actions": ["fly"]}', "actions"),
        ("[1, 2]", "JSON object"),
        ("not json", "not JSON"),
        ('{"max_throttle": 1.5}', "max_throttle"),
        ("{" + " " * 5000 + "}", "limit"),
    ],
)
def test_bad_messages_are_refused_by_name_and_stop_the_robot(source_factory, text, field):
    with pytest.raises(ValueError, match=field):
        parse_page_input(text)
    s, clock = _session(source_factory)
    cid = _drive(s, clock, 2, throttle=0.5)
    err = s.on_message(cid, text)
    assert err and field in err
    assert s.tick().throttle == 0.0
    assert s.counts["bad_messages"] == 1


def test_pilot_modes_are_refused_without_a_pilot(source_factory):
    s, clock = _session(source_factory)
    cid = _drive(s, clock, 1, throttle=0.5)
    assert set(s.state()["pilot_modes_disabled"]) == {"local", "local_angle"}
    err = s.on_message(cid, json.dumps({"throttle": 0.5, "actions": ["mode_local"]}))
    assert "--model" in err
    assert s.state()["mode"] == "user"


def test_local_angle_and_local_with_a_stand_in_pilot(source_factory):
    pilot = StandInPilot(Out(steering=-0.3, throttle=0.6))
    s, clock = _session(source_factory, pilot=pilot)
    s.mux.ai_throttle_mult = 0.5
    cid = _drive(s, clock, 1, throttle=0.2, actions=["mode_local_angle"])
    cmd = s.tick()
    assert (cmd.steering, cmd.throttle) == (-0.3, 0.2)
    assert s.on_message(cid, json.dumps({"throttle": 0.2, "actions": ["mode_local"]})) is None
    cmd = s.tick()
    assert (cmd.steering, cmd.throttle) == (-0.3, pytest.approx(0.3))
    assert pilot.frames >= 2
    assert s.state()["pilot_output"]["steering"] == -0.3


@pytest.mark.parametrize("bad", [Out(0.0, 0.0, valid=False), Out(math.nan, 0.5)])
def test_a_nan_or_invalid_pilot_output_stops(source_factory, bad):
    s, clock = _session(source_factory, pilot=StandInPilot(bad))
    _drive(s, clock, 1, throttle=0.4, actions=["mode_local"])
    assert s.tick().throttle == 0.0
    assert s.state()["stop_reason"] == "nonfinite_pilot"
    json.dumps(s.state(), allow_nan=False)


def test_a_steering_only_pilot_allows_local_angle_only(source_factory):
    s, clock = _session(
        source_factory, pilot=StandInPilot(Out(0.1, None)), pilot_steering_only=True
    )
    cid = _drive(s, clock, 1, throttle=0.3, actions=["mode_local_angle"])
    assert s.tick().throttle == 0.3
    err = s.on_message(cid, json.dumps({"actions": ["mode_local"]}))
    assert "steering only" in err


def test_recording_sessions_build_a_drive_dataset(source_factory, tmp_path):
    rec = TeleopRecorder(tmp_path / "teleop", auto_record_throttle=0.1)
    s, clock = _session(source_factory, recorder=rec)
    _drive(s, clock, 1, throttle=0.5, actions=["record_toggle"])
    _drive(s, clock, 31, steering=0.3, throttle=0.5)
    _drive(s, clock, 10, throttle=0.05)  # under the deadzone: left out, counted
    _drive(s, clock, 1, throttle=0.5, actions=["new_session"])
    _drive(s, clock, 24, steering=-0.2, throttle=0.4)
    _drive(s, clock, 1, throttle=0.4, actions=["record_stop"])
    first, second = rec.sessions
    assert first.skipped_throttle == 10 and first.frames == 32
    assert second.frames == 25 and second.skipped_throttle == 0
    assert not rec.recording
    assert any("10 left out" in e for e in s.state()["events"])
    images = [m for m in read_bag(first.path) if m.topic == "/image_raw"]
    cars = [m for m in read_bag(first.path) if m.topic == "/cmd_car"]
    assert len(images) == len(cars) == 32
    assert all(abs(m.msg.throttle) > 0.1 for m in cars)
    # Splits named (the names hold the time, so their hash split would vary): no time split.
    report = build_from_bags(
        [first.path, second.path],
        tmp_path / "ds",
        options=BuildOptions(split_overrides={first.name: "train", second.name: "val"}),
        task="drive",
        progress=False,
    )
    assert report.imported == 57
    assert set(report.sessions) == {first.name, second.name}
    assert report.splits == {"train": 32, "val": 25, "test": 0}


def test_a_kill_mid_session_loses_at_most_the_open_chunk(source_factory, tmp_path):
    rec = TeleopRecorder(tmp_path / "teleop")
    s, clock = _session(source_factory, recorder=rec)
    _drive(s, clock, 1, throttle=0.5, actions=["record_start"])
    _drive(s, clock, 79, throttle=0.5)  # 4 s of frames, chunks of 1 s of log time
    killed = tmp_path / "killed"
    shutil.copytree(rec.current.path, killed)  # the files as a SIGKILL would leave them
    kept = recover_bag(killed, tmp_path / "recovered")
    assert kept["/image_raw"] >= 80 - 21
    rec.close()


def test_recorder_refuses_a_bad_deadzone(tmp_path):
    with pytest.raises(UserError, match="auto-record-throttle"):
        TeleopRecorder(tmp_path, auto_record_throttle=1.0)


class HoldingSource:
    """The shared simulator plus RosSource's ``hold_stop``: each state the session tells."""

    def __init__(self, source) -> None:
        self._source = source
        self.told: list[bool] = []

    def __getattr__(self, name):
        return getattr(self._source, name)

    def hold_stop(self, held: bool) -> None:
        self.told.append(held)


def test_every_stop_is_held_on_the_source_at_once_or_from_the_next_tick(source_factory):
    src = HoldingSource(source_factory())
    s = DriveSession(src, TeleopMux(), clock=(clock := Clock()))
    assert src.told == [True]  # no page yet
    cid = _drive(s, clock, 2, throttle=0.5)
    assert src.told == [True, False]
    s.on_message(cid, json.dumps({"throttle": 0.5, "brake": True}))
    assert src.told[-1] is True  # the brake holds on its message, before any tick
    s.on_message(cid, json.dumps({"throttle": 0.5}))
    assert src.told[-1] is True  # released only by a tick that drives
    s.tick()
    assert src.told[-1] is False
    clock.t += 0.6  # the page goes quiet: the tick alone finds the lapsed heartbeat
    s.tick()
    assert src.told[-1] is True and s.state()["stop_reason"] == "stale_input"
    _drive(s, clock, 1, throttle=0.5)
    assert src.told[-1] is False
    assert s.on_message(cid, "{") is not None  # a bad message: held at once
    assert src.told[-1] is True
    _drive(s, clock, 1, throttle=0.5)
    s.disconnect(cid)  # the driving page closes: held at once
    assert src.told == [True, False, True, False, True, False, True, False, True]
    s.close()
    assert src.told[-1] is True
