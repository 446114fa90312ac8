"""`trailnav experiment obstacles`: does the visual odometry's obstacle stop hold the drone in front of things
TrailNet cannot be trained to see, and only then?

Scenarios on the same held-out zigzags (test worlds from #5000; the scenario changes only what lies where):

- ``trunk``: a fallen trunk lying across the trail at body height (1.2-1.8 m), ``object_at_m`` along it;
- ``branch``: a leafy branch across the trail at 1.3-1.7 m there;
- ``crate``: three crates stacked on the centre line there (2.1-3 m tall);
- ``vehicle``: a parked quad bike across the trail there;
- ``none``: nothing placed.

TrailNet flies (the shipped network, at a fixed 80 ms latency) with the odometry on (``FlightConfig.odometry``);
TrailNet itself knows nothing of obstacles. A flight with an object ends once the obstacle stop has held
``hold_s``; the others fly ``distance_m``. Per flight: did the obstacle stop fire for the object (the drone at most
8 m from it), the drone's true distance to the object when it did and the closest it came (ground truth, for
the report only), collisions, safety-pilot takeovers, and stops for nothing (farther than 8 m from the object,
or with nothing on the trail: false stops). An object flight passes when it ends in a hover held by a stop for
the object with no collision and no takeover; a ``none`` flight when it passes as any flight does
(completed, no collision, no override) without an obstacle stop.

Each flight is a run folder OUT/<scenario>/seed-N (summary.json, events.json, trace.csv, the distance series); a
rerun flies only what is missing. OUT/obstacles.json/.md and obstacles.png (the odometry's distance to the
nearest obstacle against the true distance to the object, over the approach) summarise.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import splits
from ..runs import read_json, write_json
from .compute import ODOMETRY_LATENCY_MS, LatencyConfig
from .simflight import FlightConfig, SimFlight, flown_under_current_revisions

OBSTACLES_K = 5000
SCENARIOS = {"trunk": "trunk", "branch": "branch", "crate": "crate", "vehicle": "vehicle", "none": None}


@dataclass
class ObstaclesConfig:
    scenarios: tuple = tuple(SCENARIOS)
    flights: int = 10
    first_seed: int = splits.world_seed("test", OBSTACLES_K)
    object_at_m: float = 30.0
    distance_m: float = 60.0
    hold_s: float = 3.0
    backend: str = "openvino-bf16"
    model: str | None = None
    latency_ms: float | None = 80.0
    odometry_latency_ms: float | None = ODOMETRY_LATENCY_MS

    def validate(self) -> "ObstaclesConfig":
        from .command import check_scenario_flights

        check_scenario_flights(self.scenarios, SCENARIOS, self.flights, self.object_at_m, self.distance_m)
        splits.require_split(self.seeds(), ("test", "val"), "the obstacles experiment's worlds")
        self.flight_config(self.scenarios[0], self.seeds()[0]).validate()
        return self

    def seeds(self) -> list[int]:
        return [self.first_seed + i for i in range(self.flights)]

    def flight_config(self, scenario: str, seed: int) -> FlightConfig:
        kind = SCENARIOS[scenario]
        overrides = {"placed": ((kind, FlightConfig.start_s + self.object_at_m, 0.0, "across"),)} if kind else {}
        return FlightConfig(seed=seed, trail="zigzag", distance_m=self.distance_m, backend=self.backend,
                            model=self.model, latency=LatencyConfig(trailnet_ms=self.latency_ms,
                                                                  odometry_ms=self.odometry_latency_ms),
                            odometry=True,
                            end_after_obstacle_stop_s=self.hold_s if kind else None, world_overrides=overrides,
                            video=False, mcap=False)


def _placed(flight: SimFlight):
    placed = [o for o in flight.world.objects if o.cls in ("obstacle", "vehicle")]
    return placed[-1] if placed else None


# A stop counts as one for the object when the drone was at most this far from it (the corridor reaches 6 m);
# a stop farther away was for something else, a false stop
FOR_THE_OBJECT_M = 8.0


def flight_series(flight: SimFlight) -> dict:
    """The flight's time, its true distance to the placed object's bounding circle (a trunk's or branch's: its
    axis, which crosses the trail; NaN without an object) and the odometry's nearest obstacle over time."""
    obj = _placed(flight)
    arrays = flight.trace.arrays()
    t = arrays["t"]
    d = np.hypot(arrays["x"] - obj.position[0], arrays["y"] - obj.position[1]) - obj.radius \
        if obj is not None and len(t) else np.full(len(t), np.nan)
    seen = [(o.t, o.obstacles.nearest_m) for o in (flight.odometry_outputs or []) if o.obstacles is not None]
    return {"object": obj is not None, "t": [round(float(x), 3) for x in t],
            "true_m": [None if not np.isfinite(x) else round(float(x), 3) for x in d],
            "seen": [[round(float(a), 3), None if not np.isfinite(b) else round(float(b), 3)] for a, b in seen]}


