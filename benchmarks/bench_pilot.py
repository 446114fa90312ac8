"""Pilot-loop jitter benchmark: prints one JSON line (same as `trailnav bench pilot --json`).

    python benchmarks/bench_pilot.py [--backend openvino-bf16] [--seconds 20] [--vehicle serve|null]
"""

import argparse
import json

from trailnav.control.bench import bench_pilot

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--backend", default="openvino-bf16")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--vehicle", default="serve", choices=["serve", "null"])
    ap.add_argument("--no-trailnet", action="store_true")
    a = ap.parse_args()
    print(json.dumps(bench_pilot(None if a.no_trailnet else a.backend, a.seconds, a.vehicle)))
