"""`trailnav experiment ...`: the paper's experiments (disturbance recovery, Table I, the 1 km flight)."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path
from typing import Optional

import typer

from ._app import FLIGHT_RAY, FLIGHT_WORKERS, experiment_app


def _print_json(data) -> None:
    print(json.dumps(data, indent=2, default=str))


def _pairs(items: list[str], what: str) -> list[tuple[str, str]]:
    from ..errors import BadInputError

    bad = [t for t in items if "=" not in t]
    if bad:
        raise BadInputError(f"--net {bad[0]!r}: expected {what}")
    return [tuple(part.strip() for part in t.split("=", 1)) for t in items]


@experiment_app.command("disturbance")
def disturbance(
    out: Path = typer.Option(Path("runs/disturbance"), help="Output folder (plot + JSON table; the 3-class "
                                                            "baselines it trains in OUT/baselines)."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights (default: the shipped model)."),
    backend: str = typer.Option("openvino-bf16", help="Inference backend; oracle: no network, only the "
                                                       "ground-truth controllers (and any --net / --baselines)."),
    net: list[str] = typer.Option([], help="A 3-class (or other) network to compare, LABEL=PATH (repeatable), "
                                           "e.g. 'Giusti et al.=models/giusti.safetensors'; with --net or "
                                           "--baselines nothing is trained."),
    baselines: Optional[Path] = typer.Option(None, help="A `trailnav experiment table1` output folder holding "
                                                        "trained giusti and resnet18-3class weights."),
    budget: int = typer.Option(200, help="Training steps for the 3-class baselines when neither --net nor "
                                         "--baselines is given (table1's recipe, cached in OUT/baselines)."),
    ablation: bool = typer.Option(False, help="Also fly TrailNet steering with its orientation head only "
                                              "(an ablation, not one of the paper's contenders)."),
    seed: Optional[int] = typer.Option(None, help="World seed (default: test world #500, 20000000500, held out "
                                                  "from training; trailnav.splits)."),
    length: float = typer.Option(100.0, help="Trail length in metres (at least 50); the disturbances are at 20, "
                                             "50 and 80 % of it."),
    threads: Optional[int] = typer.Option(None, help="Threads for training the baselines."),
    no_oracle: bool = typer.Option(False, help="Leave out the ground-truth reference controllers."),
    workers: int = FLIGHT_WORKERS,
    ray: Optional[str] = FLIGHT_RAY,
):
    """The paper's Fig. 7: a straight 2 m wide trail at 2 m/s and 2 m altitude; a 2 s rotation injected left or
    right at three points (20, 50 and 80 % of --length); the 6-class TrailNet against separately trained 3-class
    networks (Giusti et al. and a view-orientation-only ResNet-18, which steer with their orientation head only).
    Writes disturbance.png and disturbance.json (recovery time and largest deviation per disturbance)."""
    from ..errors import BadInputError
    from ..flight.command import resolve_model
    from ..flight.experiments import DisturbanceConfig, disturbance_contenders, run_disturbance, seed_name
    from ..flight.progress import flight_progress

    if not length > 0:
        raise BadInputError(f"--length must be > 0 m, got {length}")
    cfg = DisturbanceConfig(length_m=length, **({} if seed is None else {"seed": seed}))
    cfg.checked()  # bad settings are one line before minutes of training
    model_path, _ = resolve_model(model, backend)  # no shipped model: one line now, not after the folder
    if out.exists() and not out.is_dir():  # a file where the folder goes: one line before any training
        raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(out))
    contenders = disturbance_contenders(out, model_path, backend, nets=_pairs(net, "LABEL=PATH"),
                                        baselines=baselines, budget=budget, ablation=ablation,
                                        table1={"threads": threads},
                                        progress=lambda text: print(f"[baselines] {text}", flush=True))
    if no_oracle:
        contenders = [c for c in contenders if c.role != "reference"]
    if not contenders:  # an empty list would mean the defaults to run_disturbance
        raise BadInputError(f"--backend {backend} flies no network and --no-oracle leaves out the ground-truth "
                            f"controllers: nothing to fly (add --net LABEL=WEIGHTS)")
    cfg.contenders = contenders
    print(f"world: seed {cfg.seed} ({seed_name(cfg.seed)}), straight {cfg.trail_width_m:g} m trail, {length:g} m")
    from .. import cluster

    with cluster.session():
        table = run_disturbance(cfg, out, progress_ctx=lambda label, goal: flight_progress(label[:28], goal),
                                workers=workers, ray=ray)
    width = max(len(r["label"]) for r in table["results"])
    for r in table["results"]:
        rec = ", ".join("-" if d["recovery_s"] is None else f"{d['recovery_s']:.1f}s" for d in r["disturbances"])
        ended = "completed" if r.get("completed") else f"not completed ({r['end_reason']})"
        print(f"{r['label']:<{width}}  recovery {rec:<22} max deviation {r['max_deviation_m']} m, {ended}, "
              f"{r['collisions']} collisions")
    print(f"wrote {out / 'disturbance.png'} and {out / 'disturbance.json'}")


@experiment_app.command("long")
def long_flight(
    out: Path = typer.Option(Path("runs/long"), help="Run folder."),
    seed: Optional[int] = typer.Option(None, help="World seed (default: test world #900, 20000000900, held out "
                                                  "from training; trailnav.splits)."),
    distance: float = typer.Option(1000.0, help="Trail length in metres."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights (default: the shipped model)."),
    backend: str = typer.Option("openvino-bf16", help="Inference backend."),
    video: bool = typer.Option(True, help="Write the onboard video."),
    calib: Optional[Path] = typer.Option(None, help="openvino-int8: a folder of frames to quantize on (once)."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    latency: Optional[float] = typer.Option(None, help="TrailNet's compute latency in ms, fixed (e.g. 80; a fixed "
                                                       "one makes the flight repeatable); default: this "
                                                       "machine's measured compute times."),
):
    """The paper's longest flight: a 1 km zigzag over hilly terrain."""
    from ..flight.command import prepare_flight_folder, resolve_model
    from ..flight.compute import LatencyConfig
    from ..flight.experiments import LONG_K
    from ..flight.progress import flight_progress
    from ..flight.simflight import FlightConfig, SimFlight
    from ..splits import world_seed

    seed = world_seed("test", LONG_K) if seed is None else seed
    model_path, _ = resolve_model(model, backend)
    cfg = FlightConfig(seed=seed, trail="long", distance_m=distance, backend=backend, model=model_path, video=video,
                       calib=str(calib) if calib is not None else None, latency=LatencyConfig(trailnet_ms=latency))
    cfg.validate()  # before the progress bar
    prepare_flight_folder(out)  # a finished flight there is refused, a killed one's leftovers moved aside
    label = f"{distance / 1000:g} km trail" if distance >= 1000 else f"{distance:g} m trail"
    with flight_progress(label, distance, enabled=not json_out) as cb:
        summary = SimFlight(cfg, out, progress=cb).run()
    _report(summary, out, json_out)


