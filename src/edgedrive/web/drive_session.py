"""The drive app's core: pages' inputs into the mux, the mux's command to the robot, frames out.

:class:`DriveSession` owns the :class:`~edgedrive.control.teleop.TeleopMux`, the source (the
simulator or ROS 2, :mod:`edgedrive.web.sources`), the optional pilot and the teleop recorder.
:meth:`DriveSession.tick` is one camera period: the pilot (in a pilot mode) sees the current
frame, the mux decides, the command is recorded with that frame and sent, and the next frame is
encoded as JPEG for the pages. :meth:`DriveSession.run` calls it in real time; tests call it
directly. Nothing here knows about HTTP: the web layer hands over each page's messages.

Human inputs are stamped on arrival with the session's clock (s, monotonic), not with the
page's clock, so a heartbeat's age never depends on the browser's idea of time. Only one page
drives at a time (the oldest connected); the others watch, and their inputs are counted and
refused. A page that disconnects while driving stops the robot at once; a page that goes quiet
stops it after the mux's heartbeat timeout.

The throttle cap the session starts with (``throttle_cap``, ``edgedrive drive
--max-throttle``) is a hard limit: a page's slider (``max_throttle``) can lower the mux's
limit below it, never raise it above (a higher value is applied as the cap, counted in
``capped_max_throttle`` and answered with an error text). A page's numbers must be JSON
numbers: ``true`` or ``"1"`` for a throttle is a bad message (counted, and a stop).

A source with a ``hold_stop(held)`` method (ROS 2: :class:`~edgedrive.web.ros_source.RosSource`)
is told whether the session stops the robot, for any reason (:func:`device_stop_held` with
``any_stop``: no page, a lapsed heartbeat, the driving page gone, a bad message, the brake, the
E-stop, a pilot mode without a pilot output), on each change: from :meth:`DriveSession.tick`
(so a page that goes quiet is caught without any page message), and at once from a page's
message that presses the E-stop or the brake, a bad message or the driving page closing. The
release comes from the first tick that drives again. A pilot node fed by this session holds
its stop on that (its ``estop_topics``), since it takes every command as a live human.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Annotated, Any, Protocol

import cv2
from pydantic import BeforeValidator, Field, ValidationError

from edgedrive.config import StrictModel, format_validation_error
from edgedrive.control.teleop import STOP, TeleopMux, device_stop_held
from edgedrive.control.teleop_input import DriveMode, TeleopAction, TeleopInput
from edgedrive.data.teleop_record import TeleopRecorder
from edgedrive.perception.preprocess import to_bgr
from edgedrive.types import CarCommand
from edgedrive.web.sources import Frame, Source

MAX_MESSAGE_BYTES = 4096  # a page's control message is ~150 bytes; anything larger is refused
MAX_MESSAGE_DEPTH = 4  # the message is an object holding a list (depth 2); deeper is refused
TOPDOWN_PERIOD_S = 0.2  # the top-down view is redrawn about this often (s)

_PILOT_MODE_ACTIONS = {
    TeleopAction.MODE_LOCAL_ANGLE: DriveMode.LOCAL_ANGLE,
    TeleopAction.MODE_LOCAL: DriveMode.LOCAL,
}


class Pilot(Protocol):
    """What the session needs of a pilot (edgedrive.perception.pilot.PilotDriver has it):
    ``predict(bgr)`` returns an object with steering, throttle (None: steering only), valid."""

    def predict(self, frame: Any) -> Any: ...


def _json_number(value: Any) -> Any:
    """A JSON number as it came; a boolean or a string (``true``, ``"1"``) is not one."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"expected a number, got {type(value).__name__} {value!r}")
    return value


#: A float field of a page message: a JSON number only (pydantic's lax mode takes true and "1").
Number = Annotated[float, BeforeValidator(_json_number)]


class PageInput(StrictModel):
    """One control message from a page (JSON text over the websocket), sent every ~100 ms.

    steering, throttle: [-1, 1] (steering > 0 left). brake: held brake. actions: button
    requests (TeleopAction values). max_throttle: the slider, [0, 1], when it changed.
    """

    steering: Number = Field(0.0, ge=-1.0, le=1.0)
    throttle: Number = Field(0.0, ge=-1.0, le=1.0)
    brake: bool = Field(False, strict=True)
    actions: tuple[TeleopAction, ...] = Field((), max_length=16)
    max_throttle: Number | None = Field(None, ge=0.0, le=1.0)


class BadMessage(ValueError):
    """A page's message that is not a valid :class:`PageInput`; the text says why."""