def flight_row(scenario: str, summary: dict, series: dict) -> dict:
    """One flight's row from its summary and series (so a changed scoring rule re-scores kept flights)."""
    t = np.array(series["t"], dtype=float)
    d = np.array([np.nan if v is None else v for v in series["true_m"]], dtype=float)
    stops = summary.get("obstacle_stops") or []

    def distance_at(ts):
        return round(float(d[int(np.searchsorted(t, ts).clip(0, len(t) - 1))]), 3) if len(t) else None

    at = [distance_at(e["t"]) for e in stops] if series["object"] else [None] * len(stops)
    for_object = [a is not None and np.isfinite(a) and a <= FOR_THE_OBJECT_M for a in at]
    held = str(summary.get("end_reason", "")).startswith("obstacle stop held")
    held_for_object = held and bool(for_object) and for_object[-1]  # the stop that held is the last one
    first = next((a for a, ok in zip(at, for_object) if ok), None)
    row = {"scenario": scenario, "seed": summary.get("seed"), "world": summary.get("split_index"),
           "stopped": any(for_object), "stops": len(stops), "held": held_for_object, "distance_at_stop_m": first,
           "min_distance_m": round(float(np.nanmin(d)), 3) if np.isfinite(d).any() else None,
           "collisions": len(summary.get("collision_events", [])),
           "overrides": summary.get("overrides"), "autonomy_pct": summary.get("autonomy_pct"),
           "false_stops": len(stops) - sum(for_object), "end_reason": summary.get("end_reason"),
           "completed": summary.get("completed"), "obstacles_known_pct":
           (summary.get("odometry") or {}).get("obstacles_known_pct")}
    row["passed"] = (held_for_object and not summary.get("collision_events") and not summary.get("overrides")) \
        if series["object"] else (bool(summary.get("passed")) and not stops)
    return row


def _jsonable(d: dict) -> dict:
    """As it reads back from JSON (tuples become lists), so a stored flight's settings compare equal."""
    import json

    return json.loads(json.dumps(d, default=str))


def obstacles_flight(job, progress=None) -> dict:
    """One flight of the experiment (``fleet``): its row, from its folder when flown before under the same
    settings and today's simulator (flown.json, series.json), else flown now."""
    from .fleet import flight_config

    folder, scenario = Path(job.folder), job.extra["scenario"]
    done = folder / "flown.json"
    if done.is_file() and (folder / "series.json").is_file():
        summary = read_json(folder / "summary.json")
        if read_json(done).get("config") == job.config and flown_under_current_revisions(summary):
            return flight_row(scenario, summary, read_json(folder / "series.json"))
    flight = SimFlight(flight_config(job), folder, progress=progress)
    flight.odometry_outputs = []
    summary = flight.run()
    series = flight_series(flight)
    write_json(folder / "series.json", series)
    write_json(done, {"config": job.config})
    return flight_row(scenario, summary, series)


