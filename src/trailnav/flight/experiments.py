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
from ..splits import split_of, index_in_split, world_seed
from .plots import plot_disturbance
from .safety import SafetyConfig
from .simflight import REVISIONS, FlightConfig, SimFlight, flown_under_current_revisions, latency_rule

# Default worlds of the experiments: test worlds (trailnav.splits), a separate block of them per use so that no
# two experiments share a world unless they mean to (table1's autonomy flights and `experiment heldout` fly the
# same zigzags, test #1, #2, ...).
HELDOUT_FLIGHTS_K = 1  # held-out zigzags: test #1, #2, ... (table1's autonomy flights, experiment heldout)
DISTURBANCE_K = 500  # the disturbance experiment's straight trail
LONG_K = 900  # the long flight's hilly zigzag
TABLE1_DATA_SEED = 1000  # table1's held-out datasets: this dataset seed drawing test worlds


def seed_name(seed: int) -> str:
    """A world seed as reports print it: 'test #1' (its split and number within it), or the bare number for a
    seed outside every split."""
    try:
        return f"{split_of(seed)} #{index_in_split(seed)}"
    except BadInputError:
        return str(seed)


# ---------------------------------------------------------------------- what counts as a pass
RECORD_KEYS = ("autonomy_pct", "completed", "collisions")  # what an aggregate reads from a flight's summary


def flight_passed(summary: dict) -> bool:
    """Whether a flight reached its distance without a collision, and passed by its own verdict where its summary
    records one (``simflight``'s "passed": completed, nothing hit, no override): the one definition every
    aggregate uses."""
    verdict = summary["passed"] if "passed" in summary else summary.get("completed")
    return bool(verdict) and bool(summary.get("completed")) and int(summary.get("collisions") or 0) == 0


def flight_at_100pct(summary: dict) -> bool:
    """A pass at full autonomy: completed, no collision and 100 % autonomy. A flight that stopped short counts 0
    towards this whatever its autonomy over the part it flew (a crash at 30 m flown without an override is not a
    100 % flight)."""
    return flight_passed(summary) and float(summary.get("autonomy_pct") or 0.0) >= 100.0


def flight_counts(summaries: list[dict]) -> dict:
    """What every experiment table shows beside autonomy: flights, how many completed their distance, collisions
    summed, and passes (completed, no collision, 100 % autonomy)."""
    return {"flights": len(summaries), "completed": sum(bool(s.get("completed")) for s in summaries),
            "collisions": sum(int(s.get("collisions") or 0) for s in summaries),
            "flights_at_100pct": sum(flight_at_100pct(s) for s in summaries)}


def counts_text(c: dict) -> str:
    """'2/3 at 100 % (completed 3/3, 1 collision)': the pass count first, then why the others fell short."""
    n = c["flights"]
    return (f"{c['flights_at_100pct']}/{n} at 100 % (completed {c['completed']}/{n}, {c['collisions']} "
            f"collision{'' if c['collisions'] == 1 else 's'})")


def reusable(summary: dict, also: tuple = ()) -> bool:
    """A cached flight an aggregate may take: flown under today's safety pilot and world (``simflight.REVISIONS``)
    and recording what the aggregate reads (``RECORD_KEYS`` and ``also``); anything else is flown again."""
    return flown_under_current_revisions(summary) and all(k in summary for k in (*RECORD_KEYS, *also))


# ---------------------------------------------------------------------- disturbance recovery (Fig. 7)
@dataclass
class Contender:
    """One controller in the comparison: a label (naming its class count and how it was trained), a backend (or
    oracle) and weights; ``use_lateral`` False steers with the orientation head only (beta2 = 0, redtail's
    dnn_class_count 3). ``classes``: the network's outputs as classes (3 or 6); ``training``: how its weights
    were made; ``role``: "network", "ablation" or "reference" (ground truth)."""

    label: str
    backend: str = "openvino-bf16"
    model: str | None = None
    use_lateral: bool = True
    classes: int | None = None
    training: str = ""
    role: str = "network"


# The paper's Fig. 7 compares TrailNet with two separately trained 3-class networks: Giusti et al.'s and a
# view-orientation-only standard ResNet-18.
BASELINE_ARCHS = ("giusti", "resnet18-3class")
BASELINE_NAMES = {"giusti": "Giusti et al.", "resnet18-3class": "ResNet-18"}
DEFAULT_BASELINE_BUDGET = 200  # optimiser steps of their one (orientation) stage when the experiment trains them


