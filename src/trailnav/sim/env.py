"""A Gymnasium environment: fly the quadrotor along a forest trail from camera frames.

Observation: {"frame": HxWx3 uint8 camera image, "state": float32[10] = position ENU (3), velocity ENU (3),
attitude quaternion wxyz (4)} -- the odometry (noisy) state, as the vehicle would report it.
Action: a setpoint. By default relative to the vehicle, in its heading frame: [forward m, left m, up m,
yaw change rad] (bounded to +-3 m, +-3 m, +-1 m, +-pi/4), which the PX4-like controller tracks for one control
period. With ``absolute=True`` the action is an ENU position and yaw [x, y, z, yaw].
Reward: metres of trail progress per step, minus 0.1 per metre of lateral offset, minus 10 on a collision.
Episodes end on a collision, when the vehicle is more than ``max_offset_m`` from the trail centre or within
3 m of the trail's end; they are truncated after ``max_steps``. ``info`` holds the ground-truth labels.
The default camera is 320x180 (not ``CameraConfig()``'s 640x360)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..control.frames import rotate_z
from .camera import CameraConfig
from .labels import ground_truth
from .quadrotor import QuadrotorConfig, QuadrotorSim
from .world import WorldConfig, generate_world

ENV_ID = "trailnav/TrailFollow-v0"


class TrailFollowEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, world_config: WorldConfig | None = None, world_seed: int | None = None,
                 camera: CameraConfig | None = None, control_hz: float = 10.0, altitude_m: float = 1.5,
                 max_steps: int = 600, max_offset_m: float = 4.0, absolute: bool = False,
                 quad_config: QuadrotorConfig | None = None, render_mode: str | None = "rgb_array"):
        self.world_config = world_config or WorldConfig.preset("tiny", length_m=80.0)
        self.fixed_seed = world_seed
        self.camera = camera or CameraConfig(width=320, height=180)
        self.control_dt = 1.0 / control_hz
        self.altitude = altitude_m
        self.max_steps, self.max_offset = max_steps, max_offset_m
        self.absolute = absolute
        self.quad_config = quad_config
        self.render_mode = render_mode
        h, w = self.camera.height, self.camera.width
        self.observation_space = spaces.Dict({
            "frame": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (10,), np.float32),
        })
        if absolute:
            self.action_space = spaces.Box(np.array([-1e4, -1e4, -100, -math.pi], np.float32),
                                           np.array([1e4, 1e4, 100, math.pi], np.float32))
        else:
            lim = np.array([3.0, 3.0, 1.0, math.pi / 4], np.float32)
            self.action_space = spaces.Box(-lim, lim)
        self.sim: QuadrotorSim | None = None
        self.world = None
        self._world_seed = None

    # ------------------------------------------------------------------
    def _obs(self):
        st = self.sim.odometry()
        self._frame = self.sim.render_camera().image
        state = np.concatenate([st.position, st.velocity, st.attitude]).astype(np.float32)
        return {"frame": self._frame, "state": state}

    def _info(self):
        st = self.sim.true_state()
        gt = ground_truth(self.world, st.position, st.yaw)
        return {"yaw_error": gt.yaw_error, "lateral_offset": gt.lateral_offset, "s": gt.s,
                "obstacle_distance": gt.obstacle_distance, "collisions": len(self.sim.collisions),
                "world_seed": self._world_seed, "t": self.sim.t}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        wseed = self.fixed_seed if self.fixed_seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        if self.world is None or wseed != self._world_seed:
            if self.sim is not None:
                self.sim.close()
            self.world = generate_world(wseed, self.world_config)
            self.sim = QuadrotorSim(self.world, self.quad_config, seed=wseed, camera=self.camera)
            self._world_seed = wseed
        p, yaw = self.world.trail.pose_at(2.0)
        self.sim.reset(p + np.array([0, 0, self.altitude]), yaw)
        self.sim.arm()
        self.sim.set_setpoint(p + np.array([0, 0, self.altitude]), yaw)
        self._steps = 0
        self._last_s = ground_truth(self.world, self.sim.true_state().position, yaw).s
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=float).reshape(4)
        a = np.clip(a, self.action_space.low, self.action_space.high)
        st = self.sim.odometry()
        if self.absolute:
            sp, yaw = a[:3], float(a[3])
        else:
            sp = st.position + rotate_z(a[:3], st.yaw)
            yaw = st.yaw + float(a[3])
        n_before = len(self.sim.collisions)
        # the agent sees odometry: fly on it, as PX4 flies on its EKF
        self.sim.set_setpoint(*self.sim.estimate_to_truth(sp, yaw)[:2])
        self.sim.step(self.control_dt)
        self._steps += 1
        obs = self._obs()
        info = self._info()
        progress = info["s"] - self._last_s
        self._last_s = info["s"]
        crashed = len(self.sim.collisions) > n_before
        reward = progress - 0.1 * abs(info["lateral_offset"]) - (10.0 if crashed else 0.0)
        terminated = crashed or abs(info["lateral_offset"]) > self.max_offset
        if info["s"] >= self.world.trail.length - 3.0:
            terminated = True
        truncated = self._steps >= self.max_steps
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self):
        return getattr(self, "_frame", None)

    def close(self):
        if self.sim is not None:
            self.sim.close()
            self.sim = None


def register():
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="trailnav.sim.env:TrailFollowEnv")


register()
