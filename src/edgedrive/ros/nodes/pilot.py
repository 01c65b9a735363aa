"""``pilot``: camera frames in, the motors' command out, through DonkeyCar's modes (the Donkey car).

Subscribes ``image_raw`` (sensor_msgs/Image) and ``image_raw/compressed`` (CompressedImage)
and ``teleop`` (edgedrive_msgs/CarCommand: the human's steering and throttle from any teleop
device, normalised, steering > 0 left). Each frame is one run of
:class:`~edgedrive.perception.pilot.PilotDriver` (``model``: a pilot ONNX file; its
preprocessing comes from the file's metadata), then one step of
:class:`~edgedrive.control.teleop.TeleopMux`, whose command goes out:

* ``cmd_type: twist`` or ``twist_stamped`` (a differential drive; :mod:`edgedrive.ros.velocity`):
  a Twist (TwistStamped: stamped with this node's clock in ``base_link``) on ``cmd_vel_in``, the
  collision monitor's input, with ``linear.x = throttle * max_linear`` (m/s) and ``angular.z =
  steering * max_angular`` (rad/s);
* ``cmd_type: car`` (the Donkey car): edgedrive_msgs/CarCommand on ``cmd_car``. (``output:
  twist|car``, the older name, is still accepted.) The collision
  monitor node speaks Twist, so for a car the node can run the core
  :class:`~edgedrive.control.collision.CollisionMonitor` itself: with ``collision_profile``
  (``front_sector``, ``zones`` or a YAML file) it subscribes ``scan`` and judges each command
  as the Twist above, on this node's clock; the verdict's ratio scales the throttle (the
  steering, and so the arc, stays) and a stop, a stale scan or no scan yet give the zero
  command.

``mode`` (``user``, ``local_angle``, ``local``), ``ai_throttle_mult`` and ``max_throttle`` can
be changed while running (``ros2 param set``, or rclpy's SetParameters service). A
steering-only model gets its throttle from ``throttle_policy``: ``constant`` (``throttle``),
``curvature`` (``throttle`` at steering 0 down to ``throttle_min`` at full lock) or
``joystick`` (the human's throttle, 0 once ``teleop_timeout`` s old). ``~/state``
(std_msgs/String, JSON) carries the mux's state and the pilot's output after every frame.

The human's teleop stream is the safety link, as the mux's heartbeat: no ``teleop`` message
for ``teleop_timeout`` s means stop in every mode. ``teleop_required: false`` drops that link
(a neutral, enabled reading is assumed on every frame) for the simulator, where nobody holds
a deadman; never on a robot.

E-stop without waiting for the heartbeat: ``estop_topics`` (comma-separated, default
``estop``; "" none) are std_msgs/Bool inputs (:mod:`edgedrive.ros.estop`: reliable, transient
local, so a node started late sees a held stop at once). True on any of them publishes the zero
command in that callback, not on the next frame, and the car stays stopped in every mode, frames
and teleop messages notwithstanding, until every topic that said True says False (the mux's
:meth:`~edgedrive.control.teleop.TeleopMux.hold_estop`). The count and the holders are in
/diagnostics' message and ``~/state`` (``estops``, ``estop_by``). A stop held before this
node started reaches it only after discovery, and frames can come first, so the node sends
the zero command while a topic's state may still be on its way (``estop_wait`` s from the
first frame, and from a topic's first publisher: :class:`~edgedrive.ros.estop.UnheardEstops`;
``~/state``'s ``estop_waiting``).

Start-up: the model's self-check (``perception.selfcheck``) runs when the node loads it; a
model whose stored reference frames come out differently on this CPU is refused, logged and
the node exits 1 without ever commanding the robot (the message names the model, the frame,
the output and the deviation). A model without reference frames is driven, with a warning.

Safety: a non-finite model output (in ``local`` and ``local_angle``; in ``user`` the pilot
does not drive), a frame that cannot be decoded or has the wrong size (counted by reason in
/diagnostics, never a crash), and no frame for ``image_timeout`` s (then a zero command every
``watchdog_period`` s) all give the zero command; so do shutdown
and a crash (the runner's ``on_stop``). A frame more than :data:`MAX_FRAME_SCALE` times the
model's camera size on either side (``too_large``) is refused from its header, before
decoding. With ``collision_profile``, a scan stamped more than ``future_tolerance`` s ahead of
this node's clock is never used, and a bad scan stops the car until a good one. Every timing,
speed and throttle parameter has a bounded range (``ranges``); a value outside it, or NaN,
refuses to start the node. Times are on this node's clock (simulated under ``use_sim_time``).

In one process with the camera (``edgedrive node camera+pilot``) the camera node hands each
frame over directly, on its thread (:mod:`edgedrive.ros.intra`); a lock keeps the teleop,
E-stop, scan, parameter and watchdog callbacks out while a frame is handled.
"""

