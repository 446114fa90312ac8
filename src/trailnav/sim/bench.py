"""Simulator speed: rendering frame rates along a trail and physics steps per second.

Rendering uses llvmpipe (CPU OpenGL); ``threads`` sets LP_NUM_THREADS before the GL context exists, so the
default of 1 measures "one core" as the issue's target states.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np


def _fps(renderer, world, n: int, depth: bool) -> tuple[float, float]:
    """(frames per wall second, frames per CPU second of this process). With one llvmpipe thread the second
    is what an idle core would do; the first is what this (possibly shared) machine did."""
    from .camera import camera_rotation

    poses = []
    for k in range(n):
        s = 5.0 + (k % 60) * 0.5
        p, yaw = world.trail.pose_at(s)
        poses.append((p + [0, 0, 1.5], camera_rotation(yaw + 0.3 * math.sin(k / 7), math.radians(10))))
    renderer.render(*poses[0], depth=depth)  # warm-up: chunk build and GL upload are not frame costs
    renderer.render(*poses[1], depth=depth)
    t, c = time.perf_counter(), time.process_time()
    for pos, R in poses:
        renderer.render(pos, R, depth=depth)
    return n / (time.perf_counter() - t), n / max(time.process_time() - c, 1e-9)


def run_bench(seed: int = 0, frames: int = 60, threads: int | None = 1, physics_seconds: float = 4.0) -> dict:
    from ..errors import BadInputError

    if threads is not None and threads < 0:  # llvmpipe would get LP_NUM_THREADS=-1
        raise BadInputError(f"--threads must be at least 1 (or 0 = all cores), got {threads}")
    if threads:
        os.environ["LP_NUM_THREADS"] = str(threads)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .camera import CameraConfig
    from .quadrotor import QuadrotorSim
    from .render import WorldRenderer
    from .world import WorldConfig, generate_world

    world = generate_world(seed, WorldConfig(length_m=60.0))
    small = WorldRenderer(world, CameraConfig(320, 180))
    rgb_small = _fps(small, world, frames, False)
    rgbd_small = _fps(small, world, frames, True)
    small.close()
    big = WorldRenderer(world, CameraConfig(640, 360))
    rgb_big = _fps(big, world, frames, False)
    big.close()

    sim = QuadrotorSim(world=world, seed=seed)
    p, yaw = world.trail.pose_at(5.0)
    sim.reset(p, yaw)
    sim.arm()
    sim.set_setpoint(p + np.array([0, 0, 1.5]), yaw)
    steps = int(physics_seconds / sim.cfg.timestep_s)
    t, c = time.perf_counter(), time.process_time()
    sim.step(physics_seconds)
    ctrl_rate = steps / (time.perf_counter() - t)
    ctrl_cpu = steps / max(time.process_time() - c, 1e-9)
    import mujoco

    t = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(sim.model, sim.data)
    raw_rate = steps / (time.perf_counter() - t)
    r = lambda v: round(v, 1)  # noqa: E731
    return {"rgb_320x180_fps": r(rgb_small[0]), "rgbd_320x180_fps": r(rgbd_small[0]),
            "rgb_640x360_fps": r(rgb_big[0]), "physics_steps_per_s": round(ctrl_rate),
            "rgb_320x180_fps_cpu": r(rgb_small[1]), "rgbd_320x180_fps_cpu": r(rgbd_small[1]),
            "rgb_640x360_fps_cpu": r(rgb_big[1]), "physics_steps_per_s_cpu": round(ctrl_cpu),
            "mj_step_per_s": round(raw_rate), "lp_threads": threads or "default", "frames": frames, "seed": seed,
            "load_avg_1min": round(os.getloadavg()[0], 2)}
