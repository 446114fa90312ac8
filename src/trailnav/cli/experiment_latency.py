"""`trailnav experiment latency`: autonomy against TrailNet's compute latency (flight.latency_experiment)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ._app import experiment_app


@experiment_app.command("latency")
def latency(
    out: Path = typer.Option(Path("runs/latency"), help="Output folder (latency.json/.csv/.md/.png, one run folder "
                                                        "per flight); a rerun flies only what is missing."),
    latency_ms: list[str] = typer.Option([], "--latency", help="A TrailNet latency in ms, or 'measured' (this "
                                                                "machine's compute times); repeatable. Default: "
                                                                "0, 11, 30, 80, 150."),
    flights: int = typer.Option(3, help="Test worlds per latency."),
    first_seed: Optional[int] = typer.Option(None, help="First world seed (default: test world #1)."),
    distance: float = typer.Option(250.0, help="Trail length in metres."),
    trail: str = typer.Option("zigzag", help="zigzag (the paper's held-out trails) or long (the hilly 1 km "
                                             "kind; e.g. --trail long --distance 1000 --first-seed 20000000900)."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights (default: the shipped model)."),
    backend: str = typer.Option("openvino-bf16", help="Inference backend."),
    threads: Optional[int] = typer.Option(None, help="Inference threads."),
):
    """Fly the same network over the same test zigzags once per latency: each estimate reaches the pilot that
    long after its frame was taken (the network works on one frame at a time). Tells what CPU a drone needs."""
    from ..flight.command import resolve_model
    from ..flight.latency_experiment import LatencyExperimentConfig, markdown, parse_latencies, run_latency
    from ..flight.progress import flight_progress
    from ..flight.simflight import HELD_OUT_SEED_BASE

    model_path, _ = resolve_model(model, backend)
    cfg = LatencyExperimentConfig(latencies=parse_latencies(latency_ms), flights=flights,
                                  first_seed=HELD_OUT_SEED_BASE + 1 if first_seed is None else first_seed,
                                  distance_m=distance, trail=trail, backend=backend, model=model_path, threads=threads)
    cfg.validate()  # before the first progress bar
    table = run_latency(cfg, out, progress_ctx=lambda label, goal: flight_progress(label[:28], goal))
    print(markdown(table), end="")
    print(f"wrote {out / 'latency.md'}, latency.json, latency.csv and latency.png")