def run_obstacles(cfg: ObstaclesConfig, out: str | Path, progress_ctx: Callable | None = None, *,
                  workers: int = 1, ray: str | None = None) -> dict:
    """Every scenario over the same worlds; ``workers`` local processes or Ray (``ray``) fly several at once
    (``fleet.run_flights``)."""
    from .fleet import FlightJob, check_workers, run_flights

    cfg.validate()
    check_workers(workers, ray)
    out = Path(out).resolve()
    flights = [(scenario, seed) for scenario in cfg.scenarios for seed in cfg.seeds()]
    jobs = [FlightJob(f"{scenario} #{splits.index_in_split(seed)}", str(out / scenario / f"seed-{seed}"),
                      _jsonable(asdict(cfg.flight_config(scenario, seed))), k, {"scenario": scenario})
            for k, (scenario, seed) in enumerate(flights)]
    landed: dict[int, dict] = {}

    def keep(job, row) -> None:  # the table so far, as each flight lands
        landed[job.index] = row
        rows = [landed[k] for k in sorted(landed)]
        write_json(out / "obstacles.json", {"config": asdict(cfg), "rows": rows, "aggregate": aggregate(rows)})

    rows = run_flights(obstacles_flight, jobs, workers=workers, ray=ray, progress_ctx=progress_ctx, on_done=keep)
    table = {"config": asdict(cfg), "rows": rows, "aggregate": aggregate(rows)}
    write_json(out / "obstacles.json", table)
    (out / "obstacles.md").write_text(markdown(table))
    plot_distances(out, cfg)
    return table


def aggregate(rows: list[dict]) -> dict:
    agg = {}
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        rs = [r for r in rows if r["scenario"] == scenario]
        at = [r["distance_at_stop_m"] for r in rs if r["distance_at_stop_m"] is not None]
        agg[scenario] = {"flights": len(rs), "passed": sum(r["passed"] for r in rs),
                         "stopped": sum(r["stopped"] for r in rs), "held": sum(r["held"] for r in rs),
                         "collisions": sum(r["collisions"] for r in rs), "overrides": sum(r["overrides"] or 0 for r in rs),
                         "false_stops": sum(r["false_stops"] for r in rs),
                         "distance_at_stop_m": [min(at), max(at)] if at else None,
                         "obstacles_known_pct": round(float(np.mean([r["obstacles_known_pct"] or 0 for r in rs])), 1)}
    return agg


def markdown(table: dict) -> str:
    c = table["config"]
    lines = [f"# Obstacle stop ({c['flights']} {splits.split_of(c['first_seed'])} zigzags per scenario, object "
             f"{c['object_at_m']:g} m along, TrailNet {c['backend']} at {c['latency_ms']} ms, odometry at "
             f"{c.get('odometry_latency_ms')} ms)", "",
             "| scenario | passed | obstacle stop fired | held in a hover | distance at stop (m) | collisions | "
             "takeovers | false stops | obstacles known (% of frames) |", "|---|---|---|---|---|---|---|---|---|"]
    for s, a in table["aggregate"].items():
        dist = "-" if a["distance_at_stop_m"] is None else f"{a['distance_at_stop_m'][0]:.1f}-{a['distance_at_stop_m'][1]:.1f}"
        lines.append(f"| {s} | {a['passed']}/{a['flights']} | {a['stopped']} | {a['held']} | {dist} | "
                     f"{a['collisions']} | {a['overrides']} | {a['false_stops']} | {a['obstacles_known_pct']} |")
    return "\n".join(lines) + "\n"


def plot_distances(out: Path, cfg: ObstaclesConfig) -> None:
    """The odometry's nearest obstacle in the corridor against the true distance to the object, per object flight
    (the paper's distance-estimation figure, on our obstacles)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for scenario in cfg.scenarios:
        if SCENARIOS[scenario] is None:
            continue
        for seed in cfg.seeds():
            p = out / scenario / f"seed-{seed}" / "series.json"
            if not p.is_file():
                continue
            s = read_json(p)
            t = np.array(s["t"])
            d = np.array([np.nan if v is None else v for v in s["true_m"]], dtype=float)
            seen = np.array([(a, b) for a, b in s["seen"] if b is not None], dtype=float).reshape(-1, 2)
            if len(seen):
                true_at = np.interp(seen[:, 0], t, d)
                keep = true_at < 12
                ax.scatter(true_at[keep], seen[keep, 1], s=3, alpha=0.4, label=f"{scenario} #{splits.index_in_split(seed)}")
    ax.plot([0, 12], [0, 12], "k--", lw=0.8, label="estimate = truth")
    ax.set_xlabel("true distance to the object (m)")
    ax.set_ylabel("odometry: nearest obstacle in the corridor (m)")
    ax.set_xlim(0, 12)
    ax.set_ylim(0, 8)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "obstacles.png", dpi=110)
    plt.close(fig)
