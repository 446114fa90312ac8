"""Autonomy as a distribution: held-out worlds x models x settings, one flight each (``trailnav experiment sweep``).

A setting is a model, a backend and one value of every ``vary`` axis (``latency.trailnet_ms=0,80,160``: any
FlightConfig field, dotted for nested ones). Every setting flies the same worlds. The metric is the honest one
(``experiments.flight_at_100pct``: completed, no collision, 100 % autonomy, with TrailNet's compute latency
simulated); the latency is fixed (default 80 ms) unless varied, so that a sweep spread over machines of different
speeds measures the controller, not the machines, and any flight flies the same anywhere (``fleet``).

Writes OUT/sweep.csv (a row per flight), OUT/settings.csv (a row per setting: flights, passes with a 95 % Wilson
interval, autonomy mean / p10 / median), OUT/sweep.md and OUT/sweep.png; each flight's run folder is
OUT/flights/SETTING/seed-N, so a killed sweep flies only what it had not.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import config as config_io
from .. import splits
from ..errors import BadInputError
from ..runs import csv_text, start_run, write_bytes_atomic, write_json
from .experiments import HELDOUT_FLIGHTS_K, check_backends, heldout_row, seed_name
from .compute import DEFAULT_LATENCY_MS, DETECTOR_LATENCY_MS
from .fleet import FlightJob, check_workers, run_flights



@dataclass
class SweepConfig:
    worlds: int = 10
    first_world: int = HELDOUT_FLIGHTS_K  # the first world's number in its split (test #1: the held-out zigzags)
    split: str = "test"
    trail: str = "zigzag"
    distance_m: float = 250.0
    models: tuple = ()  # weights files; empty: the shipped model
    backends: tuple = ("openvino-bf16",)
    vary: tuple = ()  # "FIELD=V1,V2,...": an axis of the grid each
    fixed: tuple = ()  # "FIELD=V": the same for every flight
    latency_ms: float = DEFAULT_LATENCY_MS  # TrailNet's compute latency unless an axis varies it
    threads: int = 1  # inference threads per flight: one core each, as a Ray task or a local worker gets

    def seeds(self) -> list[int]:
        if self.worlds < 1:
            raise BadInputError(f"--worlds must be at least 1, got {self.worlds}")
        if self.split not in splits.BASES:
            raise BadInputError(f"--split must be one of {', '.join(splits.BASES)}, got {self.split!r}")
        first = splits.world_seed(self.split, self.first_world)
        splits.split_of(first + self.worlds - 1)  # one line for worlds beyond the split
        return [first + i for i in range(self.worlds)]


def parse_axis(text: str) -> tuple[str, list]:
    """'latency.trailnet_ms=0,80,160' -> ('latency.trailnet_ms', [0, 80, 160]) (values as JSON where they parse)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        raise BadInputError(f"--vary {text!r}: expected FIELD=V1,V2,... (e.g. latency.trailnet_ms=0,80,160)")
    out = []
    for v in values.split(","):
        v = v.strip()
        try:
            out.append(json.loads(v))
        except json.JSONDecodeError:
            out.append(v)
    if len(set(map(str, out))) != len(out):
        raise BadInputError(f"--vary {text!r}: a value is there twice")
    return key, out


@dataclass(frozen=True)
class Setting:
    name: str  # its folder and its label in the tables
    model: str | None
    backend: str
    values: tuple  # ((field, value), ...) of the vary axes

    def describe(self) -> dict:
        return {"setting": self.name, "model": self.model or ("ground truth" if self.backend.startswith("oracle")
                                                                 else "shipped"), "backend": self.backend,
                **{k: v for k, v in self.values}}


