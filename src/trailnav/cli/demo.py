"""`trailnav demo`: the most complete thing that runs end to end (for now: TrailNet on real photos)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from ._app import app


@app.command()
def demo(
    photos: bool = typer.Option(True, "--photos/--no-photos",
                                help="TrailNet on redtail's real test photos (the current demo)."),
    photos_dir: Path = typer.Option(None, "--photos-dir",
                                    help="Folder of photos (default ../shared/realdata/redtail_tests, "
                                         "or $TRAILNAV_REALDATA/redtail_tests)."),
    model: Path = typer.Option(None, "--model", "-m", help="Weights. Default: the shipped model if present."),
    out: Path = typer.Option(Path("runs/demo"), "--out", "-o", help="Output folder."),
    backend: str = typer.Option("torch-fp32", "--backend", "-b", help="Inference backend."),
):
    """Run TrailNet on real trail photos; write runs/demo/photos.png (probability bars) and predictions.json."""
    from ..deploy.photo_demo import run_photo_demo

    if not photos:
        print("nothing to do: the flight demo does not exist yet (use --photos)", file=sys.stderr)
        raise typer.Exit(2)
    res = run_photo_demo(photos_dir, out, model, backend, warn=lambda m: print(m, file=sys.stderr))
    for row in res["predictions"]:
        vo, lo = row["vo"], row["lo"] or [float("nan")] * 3
        print(f"{Path(row['image']).name:12s} vo L {vo[0]:.3f} C {vo[1]:.3f} R {vo[2]:.3f} | "
              f"lo L {lo[0]:.3f} C {lo[1]:.3f} R {lo[2]:.3f}")
    print(f"wrote {res['image']} and {res['json']}")
