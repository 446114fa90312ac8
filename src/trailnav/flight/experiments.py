"""The paper's experiments: disturbance recovery (Fig. 7), the long flight, and Table I (see ``table1``).

Each writes its plot and a JSON table into an output folder (a run folder with run.json).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import BadInputError
from ..runs import code_version, read_json, start_run, write_json
from .plots import plot_disturbance
from .safety import SafetyConfig
from .simflight import HELD_OUT_SEED_BASE, REVISIONS, FlightConfig, SimFlight, flown_under_current_revisions


# ---------------------------------------------------------------------- disturbance recovery (Fig. 7)
@dataclass
class Contender:
    """One network in the comparison: a label, a backend (or oracle) and weights; ``use_lateral`` False steers
    with the orientation head only (a 3-class controller)."""

    label: str
    backend: str = "openvino-bf16"
    model: str | None = None
    use_lateral: bool = True


@dataclass
class DisturbanceConfig:
    seed: int = HELD_OUT_SEED_BASE + 500
    length_m: float = 100.0
    trail_width_m: float = 2.0  # the paper: a 2 m wide trail
    altitude_m: float = 2.0  # at 2 m altitude
    waypoint_distance_m: float = 4.0  # 2 m/s: MPC_XY_P 0.5 x 4 m, at MPC_XY_VEL_MAX 2.0
    marks: tuple = ()  # (s in m, side); empty: the paper's three points, scaled to the length (default_marks)
    duration_s: float = 2.0  # a 2 s rotation
    rate_dps: float = 15.0
    recover_lateral_m: float = 0.3  # recovered: back within this of the centre ...
    recover_yaw_deg: float = 10.0  # ... heading within this of the trail ...
    recover_hold_s: float = 1.0  # ... for this long
    camera_width: int = 320
    camera_height: int = 180
    contenders: list[Contender] = field(default_factory=list)


MIN_LENGTH_M = 50.0  # 15 m between marks: the 2 s rotation, TrailNet's ~3 s recovery and the 1 s hold at 2 m/s


def default_marks(length_m: float) -> tuple:
    """The paper's three disturbances (20, 50 and 80 m of its 100 m trail) at the same fractions of the length,
    so that a shorter or longer trail still gets all three, evenly spaced."""
    return tuple((round(f * length_m, 2), side) for f, side in ((0.2, "left"), (0.5, "right"), (0.8, "left")))


def _and(items: list[str]) -> str:
    return ", ".join(items[:-1]) + " and " + items[-1] if len(items) > 1 else "".join(items)


def disturbance_metrics(arrays: dict, disturbances: list[dict], *, recover_lateral_m: float = 0.3,
                        recover_yaw_deg: float = 10.0, recover_hold_s: float = 1.0) -> list[dict]:
    """Per disturbance: largest |lateral| from its start to the next one's start, and the recovery time (from the
    end of the injected rotation until back on the centre line and aligned, held for ``recover_hold_s``)."""
    t, lat, yerr = arrays["t"], arrays["lateral"], arrays["yaw_error"]
    rows = []
    for i, d in enumerate(disturbances):
        t0, t1 = d["t0"], d.get("t1", d["t0"])
        t_next = disturbances[i + 1]["t0"] if i + 1 < len(disturbances) else (t[-1] if len(t) else t1)
        win = (t >= t0) & (t <= t_next)
        max_dev = float(np.max(np.abs(lat[win]))) if win.any() else math.nan
        ok = (np.abs(lat) <= recover_lateral_m) & (np.abs(yerr) <= math.radians(recover_yaw_deg))
        recovery = None
        after = np.nonzero((t >= t1) & (t <= t_next))[0]
        run_start = None
        for j in after:
            if ok[j]:
                if run_start is None:
                    run_start = t[j]
                if t[j] - run_start >= recover_hold_s - 1e-9:
                    recovery = float(run_start - t1)
                    break
            else:
                run_start = None
        rows.append({"side": d["side"], "s_m": round(float(d["s"]), 2), "t_start": round(float(t0), 3),
                     "t_end": round(float(t1), 3), "max_deviation_m": round(max_dev, 3),
                     "recovery_s": None if recovery is None else round(recovery, 3)})
    return rows


def default_contenders(model: str | None = None, backend: str = "openvino-bf16",
                       extra: list[Contender] | None = None) -> list[Contender]:
    """The shipped 6-class TrailNet, the same net steering with its orientation head only (3-class control),
    any 3-class networks given, and the ground-truth oracle for reference. With an oracle ``backend`` no network
    flies: the TrailNet pair would be the two references again under a network's name, so it is left out."""
    from .simflight import ORACLE_BACKENDS

    out = [] if backend in ORACLE_BACKENDS else [
        Contender("TrailNet 6-class", backend, model, True),
        Contender("TrailNet, orientation head only (3-class control)", backend, model, False)]
    out += list(extra or [])
    out += [Contender("oracle 6-class (ground truth)", "oracle", None, True),
            Contender("oracle 3-class (ground truth)", "oracle-3class", None, False)]
    return out