def settings(cfg: SweepConfig) -> list[Setting]:
    """The grid: models (the shipped one when none is given; a missing or bad file is one line) x backends x
    every axis."""
    from ..deploy.weights import read_header
    from .command import resolve_model

    check_backends(cfg.backends)
    axes = [parse_axis(a) for a in cfg.vary]
    keys = [k for k, _ in axes]
    if len(set(keys)) != len(keys):
        raise BadInputError(f"--vary names a field twice: {', '.join(keys)}")
    models = list(cfg.models) or [None]
    out = []
    for m_i, model in enumerate(models):
        for backend in cfg.backends:
            path, _ = resolve_model(model, backend)
            if path is not None:
                read_header(path)
                path = str(Path(path).resolve())
            for combo in itertools.product(*[vals for _, vals in axes]):
                values = tuple(zip(keys, combo))
                model_tag = ("ground-truth" if path is None else Path(model).stem if model else "shipped") \
                    + (f"{m_i}" if len(models) > 1 and path is not None else "")
                name = "_".join([model_tag, backend, *(f"{k}={v}" for k, v in values)])
                out.append(Setting(_slug(name), path, backend, values))
    if len({s.name for s in out}) != len(out):
        raise BadInputError("two settings of the sweep would share a name: give the models different file names")
    return out


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_.=" else "_" for ch in text)


def flight_config(cfg: SweepConfig, setting: Setting, seed: int):
    """The flight a setting flies over a world: the sweep's trail, no video or log, the fixed latency, then
    ``fixed`` and the setting's axis values."""
    from .compute import LatencyConfig
    from .simflight import FlightConfig

    fc = FlightConfig(seed=seed, trail=cfg.trail, distance_m=cfg.distance_m, backend=setting.backend,
                      model=setting.model, threads=cfg.threads, latency=LatencyConfig(trailnet_ms=cfg.latency_ms,
                                                                            detector_ms=DETECTOR_LATENCY_MS),
                      video=False, mcap=False)
    fc = config_io.override(fc, list(cfg.fixed))
    fc = config_io.override(fc, {k: v for k, v in setting.values})
    fc.validate()
    return fc


def sweep_flight(job: FlightJob, progress=None) -> dict:
    """A sweep's flight function (``fleet``): fly or reuse the flight, and its row."""
    from .fleet import fly

    summary, _ = fly(job, progress)
    # the held-out table's row, less the real-time factor: the machine's speed, not the flight's
    return {**job.extra, **{k: v for k, v in heldout_row(summary).items() if k != "realtime_factor"}}


def run_sweep(cfg: SweepConfig, out: str | Path, *, workers: int = 1,
              ray: str | None = None, progress_ctx: Callable | None = None, progress: bool = True) -> dict:
    out = Path(out).resolve()
    seeds = cfg.seeds()
    check_workers(workers, ray)
    grid = settings(cfg)
    jobs = []
    for setting in grid:  # every flight's settings checked before the first flies
        for seed in seeds:
            fc = flight_config(cfg, setting, seed)
            what = " ".join(f"{k}={v}" for k, v in setting.values) or setting.name
            jobs.append(FlightJob(f"{seed_name(seed)} {what}", str(out / "flights" / setting.name / f"seed-{seed}"),
                                  config_io.to_dict(fc), len(jobs), setting.describe()))
    start_run(out, "experiment-sweep", {"sweep": asdict(cfg), "settings": [s.describe() for s in grid]},
              seed=seeds[0])
    rows = run_flights(sweep_flight, jobs, workers=workers, ray=ray, progress_ctx=progress_ctx, progress=progress)
    per_setting = summarise(rows, grid)
    write_bytes_atomic(out / "sweep.csv", csv_text(rows).encode())
    write_bytes_atomic(out / "settings.csv", csv_text(per_setting).encode())
    table = {"experiment": "sweep", "config": asdict(cfg), "worlds": [seed_name(s) for s in (seeds[0], seeds[-1])],
             "settings": per_setting}
    write_json(out / "sweep.json", table)
    write_bytes_atomic(out / "sweep.md", markdown(table).encode())
    plot(out / "sweep.png", rows, per_setting, cfg)
    return table


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a pass rate k/n (sound at k = 0 or k = n, where the normal one is not)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarise(rows: list[dict], grid: list[Setting]) -> list[dict]:
    out = []
    for s in grid:
        rs = [r for r in rows if r["setting"] == s.name]
        auto = np.array([float(r["autonomy_pct"] or 0.0) for r in rs])
        k = sum(bool(r["at_100pct"]) for r in rs)
        lo, hi = wilson(k, len(rs))
        out.append({**s.describe(), "flights": len(rs), "at_100pct": k, "at_100pct_rate": round(k / len(rs), 4),
                    "at_100pct_ci95_low": round(lo, 4), "at_100pct_ci95_high": round(hi, 4),
                    "completed": sum(bool(r["completed"]) for r in rs),
                    "collisions": sum(int(r["collisions"] or 0) for r in rs),
                    "object_stops": sum(int(r.get("object_stops") or 0) for r in rs),
                    "autonomy_mean_pct": round(float(auto.mean()), 3),
                    "autonomy_p10_pct": round(float(np.percentile(auto, 10)), 3),
                    "autonomy_median_pct": round(float(np.median(auto)), 3)})
    return out


