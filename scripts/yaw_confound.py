"""How much the lateral head reads the camera's yaw as an offset (session 15 diagnostic), from saved logits.

    .venv/bin/python scripts/yaw_confound.py --logits runs/s15/logits/v13__choice4_lateral.npz \
        --data data/sim/choice4_lateral

The logits are ``scripts/mirror_rule.py``'s npz (rows in ``datasets.scan`` order). With s = z_left - z_right of the
lateral head, it prints one JSON line: the least-squares fit s ~ a * offset_m + b * yaw_error_rad + c over every
frame (the simulator's true continuous labels; a perfect head has b = 0), the share of rig poses whose three
cameras come out ordered left > centre > right, and the accuracy if the yaw term were removed (an oracle, since a
flight does not know its yaw error: how much the confusion costs, not a fix).
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from trailnav.learn import datasets as D


def frame_labels(root: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[str, int]]]:
    """(lateral class, true offset m, yaw error rad, pose key) per frame, in ``scan`` order."""
    rows = {}
    for f in sorted(root.glob("*/labels.csv")):
        with open(f, newline="") as fh:
            rows.update({r["path"]: r for r in csv.DictReader(fh)})
    samples = D.scan(root)
    picked = [rows[s.path.relative_to(root).as_posix()] for s in samples]
    return (np.array([s.lo for s in samples]), np.array([float(r["lateral_offset_m"]) for r in picked]),
            np.array([float(r["yaw_error_rad"]) for r in picked]), [(s.trail, s.frame) for s in samples])


def confound(lo_logits: np.ndarray, label: np.ndarray, offset_m: np.ndarray, yaw_rad: np.ndarray,
             poses: list, oracle_k: tuple[float, ...] = (10.0, 20.0, 30.0)) -> dict:
    z = lo_logits.astype(np.float64)
    s = z[:, 0] - z[:, 2]
    x = np.c_[offset_m, yaw_rad, np.ones(len(s))]
    (a, b, c), *_ = np.linalg.lstsq(x, s, rcond=None)
    r2 = 1.0 - float(((s - x @ np.array([a, b, c])) ** 2).mean() / s.var())
    by_pose = defaultdict(dict)
    for i, key in enumerate(poses):
        by_pose[key][int(label[i])] = s[i]
    triplets = [p for p in by_pose.values() if len(p) == 3]
    ordered = sum(p[0] > p[1] > p[2] for p in triplets)
    oracle = {}
    for k in oracle_k:  # move the yaw term k * yaw out of s, split evenly between the two side logits
        zz = z.copy()
        zz[:, 0] -= k / 2 * yaw_rad
        zz[:, 2] += k / 2 * yaw_rad
        oracle[f"{k:g}"] = round(float((zz.argmax(1) == label).mean()), 4)
    return {"n": int(len(s)), "accuracy": round(float((z.argmax(1) == label).mean()), 4),
            "per_metre": round(float(a), 3), "per_radian_yaw": round(float(b), 3), "r2": round(r2, 3),
            "poses": len(triplets), "ordered_poses": round(ordered / max(len(triplets), 1), 4),
            "accuracy_without_yaw_term": oracle}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logits", type=Path, required=True, nargs="+")
    ap.add_argument("--data", type=Path, required=True, help="the lateral-rig folder the logits were computed on")
    args = ap.parse_args()
    label, offset_m, yaw_rad, poses = frame_labels(args.data)
    for f in args.logits:
        z = np.load(f)
        if len(z["lo"]) != len(label) or not np.array_equal(z["lo"], label):
            raise SystemExit(f"{f}: its frames are not {args.data}'s (count or labels differ)")
        out = {"logits": str(f), "plain": confound(z["plain"][:, 3:6], label, offset_m, yaw_rad, poses),
               "mirror": confound((z["plain"] + z["mirror"])[:, 3:6] / 2, label, offset_m, yaw_rad, poses)}
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
