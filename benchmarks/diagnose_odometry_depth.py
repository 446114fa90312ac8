"""Where the visual odometry's depth error comes from: its metric scale, or its own structure against its motion.

Flies validation worlds on the ground-truth controller with the odometry on (its compute latency fixed, so a run
does not depend on the machine's load) and, every tenth tracked frame, compares three scales:

- ``online/true``: the scale the drone uses (``perception.scale``, fitted on the vehicle's own noisy poses) over
  the scale that maps the odometry's last 60 camera positions onto the true ones (Umeyama): is the alignment right?
- depth ratios, each divided by that true trajectory scale: the median of true depth / odometry depth over the
  tracked points, with the true depth read four ways: ``eval`` as ``eval-odometry`` reads it (the depth image
  subsampled 4x, the nearest sample), ``full`` (the point's own pixel), ``smooth`` (the own pixel, only where the
  5x5 neighbourhood's depth varies by less than 15 %: no depth edge) and ``foreground`` (the nearest depth in the
  5x5 neighbourhood). 1.0: the odometry's points sit where its trajectory says; above 1: they are too near.

    python benchmarks/diagnose_odometry_depth.py --world 77 --world 200 --world 201 --distance 50
    python benchmarks/diagnose_odometry_depth.py --world 200 --vo ba_every=0     # an OdometryConfig field changed

Validation worlds only: this is for choosing what to change, never a test world.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import cv2
import numpy as np

from trailnav import splits
from trailnav.flight import odometry_eval
from trailnav.flight.compute import LatencyConfig
from trailnav.flight.simflight import FlightConfig
from trailnav.perception import odometry
from trailnav.perception.scale import umeyama
from trailnav.sim.controller import quat_to_rot


class _FullDepthFlight(odometry_eval._ScoredFlight):
    """As eval-odometry's scored flight, but keeping each frame's depth at full resolution."""

    def _capture(self, t: float):
        frame, depth = self.link.sim.render_rgbd()
        frame = dataclasses.replace(frame, t=t)
        if self.nav_t0 is not None:
            self.truth[round(t, 6)] = (frame.pose[0].copy(), quat_to_rot(frame.pose[1]) @ odometry_eval._FLIP,
                                       depth.depth.astype(np.float32))
        return frame


def _true_depths(depth: np.ndarray, pixels: np.ndarray) -> dict[str, np.ndarray]:
    finite = np.where(np.isfinite(depth), depth, 1e6).astype(np.float32)
    k = np.ones((5, 5), np.uint8)
    lo, hi = cv2.erode(finite, k), cv2.dilate(finite, k)
    h, w = depth.shape
    own = np.round(pixels).astype(int)
    own[:, 0], own[:, 1] = np.clip(own[:, 0], 0, w - 1), np.clip(own[:, 1], 0, h - 1)
    sub = depth[::4, ::4]
    sp = np.round(pixels / 4.0 - 0.375).astype(int)  # eval-odometry's lookup
    sp[:, 0], sp[:, 1] = np.clip(sp[:, 0], 0, sub.shape[1] - 1), np.clip(sp[:, 1], 0, sub.shape[0] - 1)
    at = (own[:, 1], own[:, 0])
    return {"eval": sub[sp[:, 1], sp[:, 0]], "full": depth[at],
            "smooth": np.where(hi[at] <= 1.15 * lo[at], depth[at], np.nan), "foreground": lo[at]}


def diagnose(world: int, distance_m: float, vo_overrides: dict) -> dict:
    seed = splits.world_seed("val", world)
    fc = FlightConfig(seed=seed, distance_m=distance_m, backend="oracle", odometry=True, video=False, mcap=False,
                      render=True, detector="none", latency=LatencyConfig(odometry_ms=20.0))
    flight = _FullDepthFlight(fc)
    flight.odometry_outputs = []
    flight.run()
    rows = [(o, flight.truth.get(round(o.t, 6))) for o in flight.odometry_outputs]
    rows = [(o, tr) for o, tr in rows if tr is not None and o.odometry.ok]
    ratios: dict[str, list] = {k: [] for k in ("online/true", "eval", "full", "smooth", "foreground")}
    for i in range(30, len(rows), 10):
        o, tr = rows[i]
        window = [(a, b) for a, b in rows[max(0, i - 60):i + 1] if a.odometry.epoch == o.odometry.epoch]
        if len(window) < 20 or not len(o.odometry.points_cam):
            continue
        try:
            s_true = umeyama(np.array([a.odometry.position for a, _ in window]),
                             np.array([b[0] for _, b in window])).scale
        except Exception:
            continue
        if o.similarity is not None:
            ratios["online/true"].append(o.similarity.scale / s_true)
        z = o.odometry.points_cam[:, 2]
        for name, gt in _true_depths(tr[2], o.odometry.pixels).items():
            ok = np.isfinite(gt) & (gt > 0) & (gt < 10)
            if ok.sum() > 5:
                ratios[name].append(float(np.median(gt[ok] / z[ok])) / s_true)
    return {"world": f"val #{world}", "distance_m": distance_m, "vo": vo_overrides,
            **{k: round(float(np.median(v)), 3) if v else None for k, v in ratios.items()},
            "samples": len(ratios["full"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", type=int, action="append", help="validation world number (repeatable)")
    ap.add_argument("--distance", type=float, default=50.0)
    ap.add_argument("--vo", action="append", default=[], help="OdometryConfig FIELD=VALUE (repeatable)")
    args = ap.parse_args()
    overrides = dict(s.split("=", 1) for s in args.vo)
    if overrides:  # every VisualOdometry the flights make gets these fields
        original = odometry.VisualOdometry.__init__

        def patched(self, cfg=None):
            original(self, cfg)
            for key, value in overrides.items():
                setattr(self.cfg, key, type(getattr(self.cfg, key))(value))
        odometry.VisualOdometry.__init__ = patched
    for world in args.world or [77, 200, 201]:
        print(json.dumps(diagnose(world, args.distance, overrides)), flush=True)


if __name__ == "__main__":
    main()