def markdown(table: dict) -> str:
    c = table["config"]
    lines = [f"Sweep: {c['worlds']} {c['split']} worlds ({table['worlds'][0]} to {table['worlds'][1]}), "
             f"{c['distance_m']:g} m {c['trail']}s, TrailNet latency fixed {c['latency_ms']:g} ms unless varied "
             f"(the detector's {DETECTOR_LATENCY_MS:g} ms)", "",
             "| setting | flights | at 100 % (95 % interval) | completed | collisions | object stops | "
             "autonomy mean / p10 / median |",
             "|---|---|---|---|---|---|---|"]
    for s in table["settings"]:
        lines.append(f"| {s['setting']} | {s['flights']} | {s['at_100pct']} ({100 * s['at_100pct_ci95_low']:.0f}-"
                     f"{100 * s['at_100pct_ci95_high']:.0f} %) | {s['completed']} | {s['collisions']} | "
                     f"{s['object_stops']} | "
                     f"{s['autonomy_mean_pct']:.1f} / {s['autonomy_p10_pct']:.1f} / "
                     f"{s['autonomy_median_pct']:.1f} % |")
    return "\n".join(lines) + "\n"


def plot(path: Path, rows: list[dict], per_setting: list[dict], cfg: SweepConfig) -> None:
    """Left: each setting's autonomy over its worlds (a point per flight, its box); right: its rate of flights
    at 100 % with the 95 % interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s["setting"] for s in per_setting]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 1.2 + 0.5 * len(names)), sharey=True)
    rng = np.random.default_rng(0)  # the points' vertical jitter only
    for i, name in enumerate(names):
        auto = [float(r["autonomy_pct"] or 0.0) for r in rows if r["setting"] == name]
        a.boxplot([auto], positions=[i], orientation="horizontal", widths=0.5, showfliers=False)
        a.scatter(auto, i + rng.uniform(-0.15, 0.15, len(auto)), s=8, alpha=0.6)
    lowest = min((float(r["autonomy_pct"] or 0.0) for r in rows), default=0.0)
    a.set_xlim(max(0.0, lowest - 5.0), 100.5)
    a.set_xlabel("autonomy (%)")
    a.set_yticks(range(len(names)), names, fontsize=7)
    rate = np.array([s["at_100pct_rate"] for s in per_setting]) * 100
    lo = rate - np.array([s["at_100pct_ci95_low"] for s in per_setting]) * 100
    hi = np.array([s["at_100pct_ci95_high"] for s in per_setting]) * 100 - rate
    b.errorbar(rate, range(len(names)), xerr=[lo, hi], fmt="o", capsize=3)
    b.set_xlim(-2, 102)
    b.set_xlabel("flights at 100 % autonomy (%, 95 % interval)")
    fig.suptitle(f"{cfg.worlds} {cfg.split} worlds, {cfg.distance_m:g} m {cfg.trail}s", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