@dataclass
class DisturbanceConfig:
    seed: int = world_seed("test", DISTURBANCE_K)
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

    def checked(self) -> "DisturbanceConfig":
        """The settings checked (one-line errors), with the default marks filled in."""
        split_of(self.seed)
        if not self.length_m >= MIN_LENGTH_M:
            raise BadInputError(f"--length must be at least {MIN_LENGTH_M:g} m (the disturbances at 20, 50 and 80 % "
                                f"of it need {0.3 * MIN_LENGTH_M:g} m between them), got {self.length_m:g}")
        cfg = dataclasses.replace(self, marks=tuple(self.marks) or default_marks(self.length_m))
        if any(not 0 < s < cfg.length_m for s, _ in cfg.marks):
            raise BadInputError(f"disturbance marks {[s for s, _ in cfg.marks]} must lie within the "
                                f"{cfg.length_m:g} m")
        return cfg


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


def weights_description(model: str | None) -> str:
    """How a weights file was made, as a contender's label says it: the shipped model, or the file's name."""
    from ..deploy.weights import shipped_model_or_none

    shipped = shipped_model_or_none()
    if model is None or (shipped is not None and Path(model).resolve() == Path(shipped).resolve()):
        return "shipped model"
    return f"weights {Path(model).name}"


def net_contender(label: str, path: str, backend: str = "openvino-bf16", training: str | None = None) -> Contender:
    """A network from a weights file: its class count read from the file (a 3-output network steers with its
    orientation head only), on ``backend`` unless that is an oracle (a network cannot run on ground truth)."""
    from ..deploy.weights import read_header
    from .simflight import ORACLE_BACKENDS
    from .. import nets

    _, meta = read_header(path)
    classes = int(meta.get("outputs") or nets.arch_info(meta.get("arch"))["outputs"])
    training = training or weights_description(path)
    on = {} if backend in ORACLE_BACKENDS else {"backend": backend}
    return Contender(f"{label} {classes}-class ({training})", model=str(path), use_lateral=classes == 6,
                     classes=classes, training=training, **on)


def baselines_from_table1(folder: str | Path, backend: str = "openvino-bf16", trained_here: bool = False
                          ) -> list[Contender]:
    """The 3-class networks of a `trailnav experiment table1` output folder (``BASELINE_ARCHS``), labelled with
    their training budget; a one-line error naming the command that adds one the folder lacks."""
    folder = Path(folder)
    rows = (read_json(folder / "table1.json", {}) or {}).get("rows", {})
    out = []
    for arch in BASELINE_ARCHS:
        row = rows.get(arch) or {}
        # weights it trained lie in its models/ (table1.json records the path as the run was given it, which
        # may be relative to another folder); weights it was given are where --net said
        path = folder / "models" / f"{arch}.safetensors" if row.get("train_s") is not None else row.get("weights")
        if not row.get("weights") or not Path(path).is_file():
            raise BadInputError(
                f"{folder}: no {arch} weights (table1.json's rows: {', '.join(rows) or 'none'}); add them with "
                f"`trailnav experiment table1 --out {folder} --arch {arch} --skip runtime --skip accuracy "
                f"--skip autonomy` (with that table's other settings)")
        if row.get("train_s") is None:
            training = weights_description(path)
        else:
            steps = row.get("budget_steps")
            budget = f"{steps} step{'' if steps == 1 else 's'}"
            training = (f"trained here, {budget}, table1 recipe" if trained_here
                        else f"trained by table1 in {folder}, {budget}")
        c = net_contender(BASELINE_NAMES[arch], str(path), backend, training)
        if c.classes != 3:
            raise BadInputError(f"{path}: a {c.classes}-class {arch}; the disturbance experiment's baselines are "
                                f"3-class networks")
        out.append(c)
    return out


def train_baselines(folder: str | Path, budget: int = DEFAULT_BASELINE_BUDGET, progress=None, **table1) -> Path:
    """Train the 3-class baselines with table1's recipe and caching (a killed run continues; a rerun under other
    settings is refused) into ``folder``, a table1 output folder; ``table1``: other ``Table1Config`` settings
    (data, threads, ...). Only their training is done: no run time, accuracy or flights."""
    from .table1 import Table1Config, run_table1

    cfg = Table1Config(archs=BASELINE_ARCHS, budget_steps=int(budget),
                       skip=("runtime", "accuracy", "autonomy"), **table1)
    run_table1(cfg, folder, progress=progress)
    return Path(folder)