def json_depth(text: str | bytes, limit: int) -> int:
    """How deep the arrays and objects of JSON ``text`` nest (brackets inside strings do not
    count), scanning no further than the first point past ``limit``: a cheap check before
    ``json.loads``, whose recursion a 1500-deep message exhausts (RecursionError)."""
    s = text.decode("utf-8", "replace") if isinstance(text, bytes) else text
    depth = deepest = 0
    in_string = escaped = False
    for ch in s:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > limit:
                    break
        elif ch in "]}":
            depth -= 1
    return deepest


def parse_page_input(text: str | bytes) -> PageInput:
    """A page message parsed and checked; :class:`BadMessage` naming the field otherwise.
    Size (UTF-8 bytes) and nesting are refused before the JSON is parsed."""
    size = len(text.encode("utf-8", "surrogatepass")) if isinstance(text, str) else len(text)
    if size > MAX_MESSAGE_BYTES:
        raise BadMessage(f"message of {size} bytes: the limit is {MAX_MESSAGE_BYTES}")
    if (depth := json_depth(text, MAX_MESSAGE_DEPTH)) > MAX_MESSAGE_DEPTH:
        raise BadMessage(
            f"JSON nested more than {MAX_MESSAGE_DEPTH} deep (at least {depth}): a control "
            "message is one object holding at most a list"
        )
    try:
        data = json.loads(text)
    except (ValueError, UnicodeDecodeError, RecursionError) as err:
        raise BadMessage(f"not JSON: {err}") from None
    if not isinstance(data, dict):
        raise BadMessage(f"expected a JSON object, got {type(data).__name__}")
    try:
        return PageInput.model_validate(data)
    except ValidationError as err:
        raise BadMessage(format_validation_error("message", err)) from None


