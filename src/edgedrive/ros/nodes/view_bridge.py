"""``view_bridge``: the robot's topics served live to Foxglove, around :mod:`edgedrive.view`.

Subscribes ``image_raw`` (Image, JPEG-encoded here) and ``image_raw/compressed`` (passed
through as it is), ``detections`` (edgedrive_msgs/SignDetections), ``sim/ground_truth`` (its
line point), ``line/estimate`` and ``line/crop`` (the line follower's estimate and crop,
:mod:`edgedrive.ros.nodes.line_follower`), ``scan``, ``odom``, ``cmd_vel_in`` and ``cmd_vel`` (the commands into and out of
the collision monitor), ``collision_monitor/state`` (its JSON) and ``/diagnostics``; serves
them with :class:`~edgedrive.view.channels.ViewChannels` on a foxglove-sdk WebSocket at
``host``:``port`` (127.0.0.1:8765; port 0 picks a free one; the URL is printed on stdout).
``world`` (a world name or YAML, empty for none) is drawn as the map, moving obstacles where
their motion puts them on this node's clock (``scenario``: a closed-loop sign scenario's world,
as the sim bridge's parameter of that name); ``camera`` (a camera profile) gives the
line-follower crop outlined on the image until the line follower's own ``line/crop`` arrives;
``collision_profile`` the zones drawn around the
robot and the lidar's mounting (base_link -> laser).

The line channel (``/camera/line``) is drawn from each line estimate, stamped with the frame
it was made on, the estimate cyan (``line 0.93``: its confidence; ``line: lost`` when lost),
the latest ground truth green beside it; while no estimate has come for
:data:`ESTIMATE_FRESH_S`, it is drawn with each camera frame (the crop and the ground truth),
as before a line follower runs. At most ``max_image_rate`` line messages a second go out.

Every subscription but ``line/crop``'s (reliable, transient local, as it is published) is
best effort, so it matches reliable and best-effort publishers alike and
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
from edgedrive.view.channels import LinePoint, WorldMap
from edgedrive.view.server import ViewServer

MAP_PERIOD_S = 1.0  # static map re-sent for clients that join late
MOVING_PERIOD_S = 0.1
#: s after the last line estimate during which the camera frames no longer draw the line
#: channel (the estimates do): a follower that stops is seen as gone, not frozen.
ESTIMATE_FRESH_S = 1.0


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
        "scenario": "",  # a sign scenario (sim_bridge's parameter): its world is the map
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
        cam = Camera(load_camera(str(p["camera"])))  # every profile, oakd_preview's too
        self.crop_rows, self.width = cam.line_crop_rows(), cam.width
        self.zones = None
        self.lidar: tuple[float, float, float] | None = None
        if p["collision_profile"]:
            from edgedrive.control.collision import load_collision_config

            self.zones = load_collision_config(str(p["collision_profile"]))
            mount = self.zones.lidar
            self.lidar = (mount.x_m, mount.y_m, math.radians(mount.yaw_deg))
        self.map: WorldMap | None = None
        if p["scenario"]:
            from edgedrive.sim.sign_scenario_defs import all_scenarios

            found = {sc.name: sc.world for sc in all_scenarios()}
            if p["scenario"] not in found:
                raise UserError(
                    f"scenario: expected one of {', '.join(found)}, got {p['scenario']!r}"
                )
            self.map = WorldMap(found[p["scenario"]])
        elif p["world"]:
            from edgedrive.sim.world import load_world

            self.map = WorldMap(load_world(str(p["world"])))
        self.server = ViewServer(
            str(p["host"]), int(p["port"]), "edgedrive view_bridge", int(p["jpeg_quality"])
        )
        self.channels = self.server.channels
        self.server.start()
        print(f"edgedrive view: serving {self.server.url}", flush=True)
        self.node.get_logger().info(f"serving the live view on {self.server.url}")
        self._frame_period = 1.0 / float(p["max_image_rate"])
        self._next_frame = 0.0
        self._truth: LinePoint | None = None
        self._next_line = 0.0
        self._last_estimate: float | None = None  # monotonic s of the last line estimate
        self.line_crop_source = f"camera profile {p['camera']}"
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
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import RegionOfInterest

        from edgedrive.ros.qos import latched_qos

        sub(PointStamped, "line/estimate", self._on_estimate, rest)
        sub(RegionOfInterest, "line/crop", self._on_crop, latched_qos())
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
        """The line channel with a camera frame, unless the estimates draw it."""
        fresh = self._last_estimate is not None and (
            time.monotonic() - self._last_estimate < ESTIMATE_FRESH_S
        )
        if fresh:
            return
        pts = [self._truth] if self._truth is not None else []
        self.channels.log_line(stamp, self.crop_rows, self.width, pts)

    def _on_estimate(self, msg: Any) -> None:
        from edgedrive.ros.nodes.line_follower import estimate_from_msg

        t0 = time.perf_counter()
        self.telemetry.on_input()
        self._last_estimate = time.monotonic()
        if not self.channels.wanted("line"):
            return
        now = time.monotonic()
        if now < self._next_line:
            return
        self._next_line = now + self._frame_period
        stamp, x, y, confidence = estimate_from_msg(msg)
        top = self.crop_rows[0]
        lost = not (math.isfinite(x) and math.isfinite(y))
        label = "line" if lost else f"line {confidence:.2f}"
        # The view's line points are in crop pixels; the estimate is in the frame's.
        pts = [LinePoint(x, y - top, label)]
        if self._truth is not None:
            pts.insert(0, self._truth)
        self.channels.log_line(stamp, self.crop_rows, self.width, pts)
        self._done(t0)

    def _on_crop(self, msg: Any) -> None:
        self.telemetry.on_input()
        top, height, width = int(msg.y_offset), int(msg.height), int(msg.width)
        if height <= 0 or width <= 0:
            self.telemetry.on_drop("bad_crop")
            self.node.get_logger().warn(f"line/crop skipped: {width}x{height} px")
            return
        crop = (top, top + height)
        if (crop, width) != (self.crop_rows, self.width):
            self.node.get_logger().info(
                f"line crop rows {crop[0]}..{crop[1]} of {width} px, from line/crop "
                f"({self.line_crop_source} said {self.crop_rows[0]}..{self.crop_rows[1]} "
                f"of {self.width} px)"
            )
        self.crop_rows, self.width = crop, width
        self.line_crop_source = "line/crop"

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
