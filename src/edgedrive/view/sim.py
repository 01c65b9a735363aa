"""The simulator loop's view (``edgedrive sim --view``): each step's observation and command
into :class:`~edgedrive.view.channels.ViewChannels`, no ROS at all.

The expert's command goes to the robot as it is; a collision monitor (the ``front_sector``
profile with the simulated lidar's mounting and the robot's speed limits) runs beside it in
shadow, so the view shows its zones, its state and the command it would send
(``/cmd_vel/out``, state ``advisory: true``) without changing the drive. The line point is the
simulator's ground truth, the sign boxes its sign truth (every sign in view at least 30 %
visible, confidence 1). With ``speed`` > 0 the loop is paced to ``speed`` times real time, so
a drive can be watched; 0 runs as fast as the CPU allows.
"""

from __future__ import annotations

import math
import time
from typing import Any

from edgedrive.errors import UserError
from edgedrive.types import CarCommand, Detection, Twist
from edgedrive.view.channels import LinePoint, WorldMap
from edgedrive.view.server import ViewServer

MAP_PERIOD_S = 1.0  # wall s between re-sends of the static map (a client that joins late)
MOVING_PERIOD_S = 0.1  # wall s between moving-obstacle updates
DIAGNOSTICS_PERIOD_S = 0.5  # wall s
MIN_SIGN_VISIBLE = 0.3


class SimView:
    """Serves a :class:`~edgedrive.sim.simulator.Simulator`'s steps on ``server``."""

    def __init__(
        self, sim: Any, server: ViewServer, speed: float = 1.0, wait_s: float = 0.0
    ) -> None:
        from edgedrive.control.collision import (
            CollisionMonitor,
            LidarMount,
            load_collision_config,
        )
        from edgedrive.sim.robots import speed_limits

        if not (math.isfinite(speed) and speed >= 0):
            raise UserError(f"view speed must be a finite factor >= 0, got {speed!r}")
        self.sim, self.server, self.speed = sim, server, float(speed)
        self.channels = server.channels
        self.map = WorldMap(sim.world)
        spec = sim.lidar_spec
        self.lidar = (spec.x_m, spec.y_m, math.radians(spec.yaw_deg))
        cfg = load_collision_config("front_sector")
        cfg = cfg.model_copy(
            update={"lidar": LidarMount(x_m=spec.x_m, y_m=spec.y_m, yaw_deg=spec.yaw_deg)}
        )
        v_max, w_max = speed_limits(sim.robot_spec)
        self.monitor = CollisionMonitor(cfg, max_linear=v_max, max_angular=w_max)
        self.steps = 0
        self._active: list[str] = []
        self._t0: float | None = None
        self._next = {"map": 0.0, "moving": 0.0, "diag": 0.0}
        #: Whether a client watched from the first step (None: the drive did not wait).
        self.client_at_start = self.wait_for_viewer(wait_s) if wait_s > 0 else None
        self._wall_start = time.monotonic()

    def wait_for_viewer(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` (wall s) for a client to subscribe to the camera, so that
        a drive is seen from its start; whether one did."""
        end = time.monotonic() + timeout_s
        while not self.channels.wanted("camera"):
            if time.monotonic() >= end:
                return False
            time.sleep(0.05)  # a poll of the server's subscription state, not a tuned delay
        return True

    def _due(self, key: str, period: float) -> bool:
        now = time.monotonic()
        if now < self._next[key]:
            return False
        self._next[key] = now + period
        return True

    def step(self, obs: Any, cmd: Twist | CarCommand | None) -> None:
        """Log one observation and the command chosen on it; then wait for real time."""
        ch, sim = self.channels, self.sim
        self.steps += 1
        if obs.image is not None:
            ch.log_camera(obs.image)
        t = obs.truth
        points = [LinePoint(t.line_x_px, t.line_y_px, "truth")] if t.line_visible else []
        ch.log_line(obs.stamp, sim.crop_rows, sim.camera.width, points)
        ch.log_signs(
            obs.stamp,
            [
                Detection(s.class_id, 1.0, *s.box_xyxy, label=s.class_name)
                for s in obs.signs
                if s.visible_fraction >= MIN_SIGN_VISIBLE
            ],
            source="truth",
        )
        if obs.scan is not None:
            report = self.monitor.update_scan(obs.scan, obs.stamp)
            self._active = [k for k, v in report.active.items() if v]
            ch.log_scan(obs.scan)
        ch.log_odom(obs.odom, self.lidar, sim.lidar_spec.frame_id)
        if isinstance(cmd, Twist):
            verdict = self.monitor.step(cmd, obs.stamp)
            ch.log_commands(obs.stamp, cmd, verdict.cmd)
            pts = self.monitor.points
            nearest = float(min((math.hypot(x, y) for x, y in pts), default=math.inf))
            state = {
                "stamp": obs.stamp, "action": verdict.action, "zone": verdict.zone,
                "ratio": verdict.ratio, "reason": verdict.reason, "min_range_m": nearest,
                "clamped": verdict.clamped,
            }  # fmt: skip
            active = list(self._active)
            if verdict.zone and verdict.zone not in active:
                active.append(verdict.zone)
            ch.log_monitor(state, self.monitor.config, active, advisory=True)
        if self._due("map", MAP_PERIOD_S):
            ch.log_map(self.map.static_scene(obs.stamp))
        if self.map.has_moving and self._due("moving", MOVING_PERIOD_S):
            ch.log_map(self.map.moving_scene(obs.stamp, obs.obstacles))
        if self._due("diag", DIAGNOSTICS_PERIOD_S):
            ch.log_diagnostics(obs.stamp, [self._status(obs)])
        self._pace(obs.stamp)

    def _status(self, obs: Any) -> dict[str, Any]:
        t = obs.truth
        wall = time.monotonic() - self._wall_start
        values = {
            "world": t.world, "condition": t.condition, "sim_time_s": round(obs.stamp, 3),
            "steps": obs.step, "steps_per_s": round(self.steps / wall, 1) if wall > 0 else None,
            "laps": t.laps, "cross_track_error_m": round(t.cross_track_error_m, 4),
            "collisions": t.collisions, "clearance_m": t.clearance_m,
            "line_visible": t.line_visible, "monitor": dict(self.monitor.totals.by_action),
        }  # fmt: skip
        level, message = (2, "collision") if t.collision else (0, "driving")
        return {"name": "sim", "level": level, "message": message, "values": values}

    def _pace(self, stamp_s: float) -> None:
        """Sleep until wall time catches up with ``stamp_s / speed`` (no wait at speed 0)."""
        if self.speed <= 0:
            return
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now - stamp_s / self.speed
        wait = self._t0 + stamp_s / self.speed - now
        if wait > 0:
            time.sleep(wait)
        elif wait < -1.0:  # far behind (a slow machine): catch up by restarting the pacing
            self._t0 = now - stamp_s / self.speed

    def report(self) -> dict[str, Any]:
        """What the view sent, by channel key, for the run's summary: a client that falls
        behind the server's backlog loses the oldest of these (the SDK drops them)."""
        return {"client_at_start": self.client_at_start, "sent": dict(self.channels.sent)}

    def close(self) -> None:
        self.channels.close()
