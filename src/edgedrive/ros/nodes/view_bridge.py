"""``view_bridge``: the robot's topics served live to Foxglove, around :mod:`edgedrive.view`.

Subscribes ``image_raw`` (Image, JPEG-encoded here) and ``image_raw/compressed`` (passed
through as it is), ``detections`` (edgedrive_msgs/SignDetections), ``sim/ground_truth`` (its
line point), ``scan``, ``odom``, ``cmd_vel_in`` and ``cmd_vel`` (the commands into and out of
the collision monitor), ``collision_monitor/state`` (its JSON) and ``/diagnostics``; serves
them with :class:`~edgedrive.view.channels.ViewChannels` on a foxglove-sdk WebSocket at
``host``:``port`` (127.0.0.1:8765; port 0 picks a free one; the URL is printed on stdout).
``world`` (a world name or YAML, empty for none) is drawn as the map, moving obstacles where
their motion puts them on this node's clock; ``camera`` (a camera profile) gives the
line-follower crop outlined on the image; ``collision_profile`` the zones drawn around the
robot and the lidar's mounting (base_link -> laser).

Every subscription is best effort, so it matches reliable and best-effort publishers alike and
never slows a publisher down; at most ``max_image_rate`` frames a second are encoded, and
nothing is converted for a channel no client watches. A message that cannot be converted is
counted by reason (``/diagnostics``'s ``dropped.*``) and skipped. The node commands nothing:
on the way out it stops the server, and clients see the connection close.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

from edgedrive import messages as m
from edgedrive.errors import UserError
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.view.channels import LinePoint, ViewChannels, WorldMap
from edgedrive.view.server import ViewServer

MAP_PERIOD_S = 1.0  # static map re-sent for clients that join late
MOVING_PERIOD_S = 0.1


def _best_effort(depth: int) -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
    )


def diagnostic_statuses(msg: Any) -> list[dict[str, Any]]:
    """diagnostic_msgs/DiagnosticArray to the view's status dicts."""
    return [
        {
            "name": s.name,
            "level": int.from_bytes(s.level, "little")
            if isinstance(s.level, bytes)
            else int(s.level),
            "message": s.message,
            "values": {kv.key: kv.value for kv in s.values},
        }
        for s in msg.status
    ]


class ViewBridgeNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "view_bridge"
    defaults = {
        "host": "127.0.0.1",
        "port": 8765,
        "world": "",
        "camera": "originbot_x3",
        "collision_profile": "front_sector",
        "jpeg_quality": 80,
        "max_image_rate": 30.0,  # Hz of frames encoded and sent
    }
    ranges = {
        "port": Range(0, 65535),
        "jpeg_quality": Range(1, 100),
        "max_image_rate": Range(0.1, 240.0, "Hz"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist as TwistMsg
        from nav_msgs.msg import Odometry as OdomMsg
        from sensor_msgs.msg import CompressedImage, LaserScan
        from sensor_msgs.msg import Image as ImageMsg
        from std_msgs.msg import String

        from edgedrive.camera import Camera, load_camera

        p = self.params
        cam = Camera(load_camera(str(p["camera"])))
        self.crop_rows, self.width = cam.line_crop_rows(), cam.width
        self.zones = None
        self.lidar: tuple[float, float, float] | None = None
        if p["collision_profile"]:
            from edgedrive.control.collision import load_collision_config

            self.zones = load_collision_config(str(p["collision_profile"]))
            mount = self.zones.lidar
            self.lidar = (mount.x_m, mount.y_m, math.radians(mount.yaw_deg))
        self.map: WorldMap | None = None
        if p["world"]:
            from edgedrive.sim.world import load_world

            self.map = WorldMap(load_world(str(p["world"])))
        self.server = ViewServer(str(p["host"]), int(p["port"]), name="edgedrive view_bridge")
        self.server.start()
        self.channels = ViewChannels(self.server.context, int(p["jpeg_quality"]))
        print(f"edgedrive view: serving {self.server.url}", flush=True)
        self.node.get_logger().info(f"serving the live view on {self.server.url}")
        self._frame_period = 1.0 / float(p["max_image_rate"])
        self._next_frame = 0.0
        self._truth: LinePoint | None = None
        self._laser_frame = "laser"
        self._active: list[str] = []

        sub = self.node.create_subscription
        frames, rest = _best_effort(1), _best_effort(10)
        sub(ImageMsg, "image_raw", self._on_image, frames)
        sub(CompressedImage, "image_raw/compressed", self._on_jpeg, frames)
        sub(LaserScan, "scan", self._on_scan, frames)
        sub(OdomMsg, "odom", self._on_odom, rest)
        sub(TwistMsg, "cmd_vel_in", lambda msg: self._on_cmd(msg, "in"), rest)
        sub(TwistMsg, "cmd_vel", lambda msg: self._on_cmd(msg, "out"), rest)
        sub(String, "collision_monitor/state", self._on_state, rest)
        sub(DiagnosticArray, "/diagnostics", self._on_diagnostics, rest)
        try:
            from edgedrive.ros.interfaces import import_msgs

            msgs = import_msgs().msg
        except UserError as err:  # edgedrive_msgs not built: no detections, no ground truth
            self.node.get_logger().warn(f"no detections or ground truth in the view: {err}")
        else:
            sub(msgs.SignDetections, "detections", self._on_detections, rest)
            sub(msgs.GroundTruth, "sim/ground_truth", self._on_truth, rest)
        self.node.create_timer(MAP_PERIOD_S, self._send_map)
        if self.map is not None and self.map.has_moving:
            self.node.create_timer(MOVING_PERIOD_S, self._send_moving)

    # -- callbacks: each converts and logs, counting what it cannot use -----------------------

    def _done(self, t0: float) -> None:
        self.telemetry.on_processed(time.perf_counter() - t0)

    def _frame_due(self) -> bool:
        now = time.monotonic()
        if now < self._next_frame:
            return False
        self._next_frame = now + self._frame_period
        return True

    def _line(self, stamp: float) -> None:
        pts = [self._truth] if self._truth is not None else []
        self.channels.log_line(stamp, self.crop_rows, self.width, pts)

    def _on_image(self, msg: Any) -> None:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        if not self.channels.wanted("camera") or not self._frame_due():
            return
        try:
            img = m.image_from_msg(msg)
            self.channels.log_camera(img)
        except (UserError, ValueError) as err:
            self.telemetry.on_drop("bad_image")
            self.node.get_logger().warn(f"frame skipped: {err}", throttle_duration_sec=2)
            return
        self._line(img.stamp)
        self._done(t0)

    def _on_jpeg(self, msg: Any) -> None:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        if not self.channels.wanted("camera") or not self._frame_due():
            return
        data = bytes(msg.data)
        if not data:
            self.telemetry.on_drop("empty_image")
            return
        from edgedrive.view.channels import image_format

        stamp = m.stamp_of(msg.header)
        self.channels.log_jpeg(stamp, msg.header.frame_id, data, image_format(msg.format))
        self._line(stamp)
        self._done(t0)

    def _on_detections(self, msg: Any) -> None:
        from edgedrive.ros.nodes.sign_detector import detections_from_msg

        t0 = time.perf_counter()
        self.telemetry.on_input()
        self.channels.log_signs(m.stamp_of(msg.header), detections_from_msg(msg))
        self._done(t0)

    def _on_truth(self, msg: Any) -> None:
        self.telemetry.on_input()
        t = m.truth_from_msg(msg)
        visible = t["line_visible"] and math.isfinite(t["line_x_px"])
        self._truth = LinePoint(t["line_x_px"], t["line_y_px"], "truth") if visible else None

    def _on_scan(self, msg: Any) -> None:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        try:
            scan = m.scan_from_msg(msg)
        except (TypeError, ValueError) as err:
            self.telemetry.on_drop("bad_scan")
            self.node.get_logger().warn(f"scan skipped: {err}", throttle_duration_sec=2)
            return
        self._laser_frame = scan.frame_id or "laser"
        self.channels.log_scan(scan)
        self._done(t0)

    def _on_odom(self, msg: Any) -> None:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        self.channels.log_odom(m.odom_from_msg(msg), self.lidar, self._laser_frame)
        self._done(t0)

    def _on_cmd(self, msg: Any, which: str) -> None:
        self.telemetry.on_input()
        cmd = m.twist_from_msg(msg)
        stamp = self.now()
        if which == "in":
            self.channels.log_commands(stamp, cmd, None)
        else:
            self.channels.log_commands(stamp, None, cmd)

    def _on_state(self, msg: Any) -> None:
        self.telemetry.on_input()
        try:
            state = json.loads(msg.data)
            if not isinstance(state, dict):
                raise ValueError("not a JSON object")
        except ValueError as err:
            self.telemetry.on_drop("bad_state")
            self.node.get_logger().warn(f"monitor state skipped: {err}", throttle_duration_sec=2)
            return
        zone = state.get("zone")
        self._active = [zone] if isinstance(zone, str) and zone else []
        self.channels.log_monitor(state, self.zones, self._active)

    def _on_diagnostics(self, msg: Any) -> None:
        self.telemetry.on_input()
        self.channels.log_diagnostics(self.now(), diagnostic_statuses(msg))

    def _send_map(self) -> None:
        now = self.now()
        if self.map is not None:
            self.channels.log_map(self.map.static_scene(now))
        if self.zones is not None:  # the zones stand before the monitor says anything
            self.channels.log_zones(now, self.zones, self._active)

    def _send_moving(self) -> None:
        if self.map is not None:
            self.channels.log_map(self.map.moving_scene(self.now()))

    # -- lifecycle ------------------------------------------------------------------------------

    def health(self) -> tuple[bool, str]:
        if not self.server.running:
            return False, "the view server is stopped"
        return True, f"serving {self.server.url}"

    def on_stop(self) -> None:
        self.server.stop()

    def close(self) -> None:
        self.channels.close()
        self.server.stop()
        super().close()
