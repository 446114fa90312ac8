"""`trailnav experiment corners`: one corner of a long world flown from several starts on its approach."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import experiment_app


@experiment_app.command("corners")
def corners(
    model: list[str] = typer.Option(..., "--model", help="NAME=WEIGHTS (repeatable); NAME=oracle flies the "
                                                         "ground-truth controller."),
    corner: list[str] = typer.Option(..., "--corner", help="SEED:S_M, a 1 km world and the arc length of its "
                                                           "corner (repeatable), e.g. 10000000900:889 (validation world #900's "
                                                           "tightest corner: trials that choose between "
                                                           "candidates fly validation worlds)."),
    starts: int = typer.Option(6, help="Trials per corner and model, their starts evenly spaced from 45 to 20 m "
                                       "before the corner."),
    backend: str = typer.Option("openvino-bf16", help="The networks' inference backend."),
    calib: Optional[Path] = typer.Option(None, help="openvino-int8: a folder of frames to quantize on."),
    out: Optional[Path] = typer.Option(None, help="Write every trial and the table here (JSON)."),
):
    """Fly each corner from --starts starts on its approach, in the 1 km flight's own world, and count the
    trials that need no safety-pilot override (about a minute per trial). Prints one JSON line per trial, then
    the table of passes: a real difference at a corner, told from the luck of one flight (docs/flight.md)."""
    from ..errors import BadInputError
    from ..flight.corners import corner_trials, parse_corner

    models = {}
    for text in model:
        name, sep, path = text.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise BadInputError(f"--model {text!r}: expected NAME=WEIGHTS or NAME=oracle")
        path = path.strip()
        if path != "oracle" and not Path(path).is_file():
            raise BadInputError(f"--model {text!r}: no such file {path}")
        models[name.strip()] = None if path == "oracle" else path
    result = corner_trials(models, [parse_corner(c) for c in corner], starts, backend,
                           str(calib) if calib is not None else None,
                           on_trial=lambda row: print(json.dumps(row), flush=True))
    print(json.dumps({"table": result["table"]}))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1) + "\n")
