"""`trailnav experiment obstacles`: the visual odometry's obstacle stop on held-out trails with obstacles
TrailNet cannot see (flight.obstacles_experiment)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..flight.compute import ODOMETRY_LATENCY_MS
from ._app import FLIGHT_RAY, FLIGHT_WORKERS, experiment_app


@experiment_app.command("obstacles")
def obstacles(
    out: Path = typer.Option(Path("runs/obstacles"), help="Output folder (obstacles.json/.md/.png, one run folder "
                                                          "per flight); a rerun flies only what is missing."),
    scenario: list[str] = typer.Option([], "--scenario", help="trunk, branch, crate, vehicle or none; repeatable. "
                                                              "Default: all five."),
    flights: int = typer.Option(10, help="Test worlds per scenario."),
    first_seed: Optional[int] = typer.Option(None, help="First world seed (default: test world #5000)."),
    object_at: float = typer.Option(30.0, "--object-at", help="Where the object lies, metres along the trail."),
    distance: float = typer.Option(60.0, help="Metres a flight without a stop flies."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights (default: the shipped model)."),
    backend: str = typer.Option("openvino-bf16", help="TrailNet's inference backend."),
    latency: str = typer.Option("80", help="TrailNet's latency in ms, or 'measured'."),
    odometry_latency: str = typer.Option(f"{ODOMETRY_LATENCY_MS:g}", "--odometry-latency",
                                         help="The odometry's latency in ms (the 25 Hz the live stack gives it "
                                              "beside every other module on a 2-vCPU Zen 5), or 'measured'."),
    workers: int = FLIGHT_WORKERS,
    ray: Optional[str] = FLIGHT_RAY,
):
    """Fly held-out zigzags with a fallen trunk, a low branch, stacked crates or a parked vehicle on the trail, or
    nothing: did the odometry's obstacle stop hold the drone in front of it, how far away, did it touch it, and
    did it stop where there was nothing."""
    from .. import cluster
    from ..flight.command import parse_latency_option, resolve_model
    from ..flight.obstacles_experiment import SCENARIOS, ObstaclesConfig, markdown, run_obstacles
    from ..flight.progress import flight_progress

    latency_ms = parse_latency_option(latency)
    odometry_ms = parse_latency_option(odometry_latency, "--odometry-latency")
    model_path, _ = resolve_model(model, backend)
    kw = {} if first_seed is None else {"first_seed": first_seed}
    cfg = ObstaclesConfig(scenarios=tuple(scenario) or tuple(SCENARIOS), flights=flights, object_at_m=object_at,
                          distance_m=distance, backend=backend, model=model_path, latency_ms=latency_ms,
                          odometry_latency_ms=odometry_ms, **kw)
    cfg.validate()
    with cluster.session():
        table = run_obstacles(cfg, out, progress_ctx=lambda label, goal: flight_progress(label[:28], goal),
                              workers=workers, ray=ray)
    print(markdown(table), end="")
    print(f"wrote {out / 'obstacles.md'}, obstacles.json and obstacles.png")
