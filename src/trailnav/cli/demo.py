"""`trailnav demo`: the main job end to end on built-in defaults: the shipped TrailNet flies the simulated
quadrotor along a held-out 250 m forest zigzag (`--photos`: TrailNet on real trail photos instead)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from ._app import app


@app.command()
def demo(
    photos: bool = typer.Option(False, "--photos/--flight",
                                help="--photos: TrailNet on redtail's real test photos instead of the flight."),
    distance: float = typer.Option(None, "--distance", help="Flight: metres to fly (default 250)."),
    photos_dir: Path = typer.Option(None, "--photos-dir",
                                    help="Folder of photos (default: redtail's five photos shipped in the "
                                         "package, or $TRAILNAV_REALDATA/redtail_tests when that is set)."),
    model: Path = typer.Option(None, "--model", "-m", help="Weights. Default: the shipped model if present."),
    out: Path = typer.Option(Path("runs/demo"), "--out", "-o", help="Output folder."),
    backend: str = typer.Option(None, "--backend", "-b", help="Inference backend (default: openvino-bf16 for "
                                                            "the flight, torch-fp32 for --photos)."),
):
    """Fly the shipped TrailNet along a held-out 250 m simulated forest zigzag (run folder runs/demo: summary.json,
    topdown.png, onboard.mp4, flight.mcap); --photos runs TrailNet on real trail photos (runs/demo/photos.png)."""
    from ..deploy.photo_demo import run_photo_demo

    if not photos:
        from ..flight.command import demo_flight

        demo_flight(out, backend=backend or "openvino-bf16", model=model, distance=distance,  # the flight's fast one
                    warn=lambda m: print(m, file=sys.stderr))
        return
    res = run_photo_demo(photos_dir, out, model, backend or "torch-fp32", warn=lambda m: print(m, file=sys.stderr))
    for row in res["predictions"]:
        vo, lo = row["vo"], row["lo"] or [float("nan")] * 3
        print(f"{Path(row['image']).name:12s} vo L {vo[0]:.3f} C {vo[1]:.3f} R {vo[2]:.3f} | "
              f"lo L {lo[0]:.3f} C {lo[1]:.3f} R {lo[2]:.3f}")
    print(f"wrote {res['image']} and {res['json']}")