class DriveSession:
    """One robot driven from pages. See the module docstring.

    pilot: None, or an object with ``predict`` (see :class:`Pilot`); a steering-only pilot
    allows ``local_angle`` only. recorder: None disables recording. clock: s, monotonic.
    throttle_cap: the hard |throttle| limit in [0, 1] (None: the mux's ``max_throttle``
    at start); the mux's limit never goes above it.
    """

    def __init__(
        self,
        source: Source,
        mux: TeleopMux | None = None,
        pilot: Pilot | None = None,
        recorder: TeleopRecorder | None = None,
        *,
        pilot_steering_only: bool = False,
        clock: Callable[[], float] = time.monotonic,
        jpeg_quality: int = 80,
        throttle_cap: float | None = None,
    ) -> None:
        self.source = source
        self.mux = mux if mux is not None else TeleopMux()
        cap = self.mux.max_throttle if throttle_cap is None else float(throttle_cap)
        if not 0.0 <= cap <= 1.0:  # NaN too
            raise ValueError(f"throttle_cap must be in [0, 1], got {throttle_cap}")
        self.throttle_cap = cap
        self.mux.max_throttle = min(self.mux.max_throttle, cap)
        self.pilot = pilot
        self.pilot_steering_only = pilot_steering_only
        self.recorder = recorder
        self.clock = clock
        self.jpeg_quality = jpeg_quality
        self._lock = threading.RLock()
        self._clients: list[int] = []
        self._next_client = 1
        self.counts = {
            "messages": 0, "bad_messages": 0, "refused_inputs": 0, "overruns": 0,
            "capped_max_throttle": 0,
        }  # fmt: skip
        self.events: deque[str] = deque(maxlen=8)
        self.last_error = ""
        self.steps = 0
        self.pilot_output: dict[str, Any] | None = None
        self.camera_jpeg: bytes = b""
        self.topdown_jpeg: bytes = b""
        self.frame_seq = 0
        self.topdown_seq = 0
        self._topdown_every = max(1, round(TOPDOWN_PERIOD_S / source.period_s))
        self._frame: Frame = source.first()
        self._publish(self._frame)
        self._stop_told: bool | None = None
        self._tell_stop()

    # --- pages ------------------------------------------------------------------------------

    def pilot_modes(self) -> dict[str, str]:
        """Each pilot mode that cannot be chosen, and why (for the page's tooltips)."""
        if self.pilot is None:
            why = "no pilot: start edgedrive drive with --model PILOT.onnx"
            return {DriveMode.LOCAL_ANGLE.value: why, DriveMode.LOCAL.value: why}
        if self.pilot_steering_only:
            return {DriveMode.LOCAL.value: "this pilot predicts steering only: use local_angle"}
        return {}

    def connect(self) -> int:
        """A new page; its id. The oldest connected page drives."""
        with self._lock:
            cid = self._next_client
            self._next_client += 1
            self._clients.append(cid)
            return cid

    def controller(self) -> int | None:
        with self._lock:
            return self._clients[0] if self._clients else None

    def disconnect(self, cid: int) -> None:
        """A page went away; if it was driving, stop now (a released deadman)."""
        with self._lock:
            driving = self.controller() == cid
            if cid in self._clients:
                self._clients.remove(cid)
            if driving:
                self.mux.human(TeleopInput(0.0, 0.0, self.clock(), enabled=False, source="page"))
                self.events.append("the driving page closed: stop")
                self._tell_stop(at_once=True)

    def on_message(self, cid: int, text: str | bytes) -> str | None:
        """Handle one page message; an error text for the page, or None."""
        with self._lock:
            self.counts["messages"] += 1
            if self.controller() != cid:
                self.counts["refused_inputs"] += 1
                return "another page is driving: this one only watches"
            try:
                msg = parse_page_input(text)
            except BadMessage as err:
                # A page that sends garbage is not a live driver: stop until a good message.
                self.counts["bad_messages"] += 1
                self.last_error = str(err)
                self.mux.human(TeleopInput(0.0, 0.0, self.clock(), enabled=False, source="page"))
                self._tell_stop(at_once=True)
                return str(err)
            return self._apply(msg)

    def _apply(self, msg: PageInput) -> str | None:
        refused = self.pilot_modes()
        actions: list[TeleopAction] = []
        error = None
        for a in msg.actions:
            mode = _PILOT_MODE_ACTIONS.get(a)
            if mode is not None and mode.value in refused:
                error = f"{mode.value}: {refused[mode.value]}"
                continue
            actions.append(a)
        if msg.max_throttle is not None:
            if msg.max_throttle > self.throttle_cap:  # the slider only lowers the hard limit
                self.counts["capped_max_throttle"] += 1
                error = (
                    f"max_throttle {msg.max_throttle:g} is above this session's limit "
                    f"{self.throttle_cap:g} (edgedrive drive --max-throttle): "
                    f"{self.throttle_cap:g} applied"
                )
            self.mux.max_throttle = min(msg.max_throttle, self.throttle_cap)
        inp = TeleopInput(
            msg.steering,
            msg.throttle,
            self.clock(),
            brake=msg.brake,
            actions=tuple(actions),
            source="page",
        )
        for action in self.mux.human(inp):
            self._record_action(action)
        self._hold_if_stopping(inp.brake)
        return error

    def _tell_stop(self, at_once: bool = False) -> None:
        """Tell the source whether the robot is stopped, when that changed. From a tick (and
        at start and close) the mux's step decides both ways. From a page's message
        (``at_once``: the mux will stop on its next step) it only holds: a release always
        waits for a tick that drives."""
        tell = getattr(self.source, "hold_stop", None)
        held = at_once or device_stop_held(self.mux, any_stop=True)
        if tell is not None and held != self._stop_told:
            self._stop_told = held
            tell(held)

    def _hold_if_stopping(self, stopping: bool) -> None:
        if stopping or self.mux.estopped:
            self._tell_stop(at_once=True)

    def _record_action(self, action: TeleopAction) -> None:
        rec = self.recorder
        if rec is None:
            self.events.append("recording is off: start edgedrive drive with --record-dir DIR")
            return
        before = rec.current
        if action is TeleopAction.RECORD_START:
            rec.start()
        elif action is TeleopAction.RECORD_STOP:
            rec.stop()
        elif action is TeleopAction.RECORD_TOGGLE:
            rec.toggle()
        elif action is TeleopAction.NEW_SESSION:
            rec.new_session()
        if before is not None and before is not rec.current:
            self.events.append(_closed_line(before, rec.auto_record_throttle))
        if rec.current is not None and rec.current is not before:
            self.events.append(f"recording {rec.current.name}")

    # --- the loop ---------------------------------------------------------------------------

    def _run_pilot(self, frame: Frame) -> CarCommand | None:
        if self.pilot is None or self.mux.mode is DriveMode.USER or frame.image is None:
            self.pilot_output = None
            return None
        img = frame.image
        out = self.pilot.predict(to_bgr(img.data, img.encoding, img.width, img.height))
        throttle = out.throttle if out.throttle is not None else math.nan
        if not out.valid:
            steering = throttle = math.nan  # the mux stops on a non-finite pilot
        else:
            steering = out.steering
        self.pilot_output = {
            "steering": steering,
            "throttle": out.throttle,
            "valid": bool(out.valid),
            "latency_ms": 1e3 * float(getattr(out, "latency_s", math.nan)),
        }
        if self.mux.mode is DriveMode.LOCAL_ANGLE and out.valid:
            throttle = 0.0  # unused in local_angle: the human's throttle drives
        return CarCommand(steering, throttle)

    def tick(self) -> CarCommand:
        """One camera period: decide, record, send; the command sent (the mux's)."""
        with self._lock:
            frame = self._frame
            pilot = self._run_pilot(frame)
            cmd = self.mux.step(pilot, self.clock())
            self._tell_stop()  # before the command: a pilot hears the stop first
            sent = self.source.command(cmd)
            if self.recorder is not None:
                self.recorder.write(
                    frame.stamp, frame.image, sent, self.mux.mode, frame.odom, frame.truth
                )
        nxt = self.source.step(cmd)
        with self._lock:
            self._frame = nxt
            self.steps += 1
        self._publish(nxt)
        return cmd

    def _publish(self, frame: Frame) -> None:
        if frame.image is not None:
            img = frame.image
            bgr = to_bgr(img.data, img.encoding, img.width, img.height)
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if ok:
                self.camera_jpeg = buf.tobytes()
                self.frame_seq += 1
        if self.steps % self._topdown_every == 0:
            top = self.source.topdown()
            if top is not None:
                ok, buf = cv2.imencode(".jpg", top, [cv2.IMWRITE_JPEG_QUALITY, 75])
                if ok:
                    self.topdown_jpeg = buf.tobytes()
                    self.topdown_seq += 1

    def run(self, stop: threading.Event) -> None:
        """Tick every ``source.period_s`` of the clock until ``stop`` is set; a late tick
        (the CPU fell behind) is counted in ``counts['overruns']`` and the schedule restarts."""
        period = self.source.period_s
        next_t = self.clock()
        try:
            while not stop.is_set():
                self.tick()
                next_t += period
                wait = next_t - self.clock()
                if wait < -period:
                    self.counts["overruns"] += 1
                    next_t = self.clock()
                elif wait > 0:
                    stop.wait(wait)
        except Exception as err:
            # The robot is stopped by close(); the pages say why nothing moves any more.
            self.last_error = f"the drive loop stopped: {type(err).__name__}: {err}"
            self.events.append(self.last_error)
            raise
        finally:
            self.close()

    def close(self) -> None:
        """Stop the robot and close the open recording session."""
        with self._lock:
            self.mux.human(TeleopInput(0.0, 0.0, self.clock(), enabled=False, source="shutdown"))
            self.mux.step(None, self.clock())
            self._tell_stop()
            if self.recorder is not None:
                rec = self.recorder
                cur = rec.current
                rec.close()
                if cur is not None:
                    self.events.append(_closed_line(cur, rec.auto_record_throttle))
        self.source.close()

    def state(self) -> dict[str, Any]:
        """Everything the page shows (JSON-ready)."""
        with self._lock:
            frame = self._frame
            speed = frame.speed_m_s
            st: dict[str, Any] = {
                **self.mux.state(),
                "speed_m_s": speed if math.isfinite(speed) else None,
                "stamp_s": frame.stamp,
                "steps": self.steps,
                "source": self.source.name,
                "pilot": self.pilot is not None,
                "pilot_output": self.pilot_output,
                "pilot_modes_disabled": self.pilot_modes(),
                "pages": len(self._clients),
                "throttle_cap": self.throttle_cap,
                "recording_enabled": self.recorder is not None,
                "events": list(self.events),
                "last_error": self.last_error,
                **self.counts,
                **{k: v for k, v in frame.extra.items()},
            }
            if self.recorder is not None:
                st.update(self.recorder.state())
            else:
                st.update({"recording": False, "session": "", "frames_recorded": 0})
            return _json_ready(st)

    def command(self) -> CarCommand:
        """The last command the mux gave (what the robot is doing)."""
        with self._lock:
            return self.mux.command if self.steps else STOP


def _json_ready(value: Any) -> Any:
    """``value`` with every non-finite float as None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    return value


def _closed_line(counts, limit: float | None) -> str:
    line = f"closed {counts.name}: {counts.frames} frames"
    if limit is not None:
        line += f", {counts.skipped_throttle} left out at |throttle| <= {limit:g}"
    if counts.dropped:
        line += f", {counts.dropped} messages dropped by the writer"
    return line
