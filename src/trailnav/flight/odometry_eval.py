"""``trailnav eval-odometry``: the visual odometry, its metric scale and its obstacles measured against the
simulator's ground truth on held-out trails.

Each trail is a simulated flight (test worlds from #4000; by default the ground-truth trail controller steers,
so every trail is flown to its end and the odometry is judged on the same kind of footage a good pilot gives)
with the odometry module on (``FlightConfig.odometry``), exactly as in any flight: it sees the camera frames and
the vehicle's own noisy pose estimate, nothing else. Beside it, for scoring only, each frame's true camera pose
and metric depth are kept. Per trail:

- **trajectory**: ATE RMSE of the odometry's camera positions after one similarity alignment (Umeyama) per
  odometry epoch (a re-initialisation starts a new frame), as metres and as a share of the distance flown in
  that epoch; the relative pose error over 10 m of path; scale drift (how much the best scale changes from one
  10 m stretch to the next); the share of frames tracked and the re-initialisations;
- **online metric scale** (what the drone uses): per frame the median of true depth / scaled depth over the
  tracked points; the time after take-off from which it stays within 10 % of 1;
- **depth**: AbsRel, RMSE and the share within 25 % of the scaled points within 10 m, against the true depth
  at their pixels;
- **obstacles**: per frame with a result, "an obstacle within ``--obstacle-m`` in the corridor" against the same
  question asked of the true depth image (back-projected with the true pose, the same corridor): precision and
  recall; frames without a result are counted as unknown.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import splits
from ..errors import BadInputError
from ..perception.obstacles import CorridorConfig, in_corridor, yaw_level
from ..perception.scale import umeyama
from ..runs import write_json
from ..sim.controller import quat_to_rot
from .simflight import FlightConfig, SimFlight

FIRST_SEED = splits.world_seed("test", 4000)
_FLIP = np.diag([1.0, -1.0, -1.0])  # the simulator's camera axes (x right, y up, z back) -> OpenCV's


@dataclass
class OdometryEvalConfig:
    trails: int = 10
    first_seed: int = FIRST_SEED
    distance_m: float = 250.0
    backend: str = "oracle"  # who steers: the ground-truth controller, or a TrailNet backend
    model: str | None = None
    latency_ms: float | None = 80.0
    obstacle_m: float = 3.0  # "an obstacle within this distance in the corridor"
    depth_max_m: float = 10.0

    def validate(self) -> "OdometryEvalConfig":
        if self.trails < 1:
            raise BadInputError(f"--trails must be >= 1, got {self.trails}")
        if not (math.isfinite(self.distance_m) and self.distance_m >= 10):
            raise BadInputError(f"--distance must be >= 10 m, got {self.distance_m}")
        splits.require_split([self.first_seed + i for i in range(self.trails)], ("test", "val"), "eval-odometry")
        return self


class _ScoredFlight(SimFlight):
    """A flight that also keeps, per camera frame, the truth the odometry is scored against (never fed to it)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.truth: dict[float, tuple] = {}
        self.odometry_outputs = []

    def _capture(self, t: float):
        frame, depth = self.link.sim.render_rgbd()
        frame = dataclasses.replace(frame, t=t)
        if self.nav_t0 is not None:
            self.truth[round(t, 6)] = (frame.pose[0].copy(), quat_to_rot(frame.pose[1]) @ _FLIP,
                                       depth.depth[::4, ::4].astype(np.float32), self.link.true_state())
        return frame


def _true_corridor_nearest(depth_small: np.ndarray, K: np.ndarray, R_wc: np.ndarray, cam_pos: np.ndarray,
                           state, corridor: CorridorConfig) -> float:
    """The nearest true surface in the corridor (same rule as ``corridor_obstacles``) from the subsampled depth."""
    h, w = depth_small.shape
    v, u = np.mgrid[0:h, 0:w]
    z = depth_small.reshape(-1).astype(np.float64)
    ok = np.isfinite(z) & (z < corridor.reach_m + 2.0)
    if not ok.any():
        return math.inf
    uu, vv, z = u.reshape(-1)[ok] * 4 + 1.5, v.reshape(-1)[ok] * 4 + 1.5, z[ok]
    cam = np.column_stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z])
    world = cam @ R_wc.T + cam_pos
    from ..control.frames import quat_to_matrix

    R_body = quat_to_matrix(state.attitude)
    level = (world - state.position) @ yaw_level(R_body)
    hit = level[in_corridor(level, corridor)]
    if len(hit) < corridor.min_points:
        return math.inf
    return float(np.sort(np.hypot(hit[:, 0], hit[:, 1]))[corridor.min_points - 1])