def run_disturbance(cfg: DisturbanceConfig, out: str | Path, progress_ctx: Callable | None = None) -> dict:
    """Fly every contender over the same world with the same disturbances. ``progress_ctx(label, goal_m)``
    returns a context manager yielding a progress callback (see ``trailnav.flight.progress``)."""
    out = Path(out)
    contenders = cfg.contenders or default_contenders()
    from ..deploy.backends import BACKENDS
    from ..deploy.weights import read_header
    from .simflight import ORACLE_BACKENDS

    # every check before the run folder and the first progress bar: one line, not a folder holding run.json
    if not cfg.length_m >= MIN_LENGTH_M:
        raise BadInputError(f"--length must be at least {MIN_LENGTH_M:g} m (the disturbances at 20, 50 and 80 % of "
                            f"it need {0.3 * MIN_LENGTH_M:g} m between them), got {cfg.length_m:g}")
    cfg = dataclasses.replace(cfg, marks=tuple(cfg.marks) or default_marks(cfg.length_m))  # recorded as flown
    if any(not 0 < s < cfg.length_m for s, _ in cfg.marks):
        raise BadInputError(f"disturbance marks {[s for s, _ in cfg.marks]} must lie within the {cfg.length_m:g} m")
    bad = sorted({c.backend for c in contenders} - set(BACKENDS) - set(ORACLE_BACKENDS))
    if bad:
        raise BadInputError(f"--backend {', '.join(bad)}: choose from {', '.join((*BACKENDS, *ORACLE_BACKENDS))}")
    for c in contenders:  # a bad weights file is one line now, not after minutes of flying the others
        if c.model is not None:
            read_header(c.model)
    start_run(out, "experiment-disturbance", {"experiment": dataclasses.asdict(cfg)}, seed=cfg.seed)
    results, panels = [], []
    for c in contenders:
        record_path, key = out / "contenders" / f"{_slug(c.label)}.json", _contender_key(cfg, c)
        try:
            record = read_json(record_path, {})
        except BadInputError:  # torn by a power cut: that contender flies again
            record = {}
        if record.get("key") == key:  # flown by a killed or earlier run under the same settings and code
            results.append(record["result"])
            panels.append({**record["panel"], "s": np.asarray(record["panel"]["s"]),
                           "lateral": np.asarray(record["panel"]["lateral"])})
            continue
        fc = FlightConfig(seed=cfg.seed, trail="straight", distance_m=cfg.length_m, trail_width_m=cfg.trail_width_m,
                          altitude_m=cfg.altitude_m, waypoint_distance_m=cfg.waypoint_distance_m,
                          backend=c.backend, model=c.model, beta2_deg=10.0 if c.use_lateral else 0.0,
                          safety=SafetyConfig(enabled=False), video=False, mcap=False,
                          camera_width=cfg.camera_width, camera_height=cfg.camera_height,
                          disturbances=tuple(cfg.marks), disturbance_duration_s=cfg.duration_s,
                          disturbance_rate_dps=cfg.rate_dps, render=c.backend not in ("oracle", "oracle-3class"))
        ctx = progress_ctx(c.label, cfg.length_m) if progress_ctx else contextlib.nullcontext(None)
        with ctx as cb:
            flight = SimFlight(fc, None, progress=cb)
            summary = flight.run()
        arrays = flight.trace.arrays()
        rows = disturbance_metrics(arrays, flight.disturbance_log, recover_lateral_m=cfg.recover_lateral_m,
                                   recover_yaw_deg=cfg.recover_yaw_deg, recover_hold_s=cfg.recover_hold_s)
        rec = [r["recovery_s"] for r in rows]
        results.append({
            "label": c.label, "backend": c.backend, "model": summary.get("model"), "steering_heads":
                "vo+lo" if c.use_lateral else "vo", "disturbances": rows,
            "mean_recovery_s": round(float(np.mean(rec)), 3) if rec and all(r is not None for r in rec) else None,
            "recovered": sum(r is not None for r in rec), "max_deviation_m": max((r["max_deviation_m"] for r in rows),
                                                                                  default=None),
            "collisions": summary["collisions"], "end_reason": summary["end_reason"],
            "mean_speed_mps": summary["mean_speed_mps"], "distance_m": summary["distance_m"]})
        short = f" ({len(rows)} of {len(cfg.marks)} injected)" if len(rows) < len(cfg.marks) else ""
        panels.append({"label": f"{c.label}: recovery "
                                + ", ".join("-" if r is None else f"{r:.1f}s" for r in rec) + short,
                       "s": arrays["s"], "lateral": arrays["lateral"]})
        record_path.parent.mkdir(exist_ok=True)
        write_json(record_path, {"key": key, "result": results[-1],  # each contender kept as it lands
                                 "panel": {"label": panels[-1]["label"], "s": arrays["s"].tolist(),
                                           "lateral": arrays["lateral"].tolist()}})
    table = {"experiment": "disturbance", "config": dataclasses.asdict(cfg), "results": results}
    write_json(out / "disturbance.json", table)
    plot_disturbance(out / "disturbance.png", panels, trail_width=cfg.trail_width_m,
                     marks=list(cfg.marks),
                     title=f"{cfg.duration_s:g} s rotation injected at {_and([f'{m:g}' for m, _ in cfg.marks])} m "
                           f"({', '.join(side for _, side in cfg.marks)}); straight {cfg.trail_width_m:g} m trail, "
                           f"{cfg.length_m:g} m, {cfg.altitude_m:g} m altitude, ~2 m/s")
    return table


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label) or "contender"


