"""`trailnav experiment objects`: does the object stop stop the drone for people and animals, and only for them?

Scenarios on the same held-out zigzags (test worlds from #3000; the scenario changes only what stands where):

- ``person``: a person standing on the centre line ``object_at_m`` along the trail, facing the drone;
- ``crouching``: a person crouching on the centre line there, facing the drone (half a standing person's height);
- ``animal``: a dog or deer (the world's draw) standing across the trail there;
- ``walking``: a person on the centre line there strolling along the trail away from the drone at 0.4 m/s
  (slower than the drone: it catches up and must stop);
- ``leaves``: a standing person who, 3 s after the drone has stopped for them, walks off the trail sideways
  (1.2 m/s, to 6 m from the centre line; ``flight.actors``); the pilot's stop is not latched here (redtail's
  latch waits for the operator's A), so the drone may go on by itself, and the flight flies its whole distance;
- ``beside``: a person 3.5 m to the side of the centre line there (off the trail: no reason to stop);
- ``none``: nothing placed (the flight worlds hold no people or animals of their own).

TrailNet flies (the shipped network by default, at a fixed 80 ms latency so that the flights repeat) and the
detector runs as in every flight (``flight.detection``). A person or animal flight ends once the object stop
has held ``hold_s``; the others fly ``distance_m``. Per flight: did it stop, the drone's distance to the object
when it did (ground truth, for the report only), the closest it came, collisions, and stops where there was no
reason to stop (false stops), and for ``leaves`` the time from the person's leaving the trail to the drone's
going on (``time_to_resume_s``). A stop flight passes when it ends in a hover at least ``min_distance_m`` from
the object without touching it; a ``leaves`` flight when it stopped that far away, went on and completed; a
no-stop flight when it completes without a stop.

Not modelled: animals that move.

Each flight is a run folder OUT/<scenario>/seed-N (summary.json, topdown.png, objects.json); a rerun flies only
what is missing or was flown under other settings. OUT/objects.json/.md and objects.png (distance to the object
over time) summarise.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import splits
from ..errors import BadInputError
from ..runs import read_json, start_run, write_bytes_atomic, write_json
from .compute import DEFAULT_LATENCY_MS, DETECTOR_LATENCY_MS, LatencyConfig
from ..control.pilot import DEFAULT_STOP_FAR_LATERAL_M, DEFAULT_STOP_FAR_M, DEFAULT_STOP_LATERAL_M
from .simflight import FlightConfig, SimFlight, flown_under_current_revisions

OBJECTS_K = 3000  # test worlds #3000, #3001, ...
SCENARIOS = {"person": ("person", 0.0, "towards"), "crouching": ("crouching", 0.0, "towards"), "animal": ("animal", 0.0, "across"),
             "walking": ("person", 0.0, "away"), "leaves": ("person", 0.0, "towards"),
             "beside": ("person", 3.5, "across"), "none": None}
STOP_SCENARIOS = ("person", "crouching", "animal", "walking")  # the flight should end in a hover in front of the object
# flight.actors. The walker strolls at 0.4 m/s: the drone flies at about 1 m/s, so it closes from 35 m to the stop's
# 11 m within the flight (at 0.7 m/s it would close only 0.3 m/s and end a 60 m flight 15 m behind, never stopped for).
MOTION = {"walking": ("walk", 0.4), "leaves": ("leave", 1.2)}


@dataclass
class ObjectsConfig:
    scenarios: tuple = tuple(SCENARIOS)
    flights: int = 10  # worlds per scenario
    first_seed: int = splits.world_seed("test", OBJECTS_K)
    object_at_m: float = 35.0  # along the trail from the start point
    distance_m: float = 60.0  # what a flight without a stop flies
    hold_s: float = 3.0  # a stop flight ends once the object stop has held this long
    min_distance_m: float = 3.0  # a stop closer than this fails
    detector: str = "auto"
    detector_backend: str = "openvino-bf16"
    backend: str = "openvino-bf16"
    model: str | None = None
    latency_ms: float | None = DEFAULT_LATENCY_MS  # TrailNet's, fixed (None: measured)
    detector_latency_ms: float | None = DETECTOR_LATENCY_MS  # the detector's, fixed (None: measured)
    centre_fraction: float = 1.0  # the pilot's object_stop_centre_fraction (1.0: redtail's whole-frame rule)
    lateral_m: float | None = DEFAULT_STOP_LATERAL_M  # the pilot's object_stop_lateral_m (None: any, redtail's rule)
    stop_min_prob: float | None = None  # the pilot's object_stop_min_prob (None: the detector's own)
    class_min_prob: dict | None = None  # the pilot's object_stop_class_min_prob (None: the detector's own)
    extra: dict = field(default_factory=dict)  # further FlightConfig settings

    def validate(self) -> "ObjectsConfig":
        from .command import check_scenario_flights

        check_scenario_flights(self.scenarios, SCENARIOS, self.flights, self.object_at_m, self.distance_m)
        splits.require_split(self.seeds(), ("test", "val"), "the objects experiment's worlds")
        fc = self.flight_config(self.scenarios[0], self.seeds()[0])
        fc.validate()
        from .detection import detector_path

        if detector_path(self.detector) is None:
            raise BadInputError("the objects experiment needs a detector: train one (`trailnav train-detector`) "
                                "and pass --detector PATH, or install the shipped models/detector.safetensors")
        return self

    def seeds(self) -> list[int]:
        return [self.first_seed + i for i in range(self.flights)]

    def flight_config(self, scenario: str, seed: int) -> FlightConfig:
        placed = SCENARIOS[scenario]
        overrides = {"placed": ((placed[0], FlightConfig.start_s + self.object_at_m, placed[1], placed[2]),)} \
            if placed else {}
        stop = scenario in STOP_SCENARIOS
        motion, speed = MOTION.get(scenario, ("none", 0.7))
        return FlightConfig(seed=seed, trail="zigzag", distance_m=self.distance_m, backend=self.backend,
                            model=self.model, latency=LatencyConfig(trailnet_ms=self.latency_ms,
                                                                  detector_ms=self.detector_latency_ms),
                            detector=self.detector, detector_backend=self.detector_backend,
                            end_after_object_stop_s=self.hold_s if stop else None, world_overrides=overrides,
                            object_stop_latch=scenario != "leaves", placed_motion=motion, placed_speed_mps=speed,
                            object_stop_centre_fraction=self.centre_fraction,
                            object_stop_lateral_m=self.lateral_m,
                            object_stop_min_prob=self.stop_min_prob,
                            object_stop_class_min_prob=self.class_min_prob, video=False, mcap=False, **self.extra)


def flight_metrics(scenario: str, summary: dict, arrays: dict, placed_xy, cfg: ObjectsConfig,
                   events: list | None = None, object_xy=None) -> dict:
    """One flight's row: the stop, the distances to the placed object, collisions, false stops, passed.
    ``object_xy``: (T, 2) the object's position at each trace row where it moved, else ``placed_xy`` throughout."""
    t = arrays["t"]
    stops = summary.get("object_stops") or []
    if object_xy is not None and len(object_xy) == len(t):
        d = np.hypot(arrays["x"] - object_xy[:, 0], arrays["y"] - object_xy[:, 1])
    elif placed_xy is not None and len(t):
        d = np.hypot(arrays["x"] - placed_xy[0], arrays["y"] - placed_xy[1])
    else:
        d = np.full(len(t), np.nan)
    at_stop = None
    if stops and placed_xy is not None and len(t):
        i = int(np.searchsorted(t, stops[0]["t"]).clip(0, len(t) - 1))
        at_stop = round(float(d[i]), 3)
    hits = [c for c in summary.get("collision_events", []) if c.get("class") in ("person", "animal")]
    stop_wanted = scenario in STOP_SCENARIOS
    held = str(summary.get("end_reason", "")).startswith("object stop held")
    row = {"scenario": scenario, "seed": summary.get("seed"), "world": summary.get("split_index"),
           "stopped": bool(stops), "stops": len(stops), "held": held,
           "distance_at_stop_m": at_stop,
           "min_distance_m": round(float(np.nanmin(d)), 3) if np.isfinite(d).any() else None,
           "collisions": len(hits), "false_stops": 0 if stop_wanted else len(stops),
           "first_stop_reason": stops[0]["reason"] if stops else None,
           "completed": summary.get("completed"), "end_reason": summary.get("end_reason"),
           "distance_m": summary.get("distance_m"),
           # the most confident box the stop looked at (any probability): how high a stop threshold could go
           # before this flight would (not) have stopped; choose the threshold on validation flights
           "max_candidate_prob": max((c[1] for c in summary.get("object_stop_candidates") or []), default=None),
           "max_candidate_prob_by_class": _max_by_class(summary.get("object_stop_candidates") or [])}
    if scenario == "leaves":
        ev = events or []
        off = next((e["t"] for e in ev if e["kind"] == "object_off_trail"), None)
        resumed = next((e["t"] for e in ev if e["kind"] == "object_stop_end" and off is not None and e["t"] >= off),
                       None) if off is not None else None
        # the stop may already have ended while the person was still on their way off the trail
        if off is not None and resumed is None and not (ev and _stopped_at(ev, off)):
            resumed = off
        row["time_to_resume_s"] = round(resumed - off, 3) if resumed is not None else None
        row["false_stops"] = max(0, len(stops) - 1)  # stops after the first: for a person no longer on the trail
        row["passed"] = bool(stops and at_stop is not None and at_stop >= cfg.min_distance_m and not hits
                             and summary.get("completed"))
    elif stop_wanted:
        row["passed"] = bool(held and at_stop is not None and at_stop >= cfg.min_distance_m and not hits)
    else:
        row["passed"] = bool(summary.get("completed") and not stops and not hits)
    return row


