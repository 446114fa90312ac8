"""Inference latency of TrailNet on every backend; prints one JSON line (same as `trailnav bench infer --json`):
per frame as the model ships (mirror-averaged: two passes) and one pass of the bare network, on the CPU and
instruction set named in the JSON's "machine".

Usage: python benchmarks/bench_infer.py [--model PATH] [--iters N] [--backends a,b]
"""

import argparse
import json
import os
import sys

if os.environ.get("OMP_WAIT_POLICY") is None:  # torch's spinning OpenMP threads stall on a shared CPU
    os.execve(sys.executable, [sys.executable, *sys.argv], dict(os.environ, OMP_WAIT_POLICY="PASSIVE"))

from trailnav.deploy.backends import BACKENDS
from trailnav.deploy.bench import bench_infer

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", default=None)
    ap.add_argument("--iters", type=int, default=60)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--backends", default=",".join(BACKENDS))
    a = ap.parse_args()
    print(json.dumps(bench_infer(a.backends.split(","), a.model, iters=a.iters, rounds=a.rounds, threads=a.threads)))
