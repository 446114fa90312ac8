"""`trailnav odometry-video`: the visual odometry on a video file (deploy.odometry_video)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import app


@app.command("odometry-video")
def odometry_video_cmd(
    video: Path = typer.Argument(..., help="A video file (your trail footage)."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for trajectory.csv, depth.mp4, trajectory.png, "
                                                      "summary.json."),
    hfov: float = typer.Option(65.0, "--hfov", help="The camera's horizontal field of view in degrees."),
    every: int = typer.Option(1, help="Use every Nth frame."),
    max_frames: Optional[int] = typer.Option(None, help="Stop after this many frames."),
    overlay: bool = typer.Option(True, "--overlay/--no-overlay", help="Write depth.mp4."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as one JSON line."),
):
    """Run the visual odometry on a video: the camera's trajectory (odometry units: a video has no vehicle poses
    for metric scale) and the tracked points coloured by relative depth, so you see what it makes of your trail."""
    from ..deploy.odometry_video import odometry_video

    summary = odometry_video(video, out, hfov_deg=hfov, every=every, max_frames=max_frames, overlay=overlay,
                             progress=not json_out)
    if json_out:
        typer.echo(json.dumps(summary))
        return
    typer.echo(f"{summary['frames']} frames, {summary['tracking_pct']} % tracked, {summary['reinits']} "
               f"re-initialisations, {summary['ms_p50']} ms a frame (p50); wrote {out}: "
               f"{', '.join(summary['files'])}")