def score_flight(outputs: list, truth: dict, K: np.ndarray, corridor: CorridorConfig, obstacle_m: float,
                 depth_max_m: float, t_nav: float) -> dict:
    """The per-trail numbers (module docstring) from the odometry's outputs and the kept truth."""
    rows = [(o, truth.get(round(o.t, 6))) for o in outputs]
    rows = [(o, tr) for o, tr in rows if tr is not None]
    n = len(rows)
    if not n:
        return {"frames": 0}
    tracked = [(o, tr) for o, tr in rows if o.odometry.ok]
    epochs: dict[int, list] = {}
    for o, tr in tracked:
        epochs.setdefault(o.odometry.epoch, []).append((o, tr))
    ate_sq, ate_len, rpe, drift, ate_frames = 0.0, 0.0, [], [], 0
    for seq in epochs.values():
        if len(seq) < 10:
            continue
        src = np.array([o.odometry.position for o, _ in seq])
        dst = np.array([tr[0] for _, tr in seq])
        seg = np.linalg.norm(np.diff(dst, axis=0), axis=1)
        length = float(seg.sum())
        if length < 2.0:
            continue
        try:
            sim = umeyama(src, dst)
        except BadInputError:
            continue
        err = np.linalg.norm(sim.apply(src) - dst, axis=1)
        ate_sq += float((err ** 2).sum())
        ate_frames += len(seq)
        ate_len += length
        s_path = np.concatenate([[0.0], np.cumsum(seg)])
        aligned = sim.apply(src)
        j = np.searchsorted(s_path, s_path + 10.0)
        for i in range(0, len(seq), 15):
            if j[i] < len(seq):
                rel_est, rel_true = aligned[j[i]] - aligned[i], dst[j[i]] - dst[i]
                rpe.append(float(np.linalg.norm(rel_est - rel_true)) / 10.0)
        # the best scale per 10 m stretch, and its change between stretches
        scales, start = [], 0
        for k in range(1, len(seq)):
            if s_path[k] - s_path[start] >= 10.0:
                dv = np.linalg.norm(src[k] - src[start])
                if dv > 1e-9:
                    scales.append(np.linalg.norm(dst[k] - dst[start]) / dv)
                start = k
        drift += [abs(math.log(b / a)) for a, b in zip(scales, scales[1:]) if a > 0 and b > 0]
    ae, sq, within, scale_err, times = [], [], [], [], []
    tp = fp = fn = tn = unknown = 0
    for o, tr in rows:
        pos, R_wc, depth, state = tr
        if o.similarity is not None and len(o.odometry.points_cam):
            px = np.round(o.odometry.pixels / 4.0 - 0.375).astype(int)
            h, w = depth.shape
            px[:, 0], px[:, 1] = np.clip(px[:, 0], 0, w - 1), np.clip(px[:, 1], 0, h - 1)
            gt = depth[px[:, 1], px[:, 0]].astype(np.float64)
            est = o.similarity.scale * o.odometry.points_cam[:, 2]
            m = np.isfinite(gt) & (gt > 0) & (gt <= depth_max_m)
            if m.sum() >= 5:
                rel = np.abs(est[m] - gt[m]) / gt[m]
                ae.append(rel)
                sq.append((est[m] - gt[m]) ** 2)
                scale_err.append(float(np.median(gt[m] / est[m])) - 1.0)
                times.append(o.t - t_nav)
        if o.obstacles is None:
            unknown += 1
            continue
        seen = o.obstacles.nearest_m < obstacle_m
        true = _true_corridor_nearest(depth, K, R_wc, pos, state, corridor) < obstacle_m
        tp += seen and true
        fp += seen and not true
        fn += true and not seen
        tn += not seen and not true
    settle = None
    if scale_err:
        e = np.abs(np.array(scale_err))
        bad = np.flatnonzero(e > 0.10)
        settle = 0.0 if not len(bad) else (times[bad[-1] + 1] if bad[-1] + 1 < len(times) else None)
    allrel = np.concatenate(ae) if ae else np.zeros(0)
    out = {
        "frames": n, "tracking_pct": round(100.0 * len(tracked) / n, 1), "epochs": len(epochs),
        "ate_rmse_m": round(math.sqrt(ate_sq / ate_frames), 3) if ate_frames else None,
        "ate_pct_of_distance": round(100.0 * math.sqrt(ate_sq / ate_frames) / (ate_len / max(len(epochs), 1)), 2)
        if ate_frames else None,
        "aligned_m": round(ate_len, 1),
        "rpe_per_10m_pct": round(100.0 * float(np.median(rpe)), 2) if rpe else None,
        "scale_drift_per_10m_pct": round(100.0 * float(np.median(drift)), 2) if drift else None,
        "depth_points": int(len(allrel)),
        "depth_absrel": round(float(allrel.mean()), 3) if len(allrel) else None,
        "depth_rmse_m": round(float(np.sqrt(np.concatenate(sq).mean())), 3) if sq else None,
        "depth_within_25pct": round(float((allrel < 0.25).mean()), 3) if len(allrel) else None,
        "scale_error_median_pct": round(100.0 * float(np.median(np.abs(scale_err))), 1) if scale_err else None,
        "scale_settled_s": None if settle is None else round(float(settle), 2),
        "obstacles": {"tp": tp, "fp": fp, "fn": fn, "tn": tn, "unknown": unknown,
                      "precision": round(tp / (tp + fp), 3) if tp + fp else None,
                      "recall": round(tp / (tp + fn), 3) if tp + fn else None},
        "scale_error_series": [[round(t, 2), round(e, 4)] for t, e in zip(times[::5], scale_err[::5])],
    }
    return out