from __future__ import annotations

import functools
import json
import math
import threading
import time
from typing import Any

import cv2

from edgedrive import messages as m
from edgedrive.control.teleop_input import DriveMode, TeleopInput
from edgedrive.errors import UserError
from edgedrive.perception.jpeg import FrameTooLarge
from edgedrive.ros.estop import ESTOP_WAIT_S
from edgedrive.ros.interfaces import import_msgs
from edgedrive.ros.lost_frames import subscribe_camera
from edgedrive.ros.msgs import rclpy_classes
from edgedrive.ros.qos import command_qos, image_qos, sensor_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.ros.velocity import VelocityType, resolve_cmd_type
from edgedrive.ros.velocity import car_to_twist as _car_to_twist
from edgedrive.ros.velocity_io import VelocityPublisher
from edgedrive.ros.watchdog import stop_when_stale
from edgedrive.types import CarCommand, Image, Twist

CAR_STOP = CarCommand(0.0, 0.0)
OUTPUTS = tuple(str(k) for k in VelocityType)
#: A frame may be this many times the model's camera size on each side, the largest factor a
#: JPEG decodes down by (a 1280x960 camera for a 160x120 model); a larger one is refused before
#: decoding (a 960x544 model's frames stay under 7680x4352 px, 100 MB decoded).
MAX_FRAME_SCALE = 8

#: The ranges of the pilot nodes' number parameters (``pilot``, ``predict_service``).
PILOT_RANGES = {
    "threads": Range(1, 64),
    "max_linear": Range(0.01, 20.0, "m/s"),
    "max_angular": Range(0.01, 50.0, "rad/s"),
    "ai_throttle_mult": Range(0.0, 5.0),
    "max_throttle": Range(0.0, 1.0),
    "throttle": Range(0.0, 1.0),
    "throttle_min": Range(0.0, 1.0),
    "teleop_timeout": Range(0.01, 10.0, "s"),
    "image_timeout": Range(0.01, 10.0, "s"),
    "watchdog_period": Range(0.005, 1.0, "s"),
    "future_tolerance": Range(0.0, 5.0, "s"),
    "estop_wait": Range(0.0, 10.0, "s"),
}


def max_frame_of(spec: Any) -> tuple[int, int]:
    """The largest frame (w, h px) a pilot whose :class:`~edgedrive.perception.pilot.PilotSpec`
    is ``spec`` takes."""
    return (MAX_FRAME_SCALE * spec.camera_width, MAX_FRAME_SCALE * spec.camera_height)


def throttle_policy(params: dict[str, Any]) -> Any:
    """The throttle policy the parameters name (``throttle_policy``, ``throttle``,
    ``throttle_min``, ``teleop_timeout``), for steering-only models."""
    from edgedrive.control.throttle import make_throttle_policy

    name = str(params["throttle_policy"])
    if name == "constant":
        return make_throttle_policy(name, value=float(params["throttle"]))
    if name == "curvature":
        return make_throttle_policy(
            name,
            max_throttle=float(params["throttle"]),
            min_throttle=float(params["throttle_min"]),
        )
    if name == "joystick":
        return make_throttle_policy(name, timeout_s=float(params["teleop_timeout"]))
    return make_throttle_policy(name)  # an unknown name: its error lists the choices


def load_pilot(adapter: NodeAdapter, model: str, threads: int) -> Any:
    """The node's :class:`~edgedrive.perception.pilot.PilotDriver`, its start-up self-check
    logged on ``adapter``'s node; a model the check refuses raises
    :class:`~edgedrive.perception.selfcheck.SelfCheckError` after logging why."""
    import warnings

    from edgedrive.perception.pilot import PilotDriver
    from edgedrive.perception.selfcheck import SelfCheckError

    log = adapter.node.get_logger()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            driver = PilotDriver(model, threads=threads)
    except SelfCheckError as err:
        log.error(f"refusing to drive: {err}")
        raise
    for w in caught:
        log.warn(str(w.message))
    if driver.selfcheck is not None:
        log.info(driver.selfcheck.describe(model))
    return driver