def _report(summary: dict, out: Path, json_out: bool) -> None:
    if json_out:
        _print_json({k: v for k, v in summary.items() if k not in ("modules", "override_events",
                                                                    "collision_events")})
        return
    from ..flight.experiments import flight_at_100pct, flight_passed, seed_name

    keys = ("distance_m", "completed", "collisions", "autonomy_pct", "overrides", "mean_speed_mps",
            "mean_abs_lateral_m", "max_abs_lateral_m", "realtime_factor", "end_reason")
    if summary.get("seed") is not None:
        print(f"{'world':>20}: seed {summary['seed']} ({seed_name(summary['seed'])})")
    for k in keys:
        print(f"{k:>20}: {summary.get(k)}")
    print(f"{'passed':>20}: {flight_passed(summary)} (completed, no collision)"
          f"{'; at 100 % autonomy' if flight_at_100pct(summary) else ''}")
    print(f"run folder: {out}")


@experiment_app.command("table1")
def table1(
    out: Path = typer.Option(Path("runs/table1"), help="Output folder (table1.json, table1.md); a rerun continues."),
    budget: int = typer.Option(60, help="Training steps per stage and network (tiny on a laptop; thousands on a GPU)."),
    arch: list[str] = typer.Option([], help="Networks (repeatable); default: giusti, resnet18, mini-alexnet, "
                                            "squeezenet, trailnet."),
    net: list[str] = typer.Option([], help="ARCH=WEIGHTS: use these weights instead of training (repeatable), "
                                           "e.g. trailnet=models/trailnet.safetensors."),
    lr: list[str] = typer.Option([], help="ARCH=LR: that network's learning rate (repeatable); default: "
                                          "trailnav train's."),
    data: list[Path] = typer.Option([], help="Training folders (IDSIA rig and lateral rig); default: generated."),
    heldout: list[Path] = typer.Option([], help="Held-out folders; default: generated from test worlds."),
    trails: int = typer.Option(4, help="Generated training trails per rig."),
    frames: int = typer.Option(60, help="Rig poses per generated trail."),
    distance: float = typer.Option(250.0, help="Length of the held-out zigzag for the autonomy flights."),
    flights: int = typer.Option(3, help="Autonomy flights per network, on held-out zigzags: test worlds #1, #2, "
                                        "... (seeds 20000000001, ...; trailnav.splits)."),
    backend: list[str] = typer.Option([], help="Backends to time (default: all)."),
    skip: list[str] = typer.Option([], help="Leave out: runtime, accuracy or autonomy (repeatable)."),
    threads: Optional[int] = typer.Option(None, help="Threads for training and inference."),
    workers: int = FLIGHT_WORKERS,
    ray: Optional[str] = FLIGHT_RAY,
):
    """The paper's Table I on this machine: parameters, run time per frame per backend, held-out accuracy and
    autonomy on held-out 250 m zigzags (--flights seeds), for each network; --budget bounds training."""
    from ..config import parse_named_numbers
    from ..errors import BadInputError
    from ..flight.progress import flight_progress
    from ..flight.table1 import TABLE_I_ARCHS, Table1Config, run_table1

    nets = {}
    for n in net:
        if "=" not in n:
            raise BadInputError(f"--net {n!r}: expected ARCH=WEIGHTS")
        a, p = n.split("=", 1)
        nets[a.strip()] = p.strip()
    lrs = parse_named_numbers(lr, "--lr", "squeezenet=1e-4")
    cfg = Table1Config(archs=tuple(arch) or TABLE_I_ARCHS, budget_steps=budget, nets=nets, lr=lrs,
                       train_data=tuple(str(d) for d in data), heldout_data=tuple(str(d) for d in heldout),
                       train_trails=trails, frames_per_trail=frames, flight_distance_m=distance, flights=flights,
                       skip=tuple(skip), threads=threads)
    if backend:
        cfg.backends = tuple(backend)
    from .. import cluster

    with cluster.session():
        result = run_table1(cfg, out, progress=lambda text: print(f"[table1] {text}", flush=True),
                            progress_ctx=lambda label, goal: flight_progress(label[:28], goal), workers=workers,
                            ray=ray)
    print((out / "table1.md").read_text())
    del result