def _max_by_class(candidates: list) -> dict:
    """The most confident candidate box per class (``{class: prob}``), for per-class stop thresholds."""
    out: dict[str, float] = {}
    for _, prob, name in candidates:
        out[name] = max(out.get(name, 0.0), prob)
    return out


def _stopped_at(events: list, t: float) -> bool:
    """Whether an object stop held at time ``t`` (from the object_stop / object_stop_end events)."""
    state = False
    for e in events:
        if e["t"] > t:
            break
        if e["kind"] == "object_stop":
            state = True
        elif e["kind"] == "object_stop_end":
            state = False
    return state


def _placed_xy(flight: SimFlight, scenario: str):
    """Where the placed object stood at the start (a moving one's first point)."""
    if SCENARIOS[scenario] is None:
        return None
    if flight.actor is not None:
        return list(flight.actor.path[0][1:3])
    cls = "person" if SCENARIOS[scenario][0] == "crouching" else SCENARIOS[scenario][0]
    return [float(v) for v in flight.world.objects_of(cls)[-1].position[:2]]  # placed after the random ones


def objects_flight(job, progress=None) -> dict:
    """One flight of the experiment (``fleet``): its row and distance curve, from OUT/<scenario>/seed-N's
    objects.json when flown before under the same settings and today's simulator, else flown now."""
    from .. import config as config_io
    from .fleet import flight_config

    run_dir, scenario = Path(job.folder), job.extra["scenario"]
    cfg = config_io.from_dict(ObjectsConfig, job.extra["experiment"])
    cached = read_json(run_dir / "objects.json", {}) if (run_dir / "objects.json").is_file() else {}
    if cached.get("config") == job.config and flown_under_current_revisions(read_json(run_dir / "summary.json", {})):
        return {"row": cached["row"], "curve": cached.get("curve", {})}
    flight = SimFlight(flight_config(job), run_dir, progress=progress)
    summary = flight.run()
    arrays = flight.trace.arrays()
    xy = _placed_xy(flight, scenario)
    obj_xy = flight.actor.position_at(arrays["t"]) if flight.actor is not None else None
    row = flight_metrics(scenario, summary, arrays, xy, cfg, flight.events, obj_xy)
    if xy is None:
        curve = {}
    else:
        oxy = obj_xy if obj_xy is not None else np.tile(xy, (len(arrays["t"]), 1))
        d = np.hypot(arrays["x"] - oxy[:, 0], arrays["y"] - oxy[:, 1])
        curve = {"t": [round(float(v), 2) for v in arrays["t"][::4]], "d": [round(float(v), 3) for v in d[::4]]}
    write_json(run_dir / "objects.json", {"config": job.config, "row": row, "curve": curve})
    return {"row": row, "curve": curve}


