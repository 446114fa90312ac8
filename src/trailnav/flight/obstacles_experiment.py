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
``hold_s``; the others fly ``distance_m``. Per flight: did the obstacle stop fire, the drone's true distance to the
object when it did and the closest it came (ground truth, for the report only), collisions, safety-pilot
takeovers, and stops with nothing on the trail (false stops). An object flight passes when it ends in a hover
held by the obstacle stop with no collision and no takeover; a ``none`` flight when it passes as any flight does
(completed, no collision, no override) without an obstacle stop.

Each flight is a run folder OUT/<scenario>/seed-N (summary.json, events.json, trace.csv, the distance series); a
rerun flies only what is missing. OUT/obstacles.json/.md and obstacles.png (the odometry's distance to the
nearest obstacle against the true distance to the object, over the approach) summarise.
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .. import splits
from ..runs import read_json, write_json
from .compute import LatencyConfig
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
                            model=self.model, latency=LatencyConfig(trailnet_ms=self.latency_ms), odometry=True,
                            end_after_obstacle_stop_s=self.hold_s if kind else None, world_overrides=overrides,
                            video=False, mcap=False)


def _placed(flight: SimFlight):
    placed = [o for o in flight.world.objects if o.cls in ("obstacle", "vehicle")]
    return placed[-1] if placed else None


def flight_row(scenario: str, flight: SimFlight, summary: dict) -> tuple[dict, dict]:
    """One flight's row and its distance series (time, odometry's nearest in the corridor, true distance)."""
    obj = _placed(flight)
    arrays = flight.trace.arrays()
    t = arrays["t"]
    # to the object's bounding circle (a trunk's or branch's: its axis, which crosses the trail)
    d = np.hypot(arrays["x"] - obj.position[0], arrays["y"] - obj.position[1]) - obj.radius \
        if obj is not None and len(t) else np.full(len(t), np.nan)
    stops = summary.get("obstacle_stops") or []
    at_stop = None
    if stops and obj is not None and len(t):
        at_stop = round(float(d[int(np.searchsorted(t, stops[0]["t"]).clip(0, len(t) - 1))]), 3)
    hits = [c for c in summary.get("collision_events", []) if c.get("class") in ("obstacle", "vehicle")]
    held = str(summary.get("end_reason", "")).startswith("obstacle stop held")
    row = {"scenario": scenario, "seed": summary.get("seed"), "world": summary.get("split_index"),
           "stopped": bool(stops), "stops": len(stops), "held": held, "distance_at_stop_m": at_stop,
           "min_distance_m": round(float(np.nanmin(d)), 3) if np.isfinite(d).any() else None,
           "collisions": len(summary.get("collision_events", [])), "object_collisions": len(hits),
           "overrides": summary.get("overrides"), "autonomy_pct": summary.get("autonomy_pct"),
           "false_stops": len(stops) if obj is None else 0, "end_reason": summary.get("end_reason"),
           "completed": summary.get("completed"), "obstacles_known_pct":
           (summary.get("odometry") or {}).get("obstacles_known_pct")}
    row["passed"] = (held and not summary.get("collision_events") and not summary.get("overrides")) if obj else \
        (bool(summary.get("passed")) and not stops)
    seen = [(o.t, o.obstacles.nearest_m) for o in (flight.odometry_outputs or []) if o.obstacles is not None]
    series = {"t": [round(float(x), 3) for x in t], "true_m": [round(float(x), 3) for x in d],
              "seen": [[round(float(a), 3), None if not np.isfinite(b) else round(float(b), 3)] for a, b in seen]}
    return row, series


def _jsonable(d: dict) -> dict:
    """As it reads back from JSON (tuples become lists), so a stored flight's settings compare equal."""
    import json

    return json.loads(json.dumps(d, default=str))


def run_obstacles(cfg: ObstaclesConfig, out: str | Path, progress_ctx: Callable | None = None) -> dict:
    cfg.validate()
    out = Path(out)
    rows = []
    for scenario in cfg.scenarios:
        for seed in cfg.seeds():
            folder = out / scenario / f"seed-{seed}"
            done = folder / "row.json"
            if done.is_file():
                old = read_json(done)
                if old.get("config") == _jsonable(asdict(cfg.flight_config(scenario, seed))) and \
                        flown_under_current_revisions(read_json(folder / "summary.json")):
                    rows.append(old["row"])
                    continue
            fc = cfg.flight_config(scenario, seed)
            label = f"{scenario} #{splits.index_in_split(seed)}"
            ctx = progress_ctx(label, cfg.distance_m) if progress_ctx is not None else contextlib.nullcontext()
            with ctx as cb:
                flight = SimFlight(fc, folder, progress=cb)
                flight.odometry_outputs = []
                summary = flight.run()
            row, series = flight_row(scenario, flight, summary)
            write_json(folder / "series.json", series)
            write_json(done, {"config": _jsonable(asdict(fc)), "row": row})
            rows.append(row)
            table = {"config": asdict(cfg), "rows": rows, "aggregate": aggregate(rows)}
            write_json(out / "obstacles.json", table)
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
             f"{c['object_at_m']:g} m along, TrailNet {c['backend']} at {c['latency_ms']} ms)", "",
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
            t, d = np.array(s["t"]), np.array(s["true_m"], dtype=float)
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
