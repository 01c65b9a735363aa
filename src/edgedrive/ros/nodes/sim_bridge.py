"""``sim_bridge``: the simulator as a ROS 2 robot, in lock-step or real time.

Publishes, each step: ``/clock`` (rosgraph_msgs/Clock, the simulated time: run the other
nodes with ``use_sim_time``), ``image_raw`` (Image) or ``image_raw/compressed`` (JPEG),
``camera_info``, ``scan`` when the lidar has a new scan, ``odom`` (odom -> base_link; there is
no ``/tf``: tf2_msgs is not on PyPI, and the odometry message carries the same pose) and,
when edgedrive_msgs is built, ``sim/ground_truth``. Subscribes ``cmd_vel`` (Twist, or with
``cmd_type: twist_stamped`` TwistStamped, as a Create 3 on Jazzy takes it), or for a car robot
(``donkey``) ``cmd_car`` (edgedrive_msgs/CarCommand). ``camera`` takes the camera node's
profile names (:data:`edgedrive.camera.CAMERA_PROFILES`). Number parameters have ranges.

Stepping (:class:`~edgedrive.sim.stepping.Stepper`): in lock-step (``lockstep: true``), each
step waits for the first command after the last frame, or ``reply_timeout`` s of wall time
(then it steps with STOP, counted). Otherwise a step every ``1 / (rate_hz * rate_factor)`` s
with the newest command, and STOP once that is ``command_timeout`` simulated s old.

Sign runs. ``scenario`` names one of the closed-loop sign scenarios
(:func:`~edgedrive.sim.sign_scenario_defs.all_scenarios`: ``sign_course``,
``static_obstacle``, ``sign_stop``, ...): its world, start pose and condition replace ``world``
and ``condition``, its duration is the default ``max_sim_time``, its checkpoints are counted in
the summary, and scans stop at its ``stale_scan_after_s``. ``lidar_mount``: a collision
profile (``front_sector``) or YAML file whose lidar mounting the simulated lidar takes, as the
in-process scenario runner does. With ``sign_oracle``, each step also publishes
``detections`` (edgedrive_msgs/SignDetections with the frame's header) from the simulator's
sign truth through :class:`~edgedrive.sim.sign_data.OracleDetector`, so the sign nodes
run without a trained detector; the lock-step peer is then the detections' subscriber, and
``render: false`` skips the camera (no ``image_raw``).

The run ends after ``laps`` laps (0: never) or ``max_sim_time`` simulated s (0: never); with
``summary_file``, a JSON summary is written then: laps, cross-track error over the steps,
lock-step timeouts, collisions, the minimum clearance to obstacles, ``halts`` (the simulated
times [start, end] of each stretch of zero commands after the robot first moved; end null
while it lasts) and, for a scenario, the checkpoints passed.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive import messages as m
from edgedrive.errors import UserError
from edgedrive.ros.msgs import image_cdr, rclpy_classes
from edgedrive.ros.qos import command_qos, image_qos, sensor_qos
from edgedrive.ros.runner import NodeAdapter, Range
from edgedrive.sim.stepping import Stepper
from edgedrive.types import STOP, CarCommand

POLL_S = 0.002  # how often the bridge checks whether it may step (wall s)
HANDSHAKE_SETTLE_S = 0.5  # wall s between discovering the peers and the first frame
HANDSHAKE_RESEND_S = 5.0  # the first frame goes out again after this long unanswered


class SimBridgeNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "sim_bridge"
    defaults = {
        "world": "oval",
        "robot": "originbot",
        "camera": "originbot_x3",
        "condition": "nominal",
        "seed": 0,
        "image_format": "raw",  # raw (Image) or jpeg (CompressedImage)
        "jpeg_quality": 90,
        "render_crop_only": False,  # render only the line follower's crop rows (faster)
        "image_qos": "reliable",  # reliable (lock-step: no frame may be lost) or sensor
        "lockstep": True,
        "reply_timeout": 1.0,  # lock-step: wall s to wait for the answer to a frame
        "rate_factor": 1.0,  # real time: simulated s per wall s
        "command_timeout": 0.5,  # real time: simulated s a command stays valid
        "wait_for_subscribers": True,  # start once image_raw and cmd_vel have a peer and answer
        "laps": 0,
        "max_sim_time": 0.0,
        "summary_file": "",
        "scenario": "",  # a closed-loop sign scenario: world, start, condition, duration
        "lidar_mount": "",  # a collision profile or YAML whose lidar mounting the sim uses
        "sign_oracle": False,  # publish detections from the sign truth
        "render": True,  # False: no camera frames (with sign_oracle, nothing needs them)
        "cmd_type": "",  # cmd_vel: twist or twist_stamped ("": twist; a car takes car)
    }
    ranges = {
        "seed": Range(0, 2**31 - 1),
        "jpeg_quality": Range(1, 100),
        "reply_timeout": Range(0.01, 60.0, "s"),
        "rate_factor": Range(0.01, 100.0),
        "command_timeout": Range(0.01, 10.0, "s"),
        "laps": Range(0, 1000),
        "max_sim_time": Range(0.0, 86400.0, "s"),
    }

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        from geometry_msgs.msg import Twist as TwistMsg
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import CameraInfo, CompressedImage, LaserScan
        from sensor_msgs.msg import Image as ImageMsg

        from edgedrive.camera import load_camera
        from edgedrive.ros.velocity import VelocityType, resolve_cmd_type, twist_of
        from edgedrive.sim.simulator import Simulator

        p = self.params
        if p["image_format"] not in ("raw", "jpeg"):
            raise UserError(f"image_format: expected raw or jpeg, got {p['image_format']!r}")
        self.scenario = _scenario(str(p["scenario"])) if p["scenario"] else None
        sc = self.scenario
        self.max_sim_time = float(p["max_sim_time"]) or (sc.duration_s if sc else 0.0)
        self.sim = Simulator(
            sc.world if sc else p["world"],
            robot=p["robot"],
            camera=load_camera(str(p["camera"])),
            lidar=_lidar(str(p["lidar_mount"])) if p["lidar_mount"] else None,
            condition=sc.condition if sc else p["condition"],
            seed=int(p["seed"]),
            render=bool(p["render"]),
        )
        if p["render_crop_only"]:
            self.sim.render_rows = self.sim.crop_rows
        self.classes = rclpy_classes()
        self.stepper = Stepper(
            stop=CarCommand(0.0, 0.0) if self.sim.is_car else STOP,
            dt=self.sim.dt,
            lockstep=bool(p["lockstep"]),
            reply_timeout_s=float(p["reply_timeout"]),
            rate_factor=float(p["rate_factor"]),
            command_timeout_s=float(p["command_timeout"]),
        )
        self.jpeg = p["image_format"] == "jpeg"
        self.clock_pub = self.node.create_publisher(Clock, "/clock", command_qos())
        image_type = CompressedImage if self.jpeg else ImageMsg
        image_topic = "image_raw/compressed" if self.jpeg else "image_raw"
        self.image_pub = self.node.create_publisher(
            image_type, image_topic, image_qos(str(p["image_qos"]))
        )
        self.info_pub = self.node.create_publisher(CameraInfo, "camera_info", sensor_qos())
        self.scan_pub = self.node.create_publisher(LaserScan, "scan", sensor_qos())
        self.odom_pub = self.node.create_publisher(Odometry, "odom", command_qos())
        self.truth_pub = None
        if m.GROUND_TRUTH in self.classes:
            self.truth_pub = self.node.create_publisher(
                self.classes[m.GROUND_TRUTH], "sim/ground_truth", command_qos()
            )
        self.oracle = self.det_pub = None
        if p["sign_oracle"]:
            from edgedrive.ros.interfaces import import_msgs
            from edgedrive.sim.sign_data import OracleDetector

            self.oracle = OracleDetector()
            self.det_msgs = import_msgs().msg
            self.det_pub = self.node.create_publisher(
                self.det_msgs.SignDetections, "detections", command_qos()
            )
        # A car (the Donkey) is driven by edgedrive_msgs/CarCommand, as the pilot node's
        # `output: car` publishes it; a differential drive by a Twist.
        if self.sim.is_car:
            if m.CAR_COMMAND not in self.classes:
                raise UserError(
                    f"robot {p['robot']!r} is a car: the bridge needs edgedrive_msgs "
                    "(tools/build-msgs) for its cmd_car topic"
                )
            cmd_type, cmd_name, self._from_msg = (
                self.classes[m.CAR_COMMAND],
                "cmd_car",
                m.car_from_msg,
            )
        else:
            kind = resolve_cmd_type(
                self.node.get_name(),
                p,
                VelocityType.TWIST,
                (VelocityType.TWIST, VelocityType.TWIST_STAMPED),
            )
            if kind is VelocityType.TWIST_STAMPED:
                cmd_type, cmd_name, self._from_msg = (
                    self.classes[m.TWIST_STAMPED],
                    "cmd_vel",
                    twist_of,
                )
            else:
                cmd_type, cmd_name, self._from_msg = TwistMsg, "cmd_vel", m.twist_from_msg
        self.node.create_subscription(cmd_type, cmd_name, self._on_cmd, command_qos())
        # The lock-step peer: whoever answers the frames (the detections' reader with the oracle).
        peer = self.det_pub if self.det_pub is not None else self.image_pub
        self.image_topic = peer.topic_name
        self.cmd_topic = self.node.resolve_topic_name(cmd_name)
        self.obs = self.sim.reset(pose=sc.start if sc else None, seed=int(p["seed"]))
        self.checkpoints = 0
        self.min_clearance = math.inf
        self.halts: list[list[Any]] = []  # [start, end or None] simulated s
        self._driven = False
        self.started = not p["wait_for_subscribers"]
        self._handshake_wall = -math.inf
        self._peers_since: float | None = None
        self.cte: list[float] = []
        self.distance_m = 0.0  # the path the robot drove, m
        self._last_xy: tuple[float, float] | None = None
        self.steps = 0
        self.finished = False
        # The bridge makes simulated time: its own loop runs on a steady clock even under
        # use_sim_time (a launch profile gives it to every node), or it would wait for the
        # /clock only it publishes.
        from rclpy.clock import Clock as RosClock
        from rclpy.clock import ClockType

        self.node.create_timer(POLL_S, self._poll, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def _on_cmd(self, msg: Any, info: Any) -> None:
        # The publisher's send time (ns, system clock), as the frames' publish times.
        self.stepper.command(self._from_msg(msg), sent=info["source_timestamp"] * 1e-9)

    def _peers_ready(self) -> bool:
        return (
            self.node.count_subscribers(self.image_topic) > 0
            and self.node.count_publishers(self.cmd_topic) > 0
        )

    def _poll(self) -> None:
        if self.finished:
            return
        wall = time.time()  # the system clock: DDS source timestamps use it
        if not self.started:
            if self.stepper.answered():
                self.started = True
            elif self._peers_ready():
                # A peer that was just discovered may not take samples yet: wait a moment,
                # then send the first frame once, again only after a long silence. Each copy
                # is answered, and a second answer would pair every later command with the
                # frame after its own.
                if self._peers_since is None:
                    self._peers_since = wall
                due = self._handshake_wall + HANDSHAKE_RESEND_S
                if wall - self._peers_since >= HANDSHAKE_SETTLE_S and wall >= due:
                    self._handshake_wall = wall
                    self._publish(self.obs, wall)
            return
        if not self.stepper.ready(wall):
            return
        cmd = self.stepper.take()
        self._track_halts(cmd, self.obs.stamp)
        self.obs = self.sim.step(cmd)
        self.steps += 1
        self._score(self.obs)
        if self._done():
            self.finish()
            return
        self._publish(self.obs, time.time())

    def _track_halts(self, cmd: Any, stamp: float) -> None:
        # Stretches of zero commands once the robot has been driven: obstacle stops, sign stops.
        if isinstance(cmd, CarCommand):
            still = cmd.throttle == 0.0
        else:
            still = cmd.linear_x == 0.0 and cmd.angular_z == 0.0
        if not still:
            self._driven = True
            if self.halts and self.halts[-1][1] is None:
                self.halts[-1][1] = stamp
        elif self._driven and not (self.halts and self.halts[-1][1] is None):
            self.halts.append([stamp, None])

    def _score(self, obs: Any) -> None:
        t = obs.truth
        self.cte.append(abs(t.cross_track_error_m))
        if self._last_xy is not None:
            self.distance_m += math.hypot(t.pose.x - self._last_xy[0], t.pose.y - self._last_xy[1])
        self._last_xy = (t.pose.x, t.pose.y)
        self.min_clearance = min(self.min_clearance, float(t.clearance_m))
        sc = self.scenario
        if sc is not None and self.checkpoints < len(sc.checkpoints):
            cx, cy = sc.checkpoints[self.checkpoints]
            if math.hypot(t.pose.x - cx, t.pose.y - cy) <= sc.checkpoint_radius_m:
                self.checkpoints += 1

    def _done(self) -> bool:
        p, t = self.params, self.obs.truth
        return (int(p["laps"]) > 0 and t.laps >= int(p["laps"])) or (
            self.max_sim_time > 0 and self.obs.stamp >= self.max_sim_time
        )

    def _publish(self, obs: Any, wall: float) -> None:
        from rosgraph_msgs.msg import Clock

        stamp = m.header(obs.stamp, "", self.classes).stamp
        self.clock_pub.publish(Clock(clock=stamp))
        if obs.image is not None:
            img = obs.image
            if self.jpeg:
                msg = m.image_to_jpeg_msg(img, int(self.params["jpeg_quality"]), self.classes)
            else:
                msg = image_cdr(img)
            self.image_pub.publish(msg)
            self.info_pub.publish(self._camera_info(obs.stamp, img.frame_id))
        stale_after = self.scenario.stale_scan_after_s if self.scenario else None
        if obs.scan is not None and (stale_after is None or obs.stamp < stale_after):
            self.scan_pub.publish(m.scan_to_msg(obs.scan, self.classes))
        self.odom_pub.publish(m.odom_to_msg(obs.odom, self.classes))
        if self.truth_pub is not None:
            fields = obs.truth.message_fields()
            self.truth_pub.publish(m.truth_to_msg(obs.stamp, fields, self.classes))
        if self.oracle is not None:
            from edgedrive.ros.nodes.sign_detector import detections_to_msg

            frame_id = obs.image.frame_id if obs.image is not None else "camera_optical"
            hdr = m.header(obs.stamp, frame_id, self.classes)
            dets = self.oracle.from_truth(obs.signs)
            self.det_pub.publish(detections_to_msg(dets, hdr, self.det_msgs))
        self.telemetry.on_processed(0.0)
        self.stepper.frame_sent(wall, obs.stamp)

    def _camera_info(self, stamp: float, frame_id: str) -> Any:
        from sensor_msgs.msg import CameraInfo

        from edgedrive.camera import camera_info_fields

        # The same fields as the camera node's: the simulated lens's distortion included.
        fields = camera_info_fields(self.sim.camera.spec)
        return CameraInfo(header=m.header(stamp, frame_id, self.classes), **fields)

    def status_extra(self) -> str:
        t = self.obs.truth if getattr(self, "obs", None) is not None else None
        if t is None or not self.cte:
            return "not stepped yet"
        cte = np.asarray(self.cte[-3000:], dtype=float)  # the last 3000 steps (100 s at 30 Hz)
        return (
            f"laps {t.laps}, cross-track mean {100 * cte.mean():.1f} cm, max "
            f"{100 * cte.max():.1f} cm"
        )

    def summary(self) -> dict[str, Any]:
        t = self.obs.truth
        cte = np.asarray(self.cte, dtype=float)
        return {
            "world": self.sim.world.name,
            "condition": self.sim.condition,
            "steps": self.steps,
            "sim_time_s": self.obs.stamp,
            "laps": t.laps,
            "mean_abs_cross_track_error_m": float(cte.mean()) if cte.size else math.nan,
            "max_abs_cross_track_error_m": float(cte.max()) if cte.size else math.nan,
            "lockstep_timeouts": self.stepper.timeouts,
            "stale_commands": self.stepper.stale,
            "collisions": t.collisions,
            "min_clearance_m": self.min_clearance if math.isfinite(self.min_clearance) else None,
            "scenario": self.scenario.name if self.scenario else None,
            "checkpoints_passed": self.checkpoints,
            "checkpoints_total": len(self.scenario.checkpoints) if self.scenario else 0,
            "halts": self.halts,
            "driven": self._driven,  # any command that was not a stop
            "distance_m": self.distance_m,
        }

    def finish(self) -> None:
        """End the run: write the summary, and stop stepping (the node keeps running)."""
        self.finished = True
        path = str(self.params["summary_file"])
        if path:
            tmp = Path(path).with_suffix(".partial")
            tmp.write_text(json.dumps(self.summary(), indent=2))
            tmp.replace(path)
        self.node.get_logger().info(f"run finished: {json.dumps(self.summary())}")

    def on_stop(self) -> None:
        if not self.finished:
            self.finish()


def _scenario(name: str) -> Any:
    """The closed-loop sign scenario called ``name``; UserError lists them."""
    from edgedrive.sim.sign_scenario_defs import all_scenarios

    found = {sc.name: sc for sc in all_scenarios()}
    if name not in found:
        raise UserError(f"scenario: expected one of {', '.join(found)}, got {name!r}")
    return found[name]


def _lidar(profile: str) -> Any:
    """A simulated lidar mounted as the collision profile ``profile`` says."""
    from edgedrive.control.collision import load_collision_config
    from edgedrive.sim.lidar import LidarSpec

    mount = load_collision_config(profile).lidar
    return LidarSpec(x_m=mount.x_m, y_m=mount.y_m, yaw_deg=mount.yaw_deg)