def run_odometry_eval(cfg: OdometryEvalConfig, out: str | Path,
                      progress_ctx: Callable | None = None) -> dict:
    cfg.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    corridor = CorridorConfig()
    from ..flight.compute import LatencyConfig
    from ..runs import read_json

    # a rerun (or a killed run) keeps the trails already scored under the same settings
    old = read_json(out / "odometry.json") if (out / "odometry.json").is_file() else {}
    same = {k: v for k, v in (old.get("config") or {}).items() if k not in ("trails", "first_seed")} == \
        {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("trails", "first_seed")}
    kept = old.get("trails", {}) if same else {}
    trails = {}
    for i in range(cfg.trails):
        seed = cfg.first_seed + i
        if str(seed) in kept:
            trails[str(seed)] = kept[str(seed)]
            continue
        fc = FlightConfig(seed=seed, distance_m=cfg.distance_m, backend=cfg.backend, model=cfg.model,
                          odometry=True, video=False, mcap=False, render=True,
                          latency=LatencyConfig(trailnet_ms=None if cfg.backend == "oracle" else cfg.latency_ms))
        label = f"odometry {splits.describe(seed)['split']} #{splits.index_in_split(seed)}"
        if progress_ctx is not None:
            with progress_ctx(label, cfg.distance_m) as cb:
                flight = _ScoredFlight(fc, progress=cb)
                summary = flight.run()
        else:
            flight = _ScoredFlight(fc)
            summary = flight.run()
        K = flight.link.sim.camera_config.K
        scored = score_flight(flight.odometry_outputs, flight.truth, K, corridor, cfg.obstacle_m, cfg.depth_max_m,
                              flight.nav_t0 or 0.0)
        scored.update({"seed": seed, **splits.describe(seed), "flight_passed": summary.get("passed"),
                       "distance_m": summary.get("distance_m"), "odometry_ms_p50":
                       summary["modules"].get("odometry", {}).get("inference_ms", {}).get("p50")})
        trails[str(seed)] = scored
        write_json(out / "odometry.json", {"config": dataclasses.asdict(cfg), "trails": trails,
                                          "aggregate": aggregate(trails)})
    result = {"config": dataclasses.asdict(cfg), "trails": trails, "aggregate": aggregate(trails)}
    write_json(out / "odometry.json", result)
    plot_scale(trails, out / "scale.png")
    (out / "odometry.md").write_text(markdown(result))
    return result