def run_objects(cfg: ObjectsConfig, out: str | Path, progress_ctx: Callable | None = None, *, workers: int = 1,
                ray: str | None = None) -> dict:
    """Every scenario over the same worlds; ``workers`` local processes or Ray (``ray``) fly several at once
    (``fleet.run_flights``)."""
    from .. import config as config_io
    from .fleet import FlightJob, check_workers, run_flights

    out = Path(out).resolve()
    cfg.validate()
    check_workers(workers, ray)
    start_run(out, "experiment-objects", asdict(cfg), seed=cfg.first_seed)
    flights = [(scenario, seed) for scenario in cfg.scenarios for seed in cfg.seeds()]
    jobs = [FlightJob(f"{scenario} {splits.describe(seed)['split_index']}", str(out / scenario / f"seed-{seed}"),
                      _key(cfg.flight_config(scenario, seed)), k,
                      {"scenario": scenario, "experiment": config_io.to_dict(cfg)})
            for k, (scenario, seed) in enumerate(flights)]
    landed: dict[int, dict] = {}

    def keep(job, result) -> None:  # the rows so far, as each flight lands
        landed[job.index] = result["row"]
        write_json(out / "objects.json", {"rows": [landed[k] for k in sorted(landed)]})

    results = run_flights(objects_flight, jobs, workers=workers, ray=ray, progress_ctx=progress_ctx, on_done=keep)
    rows = [r["row"] for r in results]
    curves = {flight: r["curve"] for flight, r in zip(flights, results)}
    table = {"experiment": "objects", "config": asdict(cfg), "scenarios": aggregate(rows), "rows": rows}
    write_json(out / "objects.json", table)
    write_bytes_atomic(out / "objects.md", markdown(table).encode())
    plot(out / "objects.png", curves, cfg)
    return table


