"""Gamepads: presets onto the canonical SDL order, the reading (deadzone, max throttle,
inversion, deadman, E-stop, actions, disconnect), custom mappings, recordings and the CLI, all
through replayed event sequences (this machine has no /dev/input)."""

from __future__ import annotations

import json

import pytest

from edgedrive.cli import main
from edgedrive.config import ConfigError
from edgedrive.control.teleop import StopReason, TeleopMux
from edgedrive.control.teleop_input import TeleopAction
from edgedrive.errors import UserError
from edgedrive.teleop.events import (
    EV_ABS,
    EV_KEY,
    EV_SYN,
    SYN_DROPPED,
    AbsRange,
    InputEvent,
    Recording,
    ReplaySource,
    load_recording,
    save_recording,
)
from edgedrive.teleop.gamepad import (
    AXES,
    BUTTONS,
    Gamepad,
    GamepadReader,
    apply_deadzone,
    load_mapping,
)
from gamepad_support import PRESETS, QUARTER_LEFT_STEERING, path, recording


def _replay(preset: str, period: float = 0.05, **over):
    """Every reading of the preset's recording, one per period, with the reader."""
    mapping = load_mapping(preset)
    if over:
        mapping = mapping.model_copy(update=over)
    reader = GamepadReader(ReplaySource.from_file(path(preset)), mapping)
    out = []
    while not reader.gone and len(out) < 1000:
        out.append(reader.poll(period))
    return out, reader


def _at(readings, t: float):
    """The last reading at or before ``t`` s."""
    return [r for r in readings if r.stamp <= t + 1e-9][-1]


def test_the_canonical_order_is_sdls() -> None:
    assert BUTTONS[:15] == (
        "a", "b", "x", "y", "back", "guide", "start", "leftstick", "rightstick",
        "leftshoulder", "rightshoulder", "dpup", "dpdown", "dpleft", "dpright",
    )  # fmt: skip
    assert len(BUTTONS) == 21 and BUTTONS[-1] == "touchpad"
    assert AXES == ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")


def test_ps3_is_the_seeds_mapping() -> None:
    m = load_mapping("ps3")
    # axis 3 throttle, axis 0 steering; R2 new session, R1 start recording, L1 stop.
    assert AXES.index(m.throttle) == 3 and AXES.index(m.steering) == 0
    assert m.actions == {
        "righttrigger": TeleopAction.NEW_SESSION,
        "rightshoulder": TeleopAction.RECORD_START,
        "leftshoulder": TeleopAction.RECORD_STOP,
    }


@pytest.mark.parametrize("preset", PRESETS)
def test_each_presets_recording_reads_as_scripted(preset) -> None:
    # The committed file is what the script writes (so the script documents it).
    assert load_recording(path(preset)).events == recording(preset).events
    readings, reader = _replay(preset)
    assert _at(readings, 0.05).throttle == 0.0 and _at(readings, 0.05).steering == 0.0
    assert _at(readings, 0.2).throttle == pytest.approx(1.0)
    r = _at(readings, 0.4)
    assert r.steering == pytest.approx(QUARTER_LEFT_STEERING, abs=0.02) and r.steering > 0
    actions = [a for r in readings for a in r.actions]
    assert actions == [TeleopAction.RECORD_START, TeleopAction.ESTOP, TeleopAction.NEW_SESSION]
    assert reader.pad.unmapped == {"ABS_MISC": 1}
    assert all(r.enabled for r in readings[:-1])
    # Disconnected: disabled, centred, and the mux stops.
    last = readings[-1]
    assert not last.enabled and (last.steering, last.throttle) == (0.0, 0.0)
    assert reader.gone and "disconnected" in reader.gone


@pytest.mark.parametrize("preset", PRESETS)
def test_the_dpad_is_a_button_whether_hat_or_keys(preset) -> None:
    src = ReplaySource.from_file(path(preset))
    pad = Gamepad(load_mapping(preset), src.absinfo)
    for ev in src.rec.events:
        pad.feed(ev)
        if ev.time == 0.8 and ev.type != EV_SYN:
            assert pad.buttons["dpup"] == 1
            assert pad.joy()[1][BUTTONS.index("dpup")] == 1
    assert pad.buttons["dpup"] == 0


def test_through_the_mux_estop_latches_and_disconnect_stops() -> None:
    readings, _ = _replay("ps4")
    mux = TeleopMux()
    cmds = []
    for r in readings:
        mux.human(r)
        cmds.append((r.stamp, mux.step(None, r.stamp), mux.reason))
    moving = [c for t, c, _ in cmds if t < 0.7]
    assert moving[-1].throttle == pytest.approx(1.0)
    assert all(c.throttle == 0.0 and why is StopReason.ESTOP for t, c, why in cmds if t >= 0.7)
    mux.estopped = False  # released: the disconnect still stops it
    mux.human(readings[-1])
    assert mux.step(None, readings[-1].stamp).throttle == 0.0
    assert mux.reason is StopReason.DEADMAN