def aggregate(trails: dict) -> dict:
    def mean(key):
        v = [t[key] for t in trails.values() if t.get(key) is not None]
        return round(float(np.mean(v)), 3) if v else None

    ob = {k: sum(t["obstacles"][k] for t in trails.values() if "obstacles" in t) for k in ("tp", "fp", "fn", "tn",
                                                                                           "unknown")}
    return {"trails": len(trails), **{k: mean(k) for k in (
        "tracking_pct", "ate_pct_of_distance", "ate_rmse_m", "rpe_per_10m_pct", "scale_drift_per_10m_pct",
        "depth_absrel", "depth_rmse_m", "depth_within_25pct", "scale_error_median_pct", "odometry_ms_p50")},
        # a mean of settling times would hide the trails that never settled: count those that did within 5 s
        "scale_settled_s": f"{sum(t.get('scale_settled_s') is not None and t['scale_settled_s'] <= 5.0 for t in trails.values())} of {len(trails)} within 5 s",
        "obstacles": {**ob, "precision": round(ob["tp"] / (ob["tp"] + ob["fp"]), 3) if ob["tp"] + ob["fp"] else None,
                      "recall": round(ob["tp"] / (ob["tp"] + ob["fn"]), 3) if ob["tp"] + ob["fn"] else None}}


_COLUMNS = (("tracked %", "tracking_pct"), ("ATE % of distance", "ate_pct_of_distance"),
            ("RPE / 10 m %", "rpe_per_10m_pct"), ("scale drift / 10 m %", "scale_drift_per_10m_pct"),
            ("depth AbsRel", "depth_absrel"), ("within 25 %", "depth_within_25pct"),
            ("scale settled (s)", "scale_settled_s"))


def markdown(result: dict) -> str:
    c, a = result["config"], result["aggregate"]

    def row(name, r):
        o = r["obstacles"]
        return f"| {name} | " + " | ".join("never" if r.get(k) is None and k == "scale_settled_s" else str(r.get(k))
                                           for _, k in _COLUMNS) + \
            f" | {o['precision']} / {o['recall']} |"

    lines = [f"# Visual odometry against ground truth ({c['trails']} trails of {c['distance_m']:g} m, steered by "
             f"{c['backend']})", "",
             "| trail | " + " | ".join(h for h, _ in _COLUMNS) + f" | obstacle < {c['obstacle_m']:g} m precision / "
             "recall |", "|" + "---|" * (len(_COLUMNS) + 2)]
    lines += [row(f"{t['split']} #{splits.index_in_split(t['seed'])}", t) for t in result["trails"].values()]
    lines.append(row(f"**mean of {a['trails']}**", a))
    return "\n".join(lines) + "\n"


def plot_scale(trails: dict, path: Path) -> None:
    """The online scale's error over time after take-off per trail, and their mean +- 1 sigma."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    grid = np.arange(0.0, 60.0, 0.5)
    series = []
    for t in trails.values():
        s = np.array(t.get("scale_error_series") or [])
        if len(s) < 2:
            continue
        ax.plot(s[:, 0], 100 * s[:, 1], lw=0.6, alpha=0.4)
        series.append(np.interp(grid, s[:, 0], s[:, 1], left=np.nan, right=np.nan))
    if series:
        m = np.nanmean(np.array(series), axis=0)
        sd = np.nanstd(np.array(series), axis=0)
        ax.plot(grid, 100 * m, "k", lw=1.5, label="mean")
        ax.fill_between(grid, 100 * (m - sd), 100 * (m + sd), color="k", alpha=0.15, label="+- 1 sigma")
    ax.axhspan(-10, 10, color="g", alpha=0.08)
    ax.set_xlim(0, 60)
    ax.set_ylim(-60, 60)
    ax.set_xlabel("time after take-off (s)")
    ax.set_ylabel("true / estimated depth - 1 (%)")
    ax.set_title("online metric scale of the visual odometry")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
