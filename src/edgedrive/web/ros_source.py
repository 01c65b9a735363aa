"""The drive app on a ROS 2 robot: the mux's command published, the camera subscribed.

A thin adapter (:class:`RosSource`, the same shape as :class:`~edgedrive.web.sources.SimSource`):
each :meth:`RosSource.step` publishes the command on ``cmd_topic`` as ``cmd_type``, the one
velocity type choice of :mod:`edgedrive.ros.velocity`: ``twist`` (throttle x ``max_speed`` m/s
and steering x ``max_turn`` rad/s), ``twist_stamped`` (the same, stamped with the node's clock
in ``base_link``) or ``car`` (edgedrive_msgs/CarCommand; ``car=True`` is the older form), and
returns the newest frame from ``image_topic`` (a topic ending in ``/compressed`` is read as
CompressedImage). A frame older than ``image_timeout_s`` is not
handed on (the frame's image is None), so a pilot never drives on a dead camera: the mux stops
in a pilot mode. ROS starts through :func:`edgedrive.ros.context.ros_context`, so discovery
stays on this host unless the user chose a range.

**The stop topic** (``estop_topic``, default ``/estop/web``; None: off): a std_msgs/Bool
(:mod:`edgedrive.ros.estop`) True while the session stops the robot for any reason (no page, a
page gone quiet or closed, the brake, the E-stop; :meth:`hold_stop`), so a pilot node listening
there stops at once in every mode, whatever else its ``teleop`` hears. Closing holds it: a new
app releases it once a page drives.

**While stopped** the command topic gets zeros (the default, right when this app drives the
motors: the zero is the stop), or with ``silent_on_stop`` nothing, and nothing on closing: in
front of a pilot node (``cmd_topic`` its ``teleop``), which counts every message as a live
human, a zero would not stop its own throttle in ``local``; silence lets its heartbeat stop it.
The messages left out are counted (``silent_steps``).
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

from edgedrive import messages as m
from edgedrive.ros.context import ros_context
from edgedrive.ros.velocity import VelocityType, resolve_cmd_type, velocity_to_msg
from edgedrive.types import CarCommand, Image, Twist
from edgedrive.web.sources import Frame, car_to_twist


class RosSource:
    """See the module docstring. period_s: the app's step (s), 20 Hz by default."""

    def __init__(
        self,
        image_topic: str = "/image_raw",
        cmd_topic: str = "/cmd_vel",
        *,
        cmd_type: VelocityType | str | None = None,
        car: bool = False,
        max_speed: float = 0.3,
        max_turn: float = 1.5,
        period_s: float = 0.05,
        image_timeout_s: float = 0.5,
        domain_id: int | None = None,
        estop_topic: str | None = "/estop/web",
        silent_on_stop: bool = False,
    ) -> None:
        from edgedrive.errors import UserError
        from edgedrive.ros.msgs import message_class, rclpy_classes
        from edgedrive.ros.qos import command_qos, sensor_qos

        # An unknown cmd_type, or car=True beside another, fails before ROS starts.
        self.kind = resolve_cmd_type(
            "drive", {"cmd_type": cmd_type or "", "car": car}, VelocityType.TWIST
        )
        self.name = f"ROS 2: {image_topic} -> {cmd_topic} ({self.kind})"
        self.period_s = period_s
        self.is_car = self.kind is VelocityType.CAR
        self.max_speed, self.max_turn = max_speed, max_turn
        self.image_timeout_s = image_timeout_s
        self.silent_on_stop = silent_on_stop
        self.stopped = True  # until the session says a page drives
        self.silent_steps = 0
        self._stack = contextlib.ExitStack()
        ctx = self._stack.enter_context(ros_context(domain_id=domain_id))
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.classes = rclpy_classes()
        self.node = rclpy.create_node("edgedrive_drive", context=ctx)
        if self.is_car and m.CAR_COMMAND not in self.classes:
            self.close()
            raise UserError(
                "cmd_type car (--cmd-type car, --car) needs edgedrive_msgs/CarCommand, which is "
                "not built: run tools/build-msgs"
            )
        cmd_cls = self.classes[self.kind.type_name]
        self.pub = self.node.create_publisher(cmd_cls, cmd_topic, command_qos())
        self.estop_pub = None
        if estop_topic:
            from edgedrive.ros.estop import EstopPublisher

            self.estop_pub = EstopPublisher(self.node, estop_topic)
        jpeg = image_topic.rstrip("/").endswith("/compressed")
        img_cls = message_class(m.COMPRESSED_IMAGE if jpeg else m.IMAGE)  # not the builder
        self._decode = m.image_from_jpeg_msg if jpeg else m.image_from_msg
        self.node.create_subscription(img_cls, image_topic, self._on_image, sensor_qos())
        self._lock = threading.Lock()
        self._image: Image | None = None
        self._image_at = -float("inf")
        self.bad_frames = 0
        self._executor = SingleThreadedExecutor(context=ctx)
        self._executor.add_node(self.node)
        self._spin = threading.Thread(target=self._executor.spin, daemon=True)
        self._spin.start()

    def _on_image(self, msg: Any) -> None:
        try:
            img = self._decode(msg)
        except ValueError:
            self.bad_frames += 1  # counted and shown; the previous frame ages out
            return
        with self._lock:
            self._image, self._image_at = img, time.monotonic()

    def hold_stop(self, held: bool) -> None:
        """Whether the session stops the robot now (any reason): on ``estop_topic`` when it
        changed, and with ``silent_on_stop`` nothing on ``cmd_topic`` while it holds."""
        self.stopped = bool(held)
        if self.estop_pub is not None:
            self.estop_pub.set(held)

    def command(self, cmd: CarCommand) -> CarCommand | Twist:
        return cmd if self.is_car else car_to_twist(cmd, self.max_speed, self.max_turn)

    def _publish(self, cmd: CarCommand) -> None:
        if self.silent_on_stop and self.stopped:
            self.silent_steps += 1
            return
        sent = self.command(cmd)  # already this topic's kind: no scales needed below
        stamp = self.node.get_clock().now().nanoseconds * 1e-9
        self.pub.publish(velocity_to_msg(self.kind, stamp, sent, self.classes))

    def _frame(self) -> Frame:
        with self._lock:
            img, at = self._image, self._image_at
        fresh = time.monotonic() - at <= self.image_timeout_s
        stamp = img.stamp if img is not None else time.time()
        return Frame(
            stamp=stamp,
            image=img if fresh else None,
            extra={
                "camera_fresh": fresh,
                "bad_frames": self.bad_frames,
                "silent_steps": self.silent_steps,
            },
        )

    def first(self) -> Frame:
        return self._frame()

    def step(self, cmd: CarCommand) -> Frame:
        self._publish(cmd)
        return self._frame()

    def topdown(self) -> None:
        return None  # a real robot has no map here

    def close(self) -> None:
        """The robot stopped: the stop held on ``estop_topic``, then the zero command (with
        ``silent_on_stop``, none)."""
        with contextlib.suppress(Exception):
            if hasattr(self, "pub"):
                self.hold_stop(True)
                self._publish(CarCommand(0.0, 0.0))
        with contextlib.suppress(Exception):
            if hasattr(self, "_executor"):
                self._executor.shutdown(timeout_sec=1.0)
        with contextlib.suppress(Exception):
            self.node.destroy_node()
        self._stack.close()
