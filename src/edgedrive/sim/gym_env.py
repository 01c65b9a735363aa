"""A Gymnasium environment around the simulator, for RL and imitation-learning users.

Observation: the camera frame (HxWx3 uint8 BGR, or only the line-follower crop with
``crop_only=True``). Action: ``[linear_x m/s, angular_z rad/s]`` for a differential drive, or
``[steering, throttle]`` in [-1, 1] for a car. Reward: metres of progress along the line minus a
penalty on the cross-track error. The episode terminates when the robot strays more than
``max_cross_track_m`` from the line, and truncates after ``max_steps``.

    import gymnasium as gym
    import edgedrive.sim.gym_env  # registers the id
    env = gym.make("edgedrive/LineFollow-v0", world="oval")
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from edgedrive.sim.robots import CarSpec
from edgedrive.sim.simulator import Simulator
from edgedrive.types import CarCommand, Twist


class LineFollowEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        world: str = "oval",
        robot: str = "originbot",
        camera: str = "originbot_x3",
        condition: str = "nominal",
        crop_only: bool = False,
        max_steps: int = 3000,
        max_cross_track_m: float = 0.25,
        cross_track_penalty: float = 1.0,
        render_mode: str | None = None,
    ):
        self.sim = Simulator(world, robot=robot, camera=camera, condition=condition)
        self.crop_only = crop_only
        self.max_steps = max_steps
        self.max_cross_track_m = max_cross_track_m
        self.cross_track_penalty = cross_track_penalty
        self.render_mode = render_mode
        cam = self.sim.camera
        top, bottom = self.sim.crop_rows
        h = bottom - top if crop_only else cam.height
        self.observation_space = spaces.Box(0, 255, (h, cam.width, 3), np.uint8)
        spec = self.sim.robot_spec
        if isinstance(spec, CarSpec):
            self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        else:
            top_speed = spec.max_wheel_speed
            max_w = 2 * top_speed / spec.wheel_separation
            self.action_space = spaces.Box(
                np.array([-top_speed, -max_w], np.float32), np.array([top_speed, max_w], np.float32)
            )
        self._last = None

    def _obs(self, o) -> np.ndarray:
        img = o.image.data
        if self.crop_only:
            top, bottom = self.sim.crop_rows
            img = img[top:bottom]
        return img

    def _info(self, o) -> dict[str, Any]:
        return {"truth": o.truth, "stamp": o.stamp, "scan": o.scan}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        cond = (options or {}).get("condition")
        o = self.sim.reset(seed=seed, condition=cond)
        self._last = o
        return self._obs(o), self._info(o)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        cmd = (
            CarCommand(float(a[0]), float(a[1]))
            if self.sim.is_car
            else Twist(float(a[0]), float(a[1]))
        )
        before = self._last.truth.progress_m
        o = self.sim.step(cmd)
        self._last = o
        t = o.truth
        reward = (t.progress_m - before) - self.cross_track_penalty * abs(
            t.cross_track_error_m
        ) * self.sim.dt
        terminated = abs(t.cross_track_error_m) > self.max_cross_track_m
        truncated = o.step >= self.max_steps
        return self._obs(o), float(reward), bool(terminated), bool(truncated), self._info(o)

    def render(self):
        return None if self._last is None else self._last.image.data[..., ::-1].copy()


gym.register(id="edgedrive/LineFollow-v0", entry_point="edgedrive.sim.gym_env:LineFollowEnv")