def default_contenders(model: str | None = None, backend: str = "openvino-bf16",
                       extra: list[Contender] | None = None, ablation: bool = False) -> list[Contender]:
    """The 6-class TrailNet, the 3-class networks given (``extra``: the baselines), and the ground-truth oracles
    for reference; ``ablation`` adds the same TrailNet steering with its orientation head only (a network
    trained for 6 classes run as a 3-class controller: not one of the paper's contenders). With an oracle
    ``backend`` no TrailNet flies: it would be the two references again under a network's name."""
    from .simflight import ORACLE_BACKENDS

    how = weights_description(model)
    out = [] if backend in ORACLE_BACKENDS else [
        Contender(f"TrailNet 6-class ({how})", backend, model, True, classes=6, training=how)]
    out += list(extra or [])
    if ablation and backend not in ORACLE_BACKENDS:
        out.append(Contender(f"ablation: TrailNet 6-class steering with its orientation head only ({how})",
                             backend, model, False, classes=6, training=how, role="ablation"))
    out += [Contender("oracle 6-class (ground truth)", "oracle", None, True, 6, "ground truth", "reference"),
            Contender("oracle 3-class (ground truth)", "oracle-3class", None, False, 3, "ground truth", "reference")]
    return out


def check_backends(backends) -> None:
    """A one-line error for a backend that is neither an inference backend nor an oracle."""
    from ..deploy.backends import BACKENDS
    from .simflight import ORACLE_BACKENDS

    bad = sorted(set(backends) - set(BACKENDS) - set(ORACLE_BACKENDS))
    if bad:
        raise BadInputError(f"--backend {', '.join(bad)}: choose from {', '.join((*BACKENDS, *ORACLE_BACKENDS))}")


def disturbance_contenders(out: str | Path, model: str | None = None, backend: str = "openvino-bf16", *,
                           nets: tuple = (), baselines: str | Path | None = None,
                           budget: int = DEFAULT_BASELINE_BUDGET, ablation: bool = False, table1: dict | None = None,
                           progress: Callable[[str], None] | None = None) -> list[Contender]:
    """The experiment's contenders (``default_contenders``) with their 3-class networks from ``nets`` (LABEL=PATH
    pairs, as tuples), from ``baselines`` (a table1 output folder), or, when neither is given, trained here with
    table1's recipe at ``budget`` steps into OUT/baselines (``train_baselines``; ``table1``: other Table1Config
    settings). An oracle ``backend`` trains nothing: no network of its own flies."""
    from .simflight import ORACLE_BACKENDS

    if isinstance(budget, bool) or int(budget) != budget or budget < 1:
        raise BadInputError(f"--budget must be an integer of at least 1, got {budget}")
    check_backends([backend])  # before minutes of training
    extra = [net_contender(label, path, backend) for label, path in nets]
    if baselines is not None:
        extra += baselines_from_table1(baselines, backend)
    elif not nets and backend not in ORACLE_BACKENDS:
        folder = train_baselines(Path(out) / "baselines", budget, progress=progress, **(table1 or {}))
        extra += baselines_from_table1(folder, backend, trained_here=True)
    return default_contenders(model, backend, extra, ablation=ablation)


