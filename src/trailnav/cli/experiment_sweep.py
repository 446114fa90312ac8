"""`trailnav experiment sweep`: autonomy over N held-out worlds x models x settings (flight.sweep), locally or on
Ray."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import experiment_app


@experiment_app.command("sweep")
def sweep(
    out: Path = typer.Option(Path("runs/sweep"), help="Output folder (sweep.csv, settings.csv, sweep.md/.png, a run "
                                                      "folder per flight); a rerun flies only what is missing."),
    worlds: int = typer.Option(10, help="Held-out worlds every setting flies."),
    first_world: int = typer.Option(1, help="The first world's number in its split (test #1: the held-out "
                                            "zigzags of experiment heldout and table1)."),
    split: str = typer.Option("test", help="The worlds' split: test to report, val to choose settings."),
    trail: str = typer.Option("zigzag", help="straight, zigzag or long."),
    distance: float = typer.Option(250.0, help="Metres per flight."),
    model: list[Path] = typer.Option([], help="TrailNet weights (repeatable: each is a setting); default: the "
                                              "shipped model."),
    backend: list[str] = typer.Option([], help="Inference backends (repeatable); default: openvino-bf16."),
    vary: list[str] = typer.Option([], help="FIELD=V1,V2,...: a FlightConfig field the grid varies (repeatable), "
                                            "e.g. latency.trailnet_ms=0,80,160 or beta2_deg=0,10."),
    set_: list[str] = typer.Option([], "--set", help="FIELD=VALUE for every flight (repeatable)."),
    latency: float = typer.Option(80.0, help="TrailNet's compute latency in ms, fixed, unless --vary sets it (a "
                                             "fixed one makes a flight the same on any machine)."),
    threads: int = typer.Option(1, help="Inference threads per flight (one core each, as a worker gets)."),
    workers: int = typer.Option(1, help="Local processes flying at once."),
    ray: Optional[str] = typer.Option(None, "--ray", help="Fly on Ray, a task per flight: local (a Ray instance "
                                                          "for this run), auto (this machine's cluster) or a "
                                                          "cluster address; OUT must be on a shared filesystem."),
    json_out: bool = typer.Option(False, "--json", help="Print the per-setting table as JSON."),
):
    """Autonomy with the honest metric (completed, no collision, 100 % autonomy; compute latency simulated) over
    many held-out worlds, for every combination of --model, --backend and --vary values: a table per flight and
    per setting (passes with a 95 % interval, autonomy mean / p10 / median) and a plot."""
    from .. import cluster
    from ..flight.progress import flight_progress
    from ..flight.sweep import SweepConfig, markdown, run_sweep

    cfg = SweepConfig(worlds=worlds, first_world=first_world, split=split, trail=trail, distance_m=distance,
                      models=tuple(str(m) for m in model), backends=tuple(backend) or ("openvino-bf16",),
                      vary=tuple(vary), fixed=tuple(set_), latency_ms=latency, threads=threads)
    with cluster.session():
        table = run_sweep(cfg, out, workers=workers, ray=ray, progress=not json_out,
                          progress_ctx=None if json_out else (lambda label, goal: flight_progress(label, goal)))
    if json_out:
        print(json.dumps(table["settings"], indent=2))
        return
    print(markdown(table), end="")
    print(f"wrote {out / 'sweep.csv'}, settings.csv, sweep.md and sweep.png")