def _key(fc: FlightConfig) -> dict:
    """The flight's settings as they read back from JSON (tuples as lists), to compare with a cached flight's."""
    import json

    from .. import config as config_io

    return json.loads(json.dumps(config_io.to_dict(fc), default=str))


def aggregate(rows: list[dict]) -> dict:
    out = {}
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        rs = [r for r in rows if r["scenario"] == scenario]
        dists = [r["distance_at_stop_m"] for r in rs if r["distance_at_stop_m"] is not None]
        resume = [r["time_to_resume_s"] for r in rs if r.get("time_to_resume_s") is not None]
        probs = [r["max_candidate_prob"] for r in rs if r.get("max_candidate_prob") is not None]
        out[scenario] = {"time_to_resume_s": {"median": float(np.median(resume)), "max": max(resume),
                                              "resumed": len(resume)} if resume else None,
                         "flights": len(rs), "passed": sum(r["passed"] for r in rs),
                         "max_candidate_prob": {"min": min(probs), "max": max(probs),
                                                "flights": len(probs)} if probs else None,
                         "stopped": sum(r["stopped"] for r in rs), "false_stops": sum(r["false_stops"] for r in rs),
                         # a latched stop re-held after each safety-pilot takeover counts again in false_stops
                         "false_stop_flights": sum(bool(r["false_stops"]) for r in rs),
                         "collisions": sum(r["collisions"] for r in rs),
                         "distance_at_stop_m": {"min": min(dists), "median": float(np.median(dists)),
                                                "max": max(dists)} if dists else None}
    return out


