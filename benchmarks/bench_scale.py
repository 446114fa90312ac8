"""What running on many workers costs and gains here: the per-task overhead of Ray against the local process pool,
and the throughput of `sim dataset` and of a sweep's flights with 1 and 2 local workers and on a local Ray
instance. Prints one JSON line (the machine's CPU and instruction set in "machine").

    python benchmarks/bench_scale.py [--trails 8] [--frames 30] [--flights 4] [--distance 40] [--tasks 200]
                                     [--skip overhead,dataset,sweep]

The flights are the shipped TrailNet (openvino-bf16, one thread each, TrailNet latency fixed at 80 ms, as
`experiment sweep` flies them); the dataset is the detection rig at 320x180 in tiny worlds.
"""

import argparse
import json
import os
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _noop(i):
    return i


def overhead(tasks: int) -> dict:
    """Trivial tasks: start-up, then the time per task once the workers are up (both executors, 2 workers)."""
    import multiprocessing as mp

    from trailnav import cluster

    out = {}
    t0 = time.perf_counter()
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(_noop, range(2)))
        t1 = time.perf_counter()
        list(pool.map(_noop, range(tasks)))
        t2 = time.perf_counter()
    out["local_pool"] = {"start_s": round(t1 - t0, 2), "per_task_ms": round(1000 * (t2 - t1) / tasks, 2)}
    t0 = time.perf_counter()
    ray = cluster.connect("local")
    t1 = time.perf_counter()
    cluster.run_tasks("local", _noop, [(i,) for i in range(2)])
    t2 = time.perf_counter()
    cluster.run_tasks("local", _noop, [(i,) for i in range(tasks)])
    t3 = time.perf_counter()
    out["ray_local"] = {"init_s": round(t1 - t0, 2), "first_tasks_s": round(t2 - t1, 2),
                        "per_task_ms": round(1000 * (t3 - t2) / tasks, 2)}
    del ray
    cluster.shutdown()
    return out


def dataset(trails: int, frames: int, root: Path) -> dict:
    from trailnav import cluster
    from trailnav.sim.dataset import DatasetConfig, write_dataset

    cfg = DatasetConfig(rig="detect", trails=trails, frames_per_trail=frames, width=320, height=180, seed=7,
                        world_preset="tiny")
    out = {}
    for name, kw in (("workers_1", {"workers": 1}), ("workers_2", {"workers": 2}), ("ray_local_2", {"ray": "local"})):
        folder = root / f"dataset-{name}"
        t0 = time.perf_counter()
        write_dataset(folder, cfg, progress=False, **kw)
        wall = time.perf_counter() - t0
        out[name] = {"wall_s": round(wall, 1), "trails_per_min": round(60 * trails / wall, 2),
                     "frames_per_s": round(trails * frames / wall, 2)}
        shutil.rmtree(folder, ignore_errors=True)
    cluster.shutdown()
    for name in ("workers_2", "ray_local_2"):
        out[name]["speedup_vs_1"] = round(out["workers_1"]["wall_s"] / out[name]["wall_s"], 2)
    return out


def sweep(flights: int, distance: float, root: Path) -> dict:
    from trailnav import cluster
    from trailnav.flight.sweep import SweepConfig, run_sweep

    cfg = SweepConfig(worlds=flights, distance_m=distance)
    out = {}
    for name, kw in (("workers_1", {"workers": 1}), ("workers_2", {"workers": 2}), ("ray_local_2", {"ray": "local"})):
        folder = root / f"sweep-{name}"
        t0 = time.perf_counter()
        table = run_sweep(cfg, folder, progress=False, **kw)
        wall = time.perf_counter() - t0
        out[name] = {"wall_s": round(wall, 1), "flights_per_min": round(60 * flights / wall, 2),
                     "flight_m_per_s": round(flights * distance / wall, 2),
                     "at_100pct": table["settings"][0]["at_100pct"]}
        shutil.rmtree(folder, ignore_errors=True)
    cluster.shutdown()
    for name in ("workers_2", "ray_local_2"):
        out[name]["speedup_vs_1"] = round(out["workers_1"]["wall_s"] / out[name]["wall_s"], 2)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trails", type=int, default=8)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--flights", type=int, default=4)
    ap.add_argument("--distance", type=float, default=40.0)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--skip", default="")
    a = ap.parse_args()
    from trailnav.cpu import machine

    os.environ.setdefault("TRAILNAV_RAY_CPUS", "2")
    skip = set(filter(None, a.skip.split(",")))
    root = Path(tempfile.mkdtemp(prefix="bench-scale-"))
    load0 = os.getloadavg()
    result = {"benchmark": "scale", "machine": machine(), "cpus": os.cpu_count()}
    if "overhead" not in skip:
        result["overhead"] = overhead(a.tasks)
    if "dataset" not in skip:
        result["dataset"] = {"trails": a.trails, "frames_per_trail": a.frames, **dataset(a.trails, a.frames, root)}
    if "sweep" not in skip:
        result["sweep"] = {"flights": a.flights, "distance_m": a.distance, **sweep(a.flights, a.distance, root)}
    result["loadavg_before"] = [round(x, 2) for x in load0]
    result["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    shutil.rmtree(root, ignore_errors=True)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
