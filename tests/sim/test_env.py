import gymnasium as gym
import numpy as np

import trailnav.sim  # noqa: F401  (registers the environment id)
from trailnav.sim import ENV_ID
from trailnav.sim.camera import CameraConfig
from trailnav.sim.world import WorldConfig


def test_env_moves_along_the_trail_on_forward_setpoints():
    env = gym.make(ENV_ID, world_config=WorldConfig.preset("tiny", length_m=40.0), world_seed=2,
                   camera=CameraConfig(width=48, height=27), max_steps=25)
    obs, info = env.reset(seed=0)
    assert obs["frame"].shape == (27, 48, 3) and obs["frame"].dtype == np.uint8
    assert obs["state"].shape == (10,) and env.observation_space.contains(obs)
    s0 = info["s"]
    total = 0.0
    for _ in range(25):
        obs, reward, terminated, truncated, info = env.step(np.array([2.0, 0.0, 0.0, 0.0], np.float32))
        total += reward
        if terminated or truncated:
            break
    assert truncated or terminated
    assert info["s"] - s0 > 2.0 and total > 1.0  # progress is rewarded
    assert abs(obs["state"][2] - 1.5) < 0.5  # still at flight altitude
    env.close()


def test_relative_setpoints_are_flown_on_the_odometry():
    """The agent sees odometry; a forward step relative to it moves the vehicle along its nose even when the
    estimate has drifted 1 m sideways (it used to pull the vehicle towards the drift)."""
    env = gym.make(ENV_ID, world_config=WorldConfig.preset("tiny", length_m=40.0), world_seed=2,
                   camera=CameraConfig(width=48, height=27), max_steps=30)
    env.reset(seed=0)
    sim = env.unwrapped.sim
    sim._odo_pos_err[:2] = (0.0, 1.0)  # the estimate says 1 m further north than the truth
    p0, yaw0 = sim.true_state().position.copy(), sim.true_state().yaw
    for _ in range(20):
        env.step(np.array([1.0, 0.0, 0.0, 0.0], np.float32))
    p1 = sim.true_state().position
    lateral = -(p1[0] - p0[0]) * np.sin(yaw0) + (p1[1] - p0[1]) * np.cos(yaw0)
    assert np.hypot(*(p1[:2] - p0[:2])) > 1.0 and abs(lateral) < 0.1  # the old code: 0.24 m
    env.close()