def car_to_twist(cmd: CarCommand, max_linear: float, max_angular: float) -> Twist:
    """A normalised car command as a differential drive's Twist (m/s, rad/s)."""
    return _car_to_twist(cmd, max_linear, max_angular)


class PilotNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "pilot"
    defaults = {
        "model": "",  # a pilot ONNX file (`edgedrive export pilot`)
        "threads": 1,  # ONNX Runtime intra-op threads
        "cmd_type": "",  # twist | twist_stamped (cmd_vel_in) | car (cmd_car); "": twist
        "output": "",  # the older name of cmd_type (twist or car)
        "max_linear": 0.3,  # m/s at throttle 1 (output twist)
        "max_angular": 2.0,  # rad/s at steering 1 (output twist)
        "mode": "local",  # user, local_angle or local; changeable while running
        "ai_throttle_mult": 1.0,  # scales the pilot's throttle in local mode
        "max_throttle": 1.0,  # clamps |throttle| in every mode
        "throttle_policy": "constant",  # steering-only models: constant, curvature, joystick
        "throttle": 0.2,  # constant's value; curvature's throttle at steering 0
        "throttle_min": 0.1,  # curvature's throttle at full lock
        "teleop_required": True,  # False: no human heartbeat needed (the simulator only)
        "teleop_timeout": 0.5,  # s: an older human reading stops the robot
        "image_timeout": 0.25,  # s without a frame -> zero command
        "watchdog_period": 0.05,  # s
        "image_qos": "sensor",  # sensor (a camera's best effort) or reliable (a lock-step sim)
        "collision_profile": "",  # output car: a collision profile judged in this node ("": off)
        "estop_topics": "estop",  # std_msgs/Bool stop inputs, comma-separated ("": none)
        "estop_wait": ESTOP_WAIT_S,  # s to wait for an E-stop topic's latched state at start
        "future_tolerance": 0.2,  # s a scan's stamp may be ahead (collision_profile)
    }
    ranges = PILOT_RANGES
    RUNTIME = ("mode", "ai_throttle_mult", "max_throttle")

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from rcl_interfaces.msg import SetParametersResult
        from std_msgs.msg import String

        from edgedrive.control.teleop import TeleopMux

        p = self.params
        # A camera composed into this process runs _handle on its own thread: this lock keeps
        # the executor's callbacks (teleop, E-stop, scan, parameters, watchdog) out meanwhile.
        self._lock = threading.Lock()
        if not p["model"]:
            raise UserError("pilot: parameter model is empty; give a pilot ONNX file")
        self.kind = resolve_cmd_type(self.node.get_name(), p, VelocityType.TWIST)
        self.driver = load_pilot(self, str(p["model"]), int(p["threads"]))
        self.policy = None if self.driver.spec.has_throttle else throttle_policy(p)
        self.max_frame = max_frame_of(self.driver.spec)
        self.mux = TeleopMux(
            mode=_mode(p["mode"]),
            max_throttle=float(p["max_throttle"]),
            ai_throttle_mult=float(p["ai_throttle_mult"]),
            heartbeat_timeout_s=float(p["teleop_timeout"]),
        )
        self._result = SetParametersResult
        self.node.add_on_set_parameters_callback(self._on_params)
        self.classes = rclpy_classes()
        msgs = import_msgs().msg
        self.car = self.kind is VelocityType.CAR
        self.cmd_pub = VelocityPublisher(
            self,
            "cmd_car" if self.car else "cmd_vel_in",
            self.kind,
            float(p["max_linear"]),
            float(p["max_angular"]),
        )
        self.state_pub = self.node.create_publisher(String, "~/state", command_qos())
        self.node.create_subscription(msgs.CarCommand, "teleop", self._on_teleop, command_qos())
        from edgedrive.ros.estop import subscribe_estops, topic_list

        self.estop_topics = topic_list(p["estop_topics"])
        self.unheard = subscribe_estops(
            self.node, self.estop_topics, self._on_estop, float(p["estop_wait"])
        )
        self.monitor = self.last_verdict = None
        if p["collision_profile"]:
            if not self.car:
                raise UserError(
                    f"pilot: collision_profile is for cmd_type car; with cmd_type {self.kind}, "
                    "run the collision_monitor node on cmd_vel_in (the pilot profile does)"
                )
            from sensor_msgs.msg import LaserScan

            from edgedrive.control.collision import CollisionMonitor, load_collision_config

            self.monitor = CollisionMonitor(
                load_collision_config(str(p["collision_profile"])),
                max_linear=float(p["max_linear"]),
                max_angular=float(p["max_angular"]),
                future_tolerance_s=float(p["future_tolerance"]),
            )
            self.node.create_subscription(LaserScan, "scan", self._on_scan, sensor_qos())
        self.teleop_required = bool(p["teleop_required"])
        self.last_output: Any = None
        self.watchdog = stop_when_stale(
            self, float(p["image_timeout"]), float(p["watchdog_period"]), self._stale_stop
        )
        # Last: a camera composed into this process hands frames over from now on.
        frames = image_qos(str(p["image_qos"]))
        subscribe_camera(
            self.node, self._on_image, self._on_jpeg, frames, self.telemetry, self._on_local
        )

    # --- parameters while running ----------------------------------------------------------

    def _on_params(self, params: list[Any]) -> Any:
        try:
            for prm in params:
                fixed = prm.name in self.defaults and prm.name not in self.RUNTIME
                if fixed and prm.value != self.params[prm.name]:
                    raise UserError(f"{prm.name} is read at start only (restart the node)")
            for prm in params:  # checked first, applied only when all are valid
                if prm.name == "mode":
                    _mode(prm.value)
                elif prm.name == "max_throttle" and not 0.0 <= float(prm.value) <= 1.0:
                    raise UserError(f"max_throttle must be in [0, 1], got {prm.value}")
                elif prm.name == "ai_throttle_mult" and not (
                    math.isfinite(float(prm.value)) and float(prm.value) >= 0.0
                ):
                    raise UserError(f"ai_throttle_mult must be >= 0, got {prm.value}")
        except (UserError, TypeError, ValueError) as err:
            return self._result(successful=False, reason=str(err))
        with self._lock:
            self._apply(params)
        self.node.get_logger().info(f"now: {json.dumps(self.mux.state())}")
        return self._result(successful=True)

    def _apply(self, params: list[Any]) -> None:
        for prm in params:
            if prm.name == "mode":
                self.mux.set_mode(_mode(prm.value))
            elif prm.name == "max_throttle":
                self.mux.max_throttle = float(prm.value)
            elif prm.name == "ai_throttle_mult":
                self.mux.ai_throttle_mult = float(prm.value)
            if prm.name in self.params:
                self.params[prm.name] = prm.value

    # --- inputs ----------------------------------------------------------------------------

    def _on_teleop(self, msg: Any) -> None:
        # Stamped on arrival with this node's clock: the device's clock may be another machine's.
        try:
            inp = TeleopInput(float(msg.steering), float(msg.throttle), self.now(), source="teleop")
        except (TypeError, ValueError):
            self.telemetry.on_drop("bad_teleop")
            return
        with self._lock:
            self.mux.human(inp)

    def _on_estop(self, topic: str, msg: Any) -> None:
        with self._lock:
            was = self.mux.holders()
            if self.mux.hold_estop(topic, bool(msg.data)):
                # Now, not on the next frame: at 2 m/s a 50 ms frame period is 0.1 m.
                self.publish(self.mux.step(None, self.now()))
            now = self.mux.holders()
        if now != was:
            log = self.node.get_logger()
            if now:
                log.warn(f"E-stop held by {', '.join(now)} ({self.mux.estops} since start)")
            else:
                log.info(f"E-stop released by {topic}")

    def _on_scan(self, msg: Any) -> None:
        from edgedrive.control.collision import ScanRejected

        try:
            with self._lock:
                self.monitor.update_scan(m.scan_from_msg(msg), self.now())
        except ScanRejected as err:  # counted; a bad scan stops the car until a good one
            self.telemetry.on_drop(err.reason)
            self.node.get_logger().warn(
                f"scan dropped ({err.reason}): {err}", throttle_duration_sec=2
            )

    def _on_image(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_msg, msg, max_size=self.max_frame)
        with self._lock:
            self._handle(decode, "bad_image")

    def _on_jpeg(self, msg: Any) -> None:
        decode = functools.partial(m.image_from_jpeg_msg, msg, max_size=self.max_frame)
        with self._lock:
            self._handle(decode, "bad_jpeg")

    def _on_local(self, img: Image) -> None:
        """A frame from a camera node in this process, on its thread (:mod:`edgedrive.ros.intra`)."""
        with self._lock:
            self._handle(lambda: img, "bad_image")

    def _stale_stop(self) -> None:
        with self._lock:
            self.publish(CAR_STOP)

    def _handle(self, decode: Any, reason: str) -> None:
        """One frame, ``decode()`` giving its pixels; the caller holds the lock."""
        t0 = time.perf_counter()
        self.telemetry.on_input()
        now = self.now()
        self.watchdog.arrived(now)
        try:
            out = self.driver.predict(decode())
        except (ValueError, cv2.error) as err:  # undecodable, wrong encoding or size: a stop
            reason = "too_large" if isinstance(err, FrameTooLarge) else reason
            self.telemetry.on_drop(reason)
            self.node.get_logger().warn(f"frame dropped ({reason}): {err}", throttle_duration_sec=2)
            self.publish(CAR_STOP)
            return
        self.last_output = out
        if not out.valid:
            self.telemetry.on_drop("nonfinite_output")
        if not self.teleop_required:
            self.mux.human(TeleopInput(0.0, 0.0, now, source="teleop_not_required"))
        cmd = self.mux.step(self._pilot_command(out, now), now)
        waiting = self.unheard.waiting()
        if waiting:  # a stop held before this node started may still be on its way
            cmd = CAR_STOP
        self.publish(cmd)
        self._publish_state(out, waiting)
        self.telemetry.on_processed(time.perf_counter() - t0)

    def _pilot_command(self, out: Any, now: float) -> CarCommand:
        if not out.valid:
            return CarCommand(math.nan, math.nan)  # the mux stops on it in a pilot mode
        if out.throttle is not None:
            return CarCommand(out.steering, out.throttle)
        human = self.mux.last_input
        fresh = human is not None and now - human.stamp <= self.mux.heartbeat_timeout_s
        throttle = self.policy.throttle(out.steering, now, human.throttle if fresh else None)
        return CarCommand(out.steering, throttle)

    # --- outputs ---------------------------------------------------------------------------

    def publish(self, cmd: CarCommand) -> None:
        # A Twist type converts at max_linear / max_angular (VelocityPublisher's scales).
        self.cmd_pub.publish(self._guarded(cmd) if self.car else cmd)

    def _guarded(self, cmd: CarCommand) -> CarCommand:
        """``cmd`` after the in-node collision monitor (unchanged when there is none)."""
        if self.monitor is None or cmd == CAR_STOP:
            return cmd
        p = self.params
        twist = car_to_twist(cmd, float(p["max_linear"]), float(p["max_angular"]))
        verdict = self.monitor.step(twist, self.now())
        self.last_verdict = verdict
        if verdict.stopped:
            return CAR_STOP
        return CarCommand(cmd.steering, cmd.throttle * verdict.ratio)

    def _publish_state(self, out: Any, waiting: list[str]) -> None:
        from std_msgs.msg import String

        state = {
            "stamp": self.now(),
            **self.mux.state(),
            "estop_waiting": waiting,
            "pilot_steering": out.steering,
            "pilot_throttle": out.throttle,
            "pilot_valid": out.valid,
            "inference_ms": 1000.0 * out.latency_s,
        }
        v = self.last_verdict
        if v is not None:
            state["collision"] = {"action": v.action, "ratio": v.ratio, "reason": v.reason}
        self.state_pub.publish(String(data=json.dumps(state)))

    def health(self) -> tuple[bool, str]:
        ok, message = self.watchdog.health(self.now())
        if not ok:
            return ok, message
        reason = str(self.mux.reason)
        if self.mux.estopped:  # also between frames, before the mux's next step says so
            reason = f"estop (held by {', '.join(self.mux.holders())})"
        elif self.unheard.start is not None and (waiting := self.unheard.waiting()):
            reason = f"waiting for the E-stop state of {', '.join(waiting)}"
        estops = f"; E-stops since start: {self.mux.estops}"
        if reason:
            return False, f"stopped: {reason}{estops}"
        return True, f"mode {self.mux.mode}{estops}"

    def on_stop(self) -> None:
        self.publish(CAR_STOP)


def _mode(value: Any) -> DriveMode:
    try:
        return DriveMode(str(value))
    except ValueError:
        choices = ", ".join(str(d) for d in DriveMode)
        raise UserError(f"mode must be one of {choices}, got {value!r}") from None
