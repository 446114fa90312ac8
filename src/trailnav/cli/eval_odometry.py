"""`trailnav eval-odometry`: the visual odometry, its metric scale and its obstacles against the simulator's
ground truth on held-out trails (flight.odometry_eval)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import app


@app.command("eval-odometry")
def eval_odometry_cmd(
    out: Path = typer.Option(Path("runs/eval-odometry"), help="Output folder: odometry.json, odometry.md, "
                                                              "scale.png."),
    trails: int = typer.Option(10, help="Held-out trails (test worlds #4000, #4001, ...)."),
    first_seed: Optional[int] = typer.Option(None, help="First world seed (default: test world #4000; "
                                                        "validation worlds are allowed too)."),
    distance: float = typer.Option(250.0, help="Metres flown per trail."),
    backend: str = typer.Option("oracle", help="Who steers: oracle (the ground-truth trail controller) or a "
                                               "TrailNet backend (then --model, default the shipped one)."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights when --backend is a network."),
    obstacle_m: float = typer.Option(3.0, "--obstacle-m", help="Score 'an obstacle within this many metres in "
                                                               "the corridor'."),
    as_json: bool = typer.Option(False, "--json", help="print the aggregate as one JSON line"),
):
    """Fly held-out trails with the odometry on and score it against ground truth: ATE after similarity
    alignment, relative pose error and scale drift per 10 m, online metric scale over time, depth AbsRel / RMSE /
    share within 25 %, and the precision and recall of its obstacles."""
    from ..flight.command import resolve_model
    from ..flight.odometry_eval import FIRST_SEED, OdometryEvalConfig, run_odometry_eval
    from ..flight.progress import flight_progress

    model_path = None
    if backend != "oracle":
        model_path, _ = resolve_model(model, backend)
    cfg = OdometryEvalConfig(trails=trails, first_seed=FIRST_SEED if first_seed is None else first_seed,
                             distance_m=distance, backend=backend, model=model_path, obstacle_m=obstacle_m)
    cfg.validate()
    result = run_odometry_eval(cfg, out, progress_ctx=None if as_json else
                               (lambda label, goal: flight_progress(label[:28], goal)))
    if as_json:
        typer.echo(json.dumps(result["aggregate"]))
        return
    print((out / "odometry.md").read_text(), end="")
    print(f"wrote {out / 'odometry.json'}, odometry.md and scale.png")