def _contender_key(cfg: "DisturbanceConfig", c: Contender) -> dict:
    """What a contender's flight depends on: the experiment's settings, the contender, its weights file (size and
    time, so a retrained file flies again), the simulator's revisions and the code."""
    model = None
    if c.model is not None:
        st = Path(c.model).stat()
        model = {"path": str(Path(c.model).resolve()), "bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
    return json.loads(json.dumps({"experiment": dataclasses.asdict(cfg), "contender": dataclasses.asdict(c),
                                  "model_file": model, "code": code_version(), **REVISIONS}, default=str))


# ---------------------------------------------------------------------- several held-out flights
def held_out_seeds(n: int, base: int = HELD_OUT_SEED_BASE + 1) -> list[int]:
    if n < 1:
        raise BadInputError("need at least one seed")
    return [base + i for i in range(n)]


def run_heldout(out: str | Path, *, seeds: list[int], distance_m: float = 250.0, trail: str = "zigzag",
                backend: str = "openvino-bf16", model: str | None = None, threads: int | None = None,
                calib: str | None = None, progress_ctx: Callable | None = None) -> dict:
    """Fly the same network over several held-out trails (the autonomy target: 100 % on >= 10 zigzags).
    Each flight is a run folder OUT/seed-N (topdown.png, summary.json; no video); a rerun skips finished ones
    unless they were flown under older revisions (``simflight.REVISIONS``)."""
    import json

    out = Path(out)
    FlightConfig(backend=backend, calib=calib).validate()  # a bad --calib is one line, before any flight
    start_run(out, "experiment-heldout", {"seeds": seeds, "distance_m": distance_m, "trail": trail,
                                          "backend": backend, "model": model}, seed=seeds[0] if seeds else None)
    rows = []
    for seed in seeds:
        run_dir = out / f"seed-{seed}"
        try:
            s = read_json(run_dir / "summary.json", {})
        except BadInputError:  # torn by a power cut: that flight is flown again
            s = {}
        if not flown_under_current_revisions(s):  # not flown yet, or by an older safety pilot or world
            fc = FlightConfig(seed=seed, trail=trail, distance_m=distance_m, backend=backend, model=model,
                              threads=threads, calib=calib, video=False, mcap=False)
            ctx = progress_ctx(f"seed {seed}", distance_m) if progress_ctx else contextlib.nullcontext(None)
            with ctx as cb:
                s = SimFlight(fc, run_dir, progress=cb).run()
        rows.append({k: s.get(k) for k in ("seed", "autonomy_pct", "overrides", "distance_m", "completed",
                                           "mean_abs_lateral_m", "max_abs_lateral_m", "collisions",
                                           "realtime_factor", "end_reason")})
        write_json(out / "heldout.json", {"rows": rows})
    auto = [r["autonomy_pct"] for r in rows]
    table = {"experiment": "heldout", "trail": trail, "distance_m": distance_m, "backend": backend, "model": model,
             "flights": len(rows), "mean_autonomy_pct": round(float(np.mean(auto)), 3) if auto else None,
             "flights_at_100pct": sum(a >= 100.0 for a in auto), "rows": rows}
    write_json(out / "heldout.json", table)
    return table
