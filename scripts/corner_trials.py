"""Corner trials: short flights through one corner of a long world, each from a different start point.

Sessions 16 and 17 each had a candidate that passed its frame rule and then failed the 1 km release flight at the
same 52 deg corner (seed 900900, s ~718 m), the corner where v6, v10, v12 and bare v13 failed too and v13
mirror-averaged does not. One flight is one draw: whether the vehicle makes the corner depends on where in its
small weave it arrives (v13 mirror-averaged makes it from 2 of 6 other starts). This flies the corner again and
again, each trial starting (from the ground, as a flight does) a few metres further along the approach, in the
very same world (the 1 km world's length is kept), and counts the trials that need no safety-pilot override:

    .venv/bin/python scripts/corner_trials.py --model v13m=models/trailnet.safetensors \
        --model v17=runs/v17/trailnet17.safetensors --corner 900900:718 --corner 900901:705 --starts 6 \
        --out runs/s17/corners.json

(`--backend openvino-int8 --calib DIR` flies the networks in int8.)

Prints one JSON line per trial and a table of pass rates; ``--out`` keeps them all. Information, not a rule:
a rule that wants to use it must say so before its numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from trailnav.flight.simflight import DEFAULT_DISTANCE, FlightConfig, fly

LONG_START_S = FlightConfig().start_s  # where `experiment long` starts; it flies DEFAULT_DISTANCE["long"]
APPROACH_M = (45.0, 20.0)  # first and last start, metres before the corner
PAST_M = 15.0  # a trial ends this far past the corner
CLIMB_S = 8.0  # take-off and climb before the vehicle moves along the trail


def trial_config(seed: int, corner_s: float, start_s: float, model: str | None,
                 backend: str = "openvino-bf16", calib: str | None = None) -> FlightConfig:
    # The world's length (start + distance + margin) must equal the 1 km flight's, or it is a different world.
    goal_s = LONG_START_S + DEFAULT_DISTANCE["long"]
    return FlightConfig(seed=seed, trail="long", start_s=start_s, distance_m=goal_s - start_s, model=model,
                        backend=backend, calib=calib, max_time_s=CLIMB_S + (corner_s + PAST_M - start_s) / 0.9,
                        video=False, mcap=False)


def run_trial(seed: int, corner_s: float, start_s: float, model: str | None, backend: str = "openvino-bf16",
              calib: str | None = None) -> dict:
    """One flight through the corner; ``passed``: no safety-pilot override."""
    summary = fly(trial_config(seed, corner_s, start_s, model, backend, calib))
    return {"seed": seed, "corner_s": corner_s, "start_s": round(start_s, 2), "passed": summary["overrides"] == 0,
            "overrides": summary["overrides"], "override_time_s": summary["override_time_s"],
            "max_abs_lateral_m": summary["max_abs_lateral_m"], "distance_m": summary["distance_m"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", action="append", required=True,
                    help="NAME=PATH (repeatable); NAME=oracle flies the ground-truth controller")
    ap.add_argument("--corner", action="append", required=True, help="SEED:S_M, a long world and its corner")
    ap.add_argument("--starts", type=int, default=6, help="trials per corner and model")
    ap.add_argument("--out", type=Path, help="write every trial and the table here (JSON)")
    ap.add_argument("--backend", default="openvino-bf16", help="the networks' inference backend")
    ap.add_argument("--calib", help="openvino-int8: frames to quantize on (as for fly --calib)")
    args = ap.parse_args()

    try:
        models = dict(m.split("=", 1) for m in args.model)
        corners = [(int(c.split(":")[0]), float(c.split(":")[1])) for c in args.corner]
    except ValueError:
        ap.error("--model is NAME=PATH and --corner is SEED:S_M, e.g. --corner 900900:718")
    trials = []
    for seed, corner_s in corners:
        for start_s in np.linspace(corner_s - APPROACH_M[0], corner_s - APPROACH_M[1], args.starts):
            for name, path in models.items():
                oracle = path == "oracle"
                row = {"model": name, **run_trial(seed, corner_s, float(start_s), None if oracle else path,
                                                  "oracle" if oracle else args.backend,
                                                  None if oracle else args.calib)}
                trials.append(row)
                print(json.dumps(row), flush=True)
    table = {}
    for name in models:
        for seed, _ in corners:
            rows = [t for t in trials if t["model"] == name and t["seed"] == seed]
            table.setdefault(name, {})[str(seed)] = {
                "passed": sum(t["passed"] for t in rows), "trials": len(rows),
                "mean_max_abs_lateral_m": round(float(np.mean([t["max_abs_lateral_m"] for t in rows])), 3)}
    print(json.dumps({"table": table}))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"corners": corners, "models": models, "backend": args.backend,
                                        "trials": trials, "table": table}, indent=1) + "\n")


if __name__ == "__main__":
    main()