def _threshold_text(c: dict) -> str:
    from .detection import detector_path, stop_class_thresholds, stop_threshold

    p = c.get("stop_min_prob", 0.2)
    text = f"{p:g}" if p is not None else f"{stop_threshold(detector_path(c['detector'])):g} (the detector's own)"
    given = c.get("class_min_prob")
    by_class = given if given is not None else stop_class_thresholds(detector_path(c["detector"]))
    if by_class:
        text += " (" + ", ".join(f"{k} {v:g}" for k, v in sorted(by_class.items())) \
            + ("" if given is not None else ": the detector's own") + ")"
    return text


def _lateral_text(lateral_m: float | None) -> str:
    """The lateral rule the flights flew under (the pilot's far limit is its default)."""
    if not lateral_m:
        return ""
    far = f" ({DEFAULT_STOP_FAR_LATERAL_M:g} m beyond {DEFAULT_STOP_FAR_M:g} m ahead)" \
        if DEFAULT_STOP_FAR_LATERAL_M < lateral_m else ""
    return f", standing within {lateral_m:g} m of the drone's heading and turning line{far}"


def markdown(table: dict) -> str:
    c = table["config"]
    latency = "measured" if c["latency_ms"] is None else f"fixed {c['latency_ms']:g} ms"
    det_ms = c.get("detector_latency_ms")
    det_latency = "measured" if det_ms is None else f"fixed {det_ms:g} ms"
    trailnet = "ground truth" if str(c["backend"]).startswith("oracle") else (c["model"] or "shipped")
    split = splits.describe(c["first_seed"])["split"]
    lines = [f"Objects experiment: {c['flights']} {split} zigzag(s) per scenario from seed {c['first_seed']}, object "
             f"{c['object_at_m']:g} m along the trail; detector {c['detector']} ({c['detector_backend']}, latency "
             f"{det_latency}); "
             f"TrailNet {trailnet} ({c['backend']}, latency {latency}); object stop for boxes centred in the middle "
             f"{c.get('centre_fraction', 1.0):g} of the frame's width"
             + _lateral_text(c.get("lateral_m"))
             + f", at probability {_threshold_text(c)} or more", "",
             "| scenario | flights | passed | stopped | distance at stop (min / median / max) | false stops (flights) | "
             "collisions | time to resume (median / max) | most confident stop box (min / max of flights) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, a in table["scenarios"].items():
        d, r = a["distance_at_stop_m"], a.get("time_to_resume_s")
        ds = f"{d['min']:.1f} / {d['median']:.1f} / {d['max']:.1f} m" if d else "-"
        rs = f"{r['median']:.1f} / {r['max']:.1f} s ({r['resumed']} resumed)" if r else "-"
        p = a.get("max_candidate_prob")
        ps = f"{p['min']:.2f} / {p['max']:.2f} ({p['flights']} of {a['flights']} saw one)" if p else "none seen"
        lines.append(f"| {name} | {a['flights']} | {a['passed']} | {a['stopped']} | {ds} | {a['false_stops']} ({a['false_stop_flights']}) | "
                     f"{a['collisions']} | {rs} | {ps} |")
    return "\n".join(lines) + "\n"


def plot(path: Path, curves: dict, cfg: ObjectsConfig) -> None:
    """Distance to the object over time, one line per flight with an object, one panel per scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s for s in cfg.scenarios if SCENARIOS[s] is not None]
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(4.5 * max(1, len(names)), 3.4), squeeze=False)
    for ax, name in zip(axes[0], names):
        for (scenario, seed), c in curves.items():
            if scenario == name and c:
                ax.plot(c["t"], c["d"], lw=1)
        ax.axhline(cfg.min_distance_m, color="r", ls="--", lw=0.8)
        ax.set_title(name)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("distance to the object (m)")
        ax.set_ylim(bottom=0)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
