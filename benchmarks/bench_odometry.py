"""Visual odometry speed on one core: frames rendered along a validation trail (the flight camera's 320x180),
then the whole odometry module (tracking, pose, map, scale, corridor) timed per frame, printing one JSON line.

    python benchmarks/bench_odometry.py [--frames 300] [--size 320x180]

OpenCV picks its SIMD kernels at run time; ``OPENCV_CPU_DISABLE=AVX512-SKX,AVX512-CLX`` makes an AVX-512 machine
run its AVX2 kernels (the weakest kind this project runs on); ``opencv_cpu`` in the JSON line shows what OpenCV
used (a ``?`` marks a kind switched off).
"""

import argparse
import json
import math
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", default="320x180")
    a = ap.parse_args()
    import cv2
    import numpy as np

    from trailnav import splits
    from trailnav.flight.simlink import make_world
    from trailnav.messages import CameraFrame, VehicleState
    from trailnav.perception.awareness import Awareness, AwarenessInput
    from trailnav.sim.camera import CameraConfig, camera_rotation, parse_size
    from trailnav.sim.render import WorldRenderer

    cv2.setNumThreads(1)
    w, h = parse_size(a.size)
    cam = CameraConfig(width=w, height=h)
    world = make_world(splits.world_seed("val", 400), "zigzag", 60.0)
    r = WorldRenderer(world, cam)
    frames, states = [], []
    for i in range(a.frames):  # 1 m/s at 30 frames a second, 1.5 m up, looking along the trail
        xyz, yaw = world.trail.pose_at(2.0 + i / 30.0)
        pos = np.asarray(xyz, float) + [0, 0, 1.5]
        frames.append(r.render(pos, camera_rotation(yaw, math.radians(8.0)))["rgb"])
        c, s = math.cos(yaw / 2), math.sin(yaw / 2)
        states.append(VehicleState(t=i / 30.0, position=pos, velocity=np.zeros(3), attitude=np.array([c, 0, 0, s])))
    r.close()
    aw = Awareness()
    ms = []
    for i, (f, st) in enumerate(zip(frames, states)):
        frame = CameraFrame(t=i / 30.0, image=f, K=cam.K)
        t0 = time.perf_counter()
        aw(AwarenessInput(frame.t, frame, st))
        ms.append((time.perf_counter() - t0) * 1e3)
    ms = np.array(ms[10:])
    opt = cv2.getCPUFeaturesLine() if hasattr(cv2, "getCPUFeaturesLine") else ""
    print(json.dumps({"bench": "odometry", "size": a.size, "frames": len(ms), "ms_p50": round(float(np.median(ms)), 2),
                      "ms_p99": round(float(np.percentile(ms, 99)), 2), "hz_p50": round(1e3 / float(np.median(ms)), 1),
                      **{k: v for k, v in aw.stats().items() if k != "notes"},
                      "opencv_cpu": opt, "opencv_disabled": os.environ.get("OPENCV_CPU_DISABLE", ""),
                      "cpu": platform.processor() or platform.machine(), "threads": 1}))


if __name__ == "__main__":
    main()
