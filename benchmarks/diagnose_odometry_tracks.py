"""Why the visual odometry's new points come out too near: its tracks, or the poses it triangulates them from.

Flies validation worlds on the ground-truth controller with the odometry on (its latency fixed) and, for every
candidate corner the odometry promotes to a map point, triangulates the same two pixels (first sighting, now)
twice: with the odometry's own two poses (what it does) and with the two true camera poses. Each depth is
compared with the rendered depth at the point's pixel (smooth surfaces only: no depth edge within 2 px):

- ``true poses``: true depth / depth from the true poses. 1.0: the tracks are right; otherwise the pixels moved
  wrongly (tracker drift), whatever the poses.
- ``odometry poses``: true depth / (depth from the odometry's poses x the true scale of its last 60 positions), as
  ``diagnose_odometry_depth.py`` reports it for all points.
- ``baseline``: the odometry's baseline between the two poses (x the true scale) over the true one.

    python benchmarks/diagnose_odometry_tracks.py --world 200 --world 201 --distance 50

Validation worlds only.
"""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np

from trailnav import splits
from trailnav.flight.compute import LatencyConfig
from trailnav.flight.simflight import FlightConfig
from trailnav.perception import odometry
from trailnav.perception.scale import umeyama

from diagnose_odometry_depth import _FullDepthFlight  # noqa: E402 (benchmarks/ is on sys.path when run)

PROMOTED: list = []  # (t_first, t_now, first_px, now_px, X odometry frame, R_cw/t_cw first, R_cw/t_cw now)
POSE_T: dict = {}  # the odometry's pose (t_cw bytes) -> the frame time it was made at


def _instrument() -> None:
    VO = odometry.VisualOdometry
    process, promote, first_kf = VO.process, VO._promote, VO._first_keyframe

    def _process(self, t, image, K, encoding="rgb8"):
        self._diag_t = t
        out = process(self, t, image, K, encoding)
        if self._pose is not None:
            POSE_T[(self.epoch, self._pose[1].tobytes())] = t
        return out

    def _first(self, gray):
        POSE_T[(self.epoch, np.zeros(3).tobytes())] = self._diag_t
        return first_kf(self, gray)

    def _promote(self, Ks):
        if len(self._cand_px):
            X, good = self._triangulate(Ks, (self._cand_R, self._cand_t), self._pose, self._cand_first,
                                        self._cand_px)
            for i in np.flatnonzero(good):
                t0 = POSE_T.get((self.epoch, self._cand_t[i].tobytes()))
                if t0 is not None:
                    PROMOTED.append((t0, self._diag_t, self._cand_first[i].copy(), self._cand_px[i].copy(),
                                     X[i].copy(), (self._cand_R[i], self._cand_t[i]), self._pose))
        return promote(self, Ks)

    VO.process, VO._promote, VO._first_keyframe = _process, _promote, _first


def _ray_triangulate(K, c0, R0_wc, c1, R1_wc, px0, px1) -> np.ndarray:
    """Midpoint of the two rays (world frame), as the odometry does."""
    Kinv = np.linalg.inv(K)
    d0 = R0_wc @ (Kinv @ np.array([px0[0], px0[1], 1.0]))
    d1 = R1_wc @ (Kinv @ np.array([px1[0], px1[1], 1.0]))
    d0, d1 = d0 / np.linalg.norm(d0), d1 / np.linalg.norm(d1)
    w0 = c0 - c1
    b, d, e = d0 @ d1, d0 @ w0, d1 @ w0
    den = 1 - b * b
    s0, s1 = (b * e - d) / den, (e - b * d) / den
    return 0.5 * ((c0 + s0 * d0) + (c1 + s1 * d1))


def diagnose(world: int, distance_m: float) -> dict:
    PROMOTED.clear()
    POSE_T.clear()
    fc = FlightConfig(seed=splits.world_seed("val", world), distance_m=distance_m, backend="oracle", odometry=True,
                      video=False, mcap=False, render=True, detector="none", latency=LatencyConfig(odometry_ms=20.0))
    flight = _FullDepthFlight(fc)
    flight.odometry_outputs = []
    flight.run()
    K = flight.link.sim.camera_config.K
    # the true scale of the odometry's trajectory where the point was made: Umeyama on its last 60 camera
    # positions of the same epoch (as diagnose_odometry_depth.py), so slow scale drift does not count here
    rows = [(o, flight.truth.get(round(o.t, 6))) for o in flight.odometry_outputs]
    rows = [(o, tr) for o, tr in rows if tr is not None and o.odometry.ok]
    scale: dict = {}
    for i, (o, _) in enumerate(rows):
        window = [(a, b) for a, b in rows[max(0, i - 60):i + 1] if a.odometry.epoch == o.odometry.epoch]
        if len(window) >= 20:
            try:
                scale[round(o.t, 6)] = umeyama(np.array([a.odometry.position for a, _ in window]),
                                               np.array([b[0] for _, b in window])).scale
            except Exception:
                pass
    ratios = {"true poses": [], "odometry poses": [], "baseline": [], "frames apart": []}
    k5 = np.ones((5, 5), np.uint8)
    for t0, t1, px0, px1, X, (R0, t0c), (R1, t1c) in PROMOTED:
        a, b = flight.truth.get(round(t0, 6)), flight.truth.get(round(t1, 6))
        e = round(t1, 6)
        if a is None or b is None or e not in scale:
            continue
        depth = b[2]
        u, v = int(round(px1[0])), int(round(px1[1]))
        h, w = depth.shape
        if not (2 <= u < w - 2 and 2 <= v < h - 2):
            continue
        patch = depth[v - 2:v + 3, u - 2:u + 3]
        if not np.isfinite(patch).all() or patch.max() > 1.15 * patch.min() or depth[v, u] > 10:
            continue
        z_true = float(depth[v, u])
        Xt = _ray_triangulate(K, a[0], a[1], b[0], b[1], px0, px1)
        z_gt_poses = float((b[1].T @ (Xt - b[0]))[2])
        z_vo = float((R1 @ X + t1c)[2]) * scale[e]
        base_vo = np.linalg.norm((-R0.T @ t0c) - (-R1.T @ t1c)) * scale[e]
        base_true = np.linalg.norm(a[0] - b[0])
        if z_gt_poses > 0 and z_vo > 0 and base_true > 1e-3:
            ratios["true poses"].append(z_true / z_gt_poses)
            ratios["odometry poses"].append(z_true / z_vo)
            ratios["baseline"].append(base_vo / base_true)
            ratios["frames apart"].append(round((t1 - t0) * 30))
    return {"world": f"val #{world}", "promoted": len(PROMOTED), "scored": len(ratios["true poses"]),
            **{k: round(float(np.median(v)), 3) if v else None for k, v in ratios.items()},
            "true poses p25/p75": [round(float(np.percentile(ratios["true poses"], q)), 3) for q in (25, 75)]
            if ratios["true poses"] else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", type=int, action="append")
    ap.add_argument("--distance", type=float, default=50.0)
    args = ap.parse_args()
    _instrument()
    for world in args.world or [200, 201]:
        print(json.dumps(diagnose(world, args.distance)), flush=True)


if __name__ == "__main__":
    main()
