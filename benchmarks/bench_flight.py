"""Closed-loop flight speed: a simulated flight with rendering + TrailNet (+ video and MCAP log), printing one
JSON line with the real-time factor, each module's latency and achieved rate, and the machine's load.

    python benchmarks/bench_flight.py [--distance 250] [--backend openvino-bf16] [--model PATH]
                                      [--no-video] [--no-mcap] [--camera 320x180] [--threads N]

Without --model it flies the shipped model, or a random-init TrailNet when there is none (the compute is the
same; only the flying differs).
"""

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def _model(path):
    if path:
        return path, "given"
    from trailnav.deploy.weights import default_model_path
    from trailnav.errors import TrailnavError

    try:
        return str(default_model_path()), "shipped"
    except TrailnavError:
        import torch

        from trailnav.deploy.weights import save_weights
        from trailnav.nets import build

        torch.manual_seed(0)
        p = Path(tempfile.mkdtemp()) / "trailnet-random.safetensors"
        save_weights(p, build("trailnet"), "trailnet", provenance={"source": "random init (benchmark)"})
        return str(p), "random init (no shipped model)"


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--distance", type=float, default=250.0)
    ap.add_argument("--trail", default="zigzag")
    ap.add_argument("--seed", type=int, default=20_000_000_001)  # test world #1 (trailnav.splits)
    ap.add_argument("--backend", default="openvino-bf16")
    ap.add_argument("--model", default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--camera", default="320x180")
    ap.add_argument("--no-video", action="store_true")
    ap.add_argument("--no-mcap", action="store_true")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()

    from trailnav.flight.simflight import FlightConfig, SimFlight

    model, note = (None, "ground truth") if a.backend.startswith("oracle") else _model(a.model)
    w, h = (int(v) for v in a.camera.split("x"))
    cfg = FlightConfig(seed=a.seed, trail=a.trail, distance_m=a.distance, backend=a.backend, model=model,
                       threads=a.threads, camera_width=w, camera_height=h, video=not a.no_video,
                       mcap=not a.no_mcap, render=True)
    out = a.out or tempfile.mkdtemp(prefix="bench-flight-")
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    s = SimFlight(cfg, out).run()
    wall_total = time.perf_counter() - t0
    print(json.dumps({
        "benchmark": "flight", "trail": a.trail, "distance_goal_m": a.distance, "backend": a.backend,
        "model": note, "camera": a.camera, "video": not a.no_video, "mcap": not a.no_mcap,
        "realtime_factor": s["realtime_factor"], "sim_s": s["sim_time_s"], "loop_wall_s": s["wall_s"],
        "total_wall_s": round(wall_total, 2), "distance_m": s["distance_m"], "completed": s["completed"],
        "autonomy_pct": s["autonomy_pct"],
        "modules": {k: {"achieved_rate_hz": v["achieved_rate_hz"], "p50_ms": v["latency_ms"]["p50"],
                        "mean_ms": v["latency_ms"]["mean"]} for k, v in s["modules"].items()},
        "loadavg_before": [round(x, 2) for x in load0], "loadavg_after": [round(x, 2) for x in os.getloadavg()],
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs", "out": out}))


if __name__ == "__main__":
    main()