def run_disturbance(cfg: DisturbanceConfig, out: str | Path, progress_ctx: Callable | None = None, *,
                    workers: int = 1, ray: str | None = None) -> dict:
    """Fly every contender over the same world with the same disturbances (no contenders: the TrailNet and the
    references, ``default_contenders``; ``disturbance_contenders`` adds the 3-class networks).
    ``progress_ctx(label, goal_m)`` returns a context manager yielding a progress callback (see
    ``trailnav.flight.progress``); ``workers`` local processes or Ray (``ray``) fly several contenders at once
    (``fleet.run_flights``)."""
    from .. import config as config_io
    from ..deploy.weights import read_header
    from .fleet import FlightJob, check_workers, run_flights

    out = Path(out)
    contenders = cfg.contenders or default_contenders()

    # every check before the run folder and the first progress bar: one line, not a folder holding run.json
    cfg = cfg.checked()  # with its marks, recorded as flown
    check_backends({c.backend for c in contenders})
    check_workers(workers, ray)
    for c in contenders:  # a bad weights file is one line now, not after minutes of flying the others
        if c.model is not None:
            read_header(c.model)
    start_run(out, "experiment-disturbance", {"experiment": dataclasses.asdict(cfg)}, seed=cfg.seed)
    records, jobs = {}, []
    for k, c in enumerate(contenders):
        record_path, key = out.resolve() / "contenders" / f"{_slug(c.label)}.json", _contender_key(cfg, c)
        try:
            record = read_json(record_path, {})
        except BadInputError:  # torn by a power cut: that contender flies again
            record = {}
        if record.get("key") == key:  # flown by a killed or earlier run under the same settings and code
            records[k] = record
            continue
        fc = FlightConfig(seed=cfg.seed, trail="straight", distance_m=cfg.length_m, trail_width_m=cfg.trail_width_m,
                          altitude_m=cfg.altitude_m, waypoint_distance_m=cfg.waypoint_distance_m,
                          backend=c.backend, model=None if c.model is None else str(Path(c.model).resolve()),
                          beta2_deg=10.0 if c.use_lateral else 0.0,
                          safety=SafetyConfig(enabled=False), video=False, mcap=False,
                          camera_width=cfg.camera_width, camera_height=cfg.camera_height,
                          disturbances=tuple(cfg.marks), disturbance_duration_s=cfg.duration_s,
                          disturbance_rate_dps=cfg.rate_dps, render=c.backend not in ("oracle", "oracle-3class"))
        jobs.append(FlightJob(c.label, None, config_io.to_dict(fc), k,
                              {"contender": dataclasses.asdict(c), "record": str(record_path), "key": key,
                               "recover": [cfg.recover_lateral_m, cfg.recover_yaw_deg, cfg.recover_hold_s],
                               "marks": len(cfg.marks)}))
    flown = run_flights(disturbance_flight, jobs, workers=workers, ray=ray, progress_ctx=progress_ctx)
    records.update({job.index: record for job, record in zip(jobs, flown)})
    results = [records[k]["result"] for k in range(len(contenders))]
    panels = [{**records[k]["panel"], "s": np.asarray(records[k]["panel"]["s"]),
               "lateral": np.asarray(records[k]["panel"]["lateral"])} for k in range(len(contenders))]
    table = {"experiment": "disturbance", "world": seed_name(cfg.seed), "config": dataclasses.asdict(cfg),
             "results": results}
    write_json(out / "disturbance.json", table)
    plot_disturbance(out / "disturbance.png", panels, trail_width=cfg.trail_width_m,
                     marks=list(cfg.marks),
                     title=f"{cfg.duration_s:g} s rotation injected at {_and([f'{m:g}' for m, _ in cfg.marks])} m "
                           f"({', '.join(side for _, side in cfg.marks)}); straight {cfg.trail_width_m:g} m trail, "
                           f"{cfg.length_m:g} m, {cfg.altitude_m:g} m altitude, ~2 m/s")
    return table


def disturbance_flight(job, progress=None) -> dict:
    """One contender's flight (``fleet``): its result row and its panel of the plot, kept in OUT/contenders as it
    lands."""
    from .fleet import flight_config

    c = Contender(**job.extra["contender"])
    recover_lateral_m, recover_yaw_deg, recover_hold_s = job.extra["recover"]
    flight = SimFlight(flight_config(job), None, progress=progress)
    summary = flight.run()
    arrays = flight.trace.arrays()
    rows = disturbance_metrics(arrays, flight.disturbance_log, recover_lateral_m=recover_lateral_m,
                               recover_yaw_deg=recover_yaw_deg, recover_hold_s=recover_hold_s)
    rec = [r["recovery_s"] for r in rows]
    result = {
        "label": c.label, "classes": c.classes, "training": c.training, "role": c.role,
        "backend": c.backend, "model": summary.get("model"), "steering_heads":
            "vo+lo" if c.use_lateral else "vo", "disturbances": rows,
        "mean_recovery_s": round(float(np.mean(rec)), 3) if rec and all(r is not None for r in rec) else None,
        "recovered": sum(r is not None for r in rec), "max_deviation_m": max((r["max_deviation_m"] for r in rows),
                                                                              default=None),
        "collisions": summary["collisions"], "completed": bool(summary.get("completed")),
        "passed": flight_passed(summary), "end_reason": summary["end_reason"],
        "mean_speed_mps": summary["mean_speed_mps"], "distance_m": summary["distance_m"]}
    marks = job.extra["marks"]
    short = f" ({len(rows)} of {marks} injected)" if len(rows) < marks else ""
    record = {"key": job.extra["key"], "result": result,
              "panel": {"label": f"{c.label}: recovery " + ", ".join("-" if r is None else f"{r:.1f}s" for r in rec)
                                 + short, "role": c.role, "s": arrays["s"].tolist(),
                        "lateral": arrays["lateral"].tolist()}}
    Path(job.extra["record"]).parent.mkdir(parents=True, exist_ok=True)
    write_json(job.extra["record"], record)  # each contender kept as it lands
    return record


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
def held_out_seeds(n: int, base: int = world_seed("test", HELDOUT_FLIGHTS_K)) -> list[int]:
    """``n`` consecutive world seeds from ``base`` (default: the held-out zigzags, test #1, #2, ...)."""
    if n < 1:
        raise BadInputError("need at least one seed")
    split_of(base + n - 1)  # a one-line error for seeds beyond the last split
    return [base + i for i in range(n)]