def test_deadzone_max_throttle_inversion() -> None:
    assert apply_deadzone(0.05, 0.1) == 0.0
    assert apply_deadzone(-1.0, 0.1) == -1.0
    assert apply_deadzone(0.55, 0.1) == pytest.approx(0.5)
    readings, _ = _replay("xbox", max_throttle=0.5, invert_steering=True, invert_throttle=True)
    r = _at(readings, 0.4)
    assert r.throttle == pytest.approx(-0.5)
    assert r.steering == pytest.approx(-QUARTER_LEFT_STEERING, abs=0.02)


def test_a_deadman_enables_only_while_held() -> None:
    m = load_mapping("xbox").model_copy(update={"deadman": "a"})
    src = ReplaySource.from_file(path("xbox"))
    pad = Gamepad(m, src.absinfo)
    for ev in src.rec.events[:8]:
        pad.feed(ev)
    assert not pad.reading(0.35).enabled
    pad.feed(InputEvent(0.36, EV_KEY, 0x130, 1))
    assert pad.reading(0.37).enabled
    pad.feed(InputEvent(0.38, EV_KEY, 0x130, 2))  # the kernel's autorepeat: still held
    assert pad.reading(0.39).enabled
    pad.feed(InputEvent(0.40, EV_KEY, 0x130, 0))
    assert not pad.reading(0.41).enabled


def test_lost_events_are_counted_and_autorepeat_is_no_press() -> None:
    pad = Gamepad(load_mapping("ps3"), {})
    pad.feed(InputEvent(0.0, EV_SYN, SYN_DROPPED, 0))
    pad.feed(InputEvent(0.0, EV_KEY, 0x137, 1))  # BTN_TR: record_start
    pad.feed(InputEvent(0.1, EV_KEY, 0x137, 2))
    pad.feed(InputEvent(0.2, EV_KEY, 0x2C0, 1))  # a code no preset knows
    assert pad.dropped == 1
    assert pad.reading(0.3).actions == (TeleopAction.RECORD_START,)
    assert pad.reading(0.4).actions == ()
    assert pad.unmapped == {"KEY 704": 1}


def test_a_custom_mapping_on_a_preset_fixes_swapped_axes(tmp_path) -> None:
    # DonkeyCar #702: on older kernels a DualShock 4's right stick is ABS_Z/ABS_RZ.
    f = tmp_path / "ps4_old.yaml"
    f.write_text(
        "base: ps4\nname: ps4_old_kernel\n"
        "axes: {ABS_X: leftx, ABS_Y: lefty, ABS_Z: rightx, ABS_RZ: righty, "
        "3: lefttrigger, ABS_RY: righttrigger}\n"
        "deadman: leftshoulder\nactions: {}\n"
    )
    m = load_mapping("custom", f)
    assert m.name == "ps4_old_kernel" and m.deadman == "leftshoulder"
    assert m.axes[0x05] == "righty" and m.axes[0x03] == "lefttrigger"
    assert m.buttons == load_mapping("ps4").buttons  # the rest from the base
    pad = Gamepad(m, {0x05: AbsRange(0, 255)})
    pad.feed(InputEvent(0.0, EV_ABS, 0x05, 0))
    assert pad.axes["righty"] == 1.0


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("base: ps3\nspeed: 3\n", "speed"),
        ("base: ps3\naxes: {ABS_NOPE: leftx}\n", "ABS_NOPE"),
        ("base: ps3\nbuttons: {BTN_SOUTH: jump}\n", "jump"),
        ("base: ps3\nactions: {a: fly}\n", "fly"),
        ("base: ps3\ndeadzone: 1.5\n", "deadzone"),
        ("base: ps3\nestop: a\ndeadman: a\n", "more than one"),
        ("base: ps4\naxes: {ABS_HAT0X: leftx}\n", "d-pad"),
        ("base: ps9\n", "ps9"),
    ],
)
def test_a_bad_mapping_file_names_what_is_wrong(tmp_path, text, named) -> None:
    f = tmp_path / "m.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=named) as err:
        load_mapping("custom", f)
    assert "m.yaml" in str(err.value)


def test_presets_and_custom_need_what_they_need() -> None:
    with pytest.raises(ConfigError, match="unknown gamepad preset"):
        load_mapping("ps5")
    with pytest.raises(ConfigError, match="--mapping"):
        load_mapping("custom")


