"""`trailnav log ...`: flight logs in MCAP (logic in trailnav.flight.mcaplog)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import log_app


@log_app.command("info")
def info_cmd(path: Path = typer.Argument(..., help="an MCAP flight log (e.g. runs/demo/flight.mcap)")):
    """One JSON object: whether the log was closed, its time span and messages per topic (with schema)."""
    from ..flight.mcaplog import log_info

    info = log_info(path)
    typer.echo(json.dumps(info, indent=1))
    if not info["closed"]:
        typer.echo(f"note: {path} was not closed (its writer was killed); Foxglove may not open it: "
                   f"`trailnav log recover {path}`", err=True)


@log_app.command("recover")
def recover_cmd(
    path: Path = typer.Argument(..., help="an MCAP log whose writer was killed (no summary section)"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="where to write (default NAME.recovered.mcap "
                                                                 "beside it; the original is kept)"),
):
    """Rewrite every whole message of an unfinished MCAP log (a flight killed by SIGKILL, a crash or a power
    cut) as a closed file that Foxglove and the `mcap` tools open; about the last second is lost."""
    from ..flight.mcaplog import recover_log

    info = recover_log(path, out)
    span = f", {info['duration_s']:.1f} s" if info["duration_s"] is not None else ""
    typer.echo(f"wrote {info['path']}: {info['messages']} messages on {len(info['topics'])} topics{span}")