def run_heldout(out: str | Path, *, seeds: list[int], distance_m: float = 250.0, trail: str = "zigzag",
                backend: str = "openvino-bf16", model: str | None = None, threads: int | None = None,
                calib: str | None = None, latency_ms: float | None = None,
                progress_ctx: Callable | None = None, workers: int = 1, ray: str | None = None) -> dict:
    """Fly the same network over several held-out trails (the autonomy target: 100 % on >= 10 zigzags).
    ``latency_ms``: TrailNet's compute latency fixed (None: this machine's measured compute times).
    Each flight is a run folder OUT/seed-N (topdown.png, summary.json; no video); a rerun skips the flights
    flown under the same settings and today's revisions (``fleet.cached_summary``). ``workers`` local processes
    or Ray (``ray``, a cluster address) fly several at once (``fleet.run_flights``). "At 100 %" counts passes
    only (``flight_at_100pct``)."""
    from .. import config as config_io
    from .compute import LatencyConfig
    from .fleet import FlightJob, check_workers, fly_summary, run_flights

    out = Path(out).resolve()
    latency = LatencyConfig(trailnet_ms=latency_ms)
    # bad settings are one line, before any flight
    FlightConfig(backend=backend, calib=calib, latency=latency).validate()
    check_workers(workers, ray)
    start_run(out, "experiment-heldout", {"seeds": seeds, "distance_m": distance_m, "trail": trail,
                                          "backend": backend, "model": model, "latency": latency.describe()},
              seed=seeds[0] if seeds else None)
    jobs = [FlightJob(seed_name(seed), str(out / f"seed-{seed}"), config_io.to_dict(FlightConfig(
        seed=seed, trail=trail, distance_m=distance_m, backend=backend,
        model=None if model is None else str(Path(model).resolve()), threads=threads, calib=calib,
        latency=latency, video=False, mcap=False)), k) for k, seed in enumerate(seeds)]
    landed: dict[int, dict] = {}

    def keep(job, s) -> None:  # the table so far, in seed order, as each flight lands
        landed[job.index] = heldout_row(s)
        write_json(out / "heldout.json", {"rows": [landed[k] for k in sorted(landed)]})

    rows = [heldout_row(s) for s in run_flights(fly_summary, jobs, workers=workers, ray=ray,
                                                 progress_ctx=progress_ctx, on_done=keep)]
    auto = [r["autonomy_pct"] for r in rows]
    table = {"experiment": "heldout", "trail": trail, "distance_m": distance_m, "backend": backend, "model": model,
             "latency": latency.describe(),
             "mean_autonomy_pct": round(float(np.mean(auto)), 3) if auto else None, **flight_counts(rows),
             "rows": rows}
    write_json(out / "heldout.json", table)
    return table


def heldout_row(s: dict) -> dict:
    """A held-out flight as the table shows it."""
    return {**{k: s.get(k) for k in ("seed", "autonomy_pct", "overrides", "distance_m", "completed",
                                     "mean_abs_lateral_m", "max_abs_lateral_m", "collisions", "realtime_factor",
                                     "end_reason")},
            "world": seed_name(s["seed"]), "passed": flight_passed(s), "at_100pct": flight_at_100pct(s),
            # the detector's stops (none placed in these worlds' trails: each one is a false stop)
            "object_stops": len(s.get("object_stops") or [])}