def test_recordings_round_trip_and_bad_ones_are_refused(tmp_path) -> None:
    rec = recording("f710")
    f = save_recording(rec, tmp_path / "r.json")
    back = load_recording(f)
    assert (back.events, back.absinfo, back.ending) == (rec.events, rec.absinfo, rec.ending)
    with pytest.raises(UserError, match="no such event recording"):
        load_recording(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    for content, why in [
        ("{", "not a readable JSON"),
        (json.dumps({"absinfo": {}, "events": [], "extra": 1}), "unknown key"),
        (json.dumps({"absinfo": {}, "events": [[1, 2]]}), "events"),
        (json.dumps({"absinfo": {}, "events": [[1, 0, 0, 0], [0, 0, 0, 0]]}), "time order"),
        (json.dumps({"absinfo": {"0": [5, 5]}, "events": []}), "maximum"),
    ]:
        bad.write_text(content)
        with pytest.raises(UserError, match=why):
            load_recording(bad)


def test_an_end_recording_ends_without_disconnecting() -> None:
    rec = Recording("pad", {}, [InputEvent(0.0, EV_KEY, 0x130, 1)], "end")
    reader = GamepadReader(ReplaySource(rec), load_mapping("xbox"))
    reader.poll(0.1)
    reader.poll(0.1)
    assert reader.ended and not reader.gone


def test_cli_show_prints_the_mapped_state_and_records(tmp_path, capsys) -> None:
    out = tmp_path / "again.json"
    argv = ["teleop", "gamepad", "--preset", "ps4", "--replay", str(path("ps4")), "--show"]
    assert main([*argv, "--record-events", str(out)]) == 0
    text = capsys.readouterr().out
    assert "righty=+1.00" in text and "buttons: rightshoulder" in text
    assert "actions: record_start" in text and "unmapped: ABS_MISC x1" in text
    assert "device gone" in text and "DISABLED" in text
    # What was read replays the same.
    assert load_recording(out).events == load_recording(path("ps4")).events


def test_cli_without_a_device_lists_them_and_bad_devices_are_one_line(capsys) -> None:
    pytest.importorskip("evdev")
    code = main(["teleop", "gamepad"])
    err = capsys.readouterr()
    assert code in (0, 1)
    assert ("gamepads (--device):" in err.out) or ("no gamepad found" in err.err)
    assert main(["teleop", "gamepad", "--device", "/dev/input/event99"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "/dev/input/event99: no such device" in err


def test_cli_permission_denied_says_what_to_do(monkeypatch, capsys) -> None:
    evdev = pytest.importorskip("evdev")

    def denied(path):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(evdev, "InputDevice", denied)
    assert main(["teleop", "gamepad", "--device", "/dev/input/event0"]) == 1
    err = capsys.readouterr().err
    assert "permission denied" in err and "input' group" in err


def test_cli_refuses_a_bad_option_before_touching_a_device(capsys) -> None:
    assert main(["teleop", "gamepad", "--deadman", "jump", "--device", "/x"]) == 2
    assert "jump" in capsys.readouterr().err


class _FakeEvdevDevice:
    """python-evdev's InputDevice as far as EvdevSource uses it: a pipe for select, queued
    events, and an unplug (ENODEV) on demand."""

    instances: list = []

    def __init__(self, path: str) -> None:
        import os
        from types import SimpleNamespace

        self.fd, self._w = os.pipe()
        self.name = f"Fake pad at {path}"
        self.queue: list = []
        self.unplugged = False
        self._info = SimpleNamespace
        self.closed = False
        _FakeEvdevDevice.instances.append(self)

    def capabilities(self, absinfo: bool = False):
        info = self._info(min=0, max=255)
        return {EV_ABS: [(0x00, info), (0x04, info)], EV_KEY: [0x130]}

    def push(self, t: float, ty: int, code: int, value: int) -> None:
        import os
        from types import SimpleNamespace

        self.queue.append(SimpleNamespace(timestamp=lambda: t, type=ty, code=code, value=value))
        os.write(self._w, b"x")

    def read(self):
        import os

        if self.unplugged:
            raise OSError(19, "No such device")
        os.read(self.fd, 4096)
        out, self.queue = self.queue, []
        return out

    def close(self) -> None:
        self.closed = True


def test_the_live_source_reads_events_and_an_unplug_is_a_disconnect(monkeypatch) -> None:
    evdev = pytest.importorskip("evdev")
    from edgedrive.teleop.events import EvdevSource, list_devices

    monkeypatch.setattr(evdev, "InputDevice", _FakeEvdevDevice)
    monkeypatch.setattr(evdev, "list_devices", lambda: ["/dev/input/event3"])
    assert list_devices() == [("/dev/input/event3", "Fake pad at /dev/input/event3")]
    src = EvdevSource("/dev/input/event7")
    assert src.absinfo == {0x00: AbsRange(0, 255), 0x04: AbsRange(0, 255)}
    reader = GamepadReader(src, load_mapping("ps4"))
    dev = _FakeEvdevDevice.instances[-1]
    assert reader.poll(0.0, now=1.0).throttle == 0.0
    dev.push(1.0, EV_ABS, 0x04, 0)  # right stick up
    dev.push(1.0, EV_SYN, 0, 0)
    r = reader.poll(0.5, now=1.1)
    assert r.throttle == pytest.approx(1.0) and r.enabled
    dev.unplugged = True
    dev.push(1.2, EV_SYN, 0, 0)  # select wakes; the read fails like an unplugged pad's
    r = reader.poll(0.5, now=1.3)
    assert not r.enabled and r.throttle == 0.0
    assert reader.gone and "No such device" in reader.gone
    src.close()
    assert dev.closed