@experiment_app.command("heldout")
def heldout(
    out: Path = typer.Option(Path("runs/heldout"), help="Output folder (heldout.json, one run folder per seed)."),
    seeds: int = typer.Option(10, help="How many held-out trails."),
    first_seed: Optional[int] = typer.Option(None, help="First world seed (default: test world #1, "
                                                        "20000000001, held out from training; trailnav.splits)."),
    distance: float = typer.Option(250.0, help="Metres per flight."),
    trail: str = typer.Option("zigzag", help="straight, zigzag or long."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights (default: the shipped model)."),
    backend: str = typer.Option("openvino-bf16", help="Inference backend (or oracle)."),
    threads: Optional[int] = typer.Option(None, help="Inference threads."),
    calib: Optional[Path] = typer.Option(None, help="openvino-int8: a folder of frames to quantize on (once)."),
    latency: Optional[float] = typer.Option(None, help="TrailNet's compute latency in ms, fixed (e.g. 80; a fixed "
                                                       "one makes the flight repeatable); default: this "
                                                       "machine's measured compute times."),
    workers: int = typer.Option(1, help="Local processes flying at once (fix --latency: a measured one "
                                        "measures flights sharing the cores)."),
    ray: Optional[str] = FLIGHT_RAY,
):
    """Autonomy over several held-out trails (the target: 100 % on at least 10 zigzags of 250 m)."""
    from .. import cluster
    from ..flight.command import resolve_model
    from ..flight.experiments import counts_text, held_out_seeds, run_heldout
    from ..flight.progress import flight_progress

    model_path, _ = resolve_model(model, backend)
    picked = held_out_seeds(seeds) if first_seed is None else held_out_seeds(seeds, first_seed)
    with cluster.session():
        table = run_heldout(out, seeds=picked, distance_m=distance, trail=trail, backend=backend, model=model_path,
                            threads=threads, calib=str(calib) if calib is not None else None, latency_ms=latency,
                            progress_ctx=lambda label, goal: flight_progress(label, goal), workers=workers,
                            ray=ray)
    for r in table["rows"]:
        print(f"seed {r['seed']} ({r['world']}): autonomy {r['autonomy_pct']}% ({r['overrides']} overrides), "
              f"{r['distance_m']} m, {'completed' if r['completed'] else 'not completed'}, {r['collisions']} "
              f"collisions, {r['end_reason']}{'' if r['at_100pct'] else '  [not a pass]'}")
    print(f"mean autonomy {table['mean_autonomy_pct']}%, {counts_text(table)}; wrote {out / 'heldout.json'}")
