"""Simulator benchmark: prints one JSON line.

    python benchmarks/bench_sim.py                 # render fps + physics (same as `trailnav sim bench --json`)
    python benchmarks/bench_sim.py --dataset 2     # also: images/s of `sim dataset` over 2 trails x 300 poses
                                                   # with one worker per core, extrapolated to 100k images
"""

import argparse
import json
import os
import tempfile
import time

from trailnav.sim.bench import run_bench

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1, help="llvmpipe threads (1 = one core)")
    ap.add_argument("--dataset", type=int, default=0, help="trails to render for the dataset throughput")
    ap.add_argument("--frames-per-trail", type=int, default=300)
    a = ap.parse_args()
    res = {}
    if a.dataset:  # before run_bench: that sets LP_NUM_THREADS for this process
        from trailnav.sim.dataset import DatasetConfig, write_dataset

        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            s = write_dataset(d, DatasetConfig(rig="idsia", trails=a.dataset, frames_per_trail=a.frames_per_trail),
                              workers=os.cpu_count(), progress=False)
            dt = time.perf_counter() - t
        res.update(dataset_images=s["images"], dataset_s=round(dt, 1), dataset_images_per_s=round(s["images"] / dt, 1),
                   dataset_100k_extrapolated_min=round(100000 / (s["images"] / dt) / 60, 1))
    res.update(run_bench(frames=a.frames, threads=a.threads))
    print(json.dumps(res))
