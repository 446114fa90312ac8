"""`trailnav data ...`: look at training data (logic in trailnav.learn)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import data_app


@data_app.command("augment-preview")
def augment_preview_cmd(
    data: Path = typer.Argument(..., help="dataset folder (any layout trailnav train reads)"),
    out: Path = typer.Option(Path("augment-preview.png"), "--out", help="PNG grid to write"),
    n: int = typer.Option(6, help="source frames (rows, 1-64)"),
    per_image: int = typer.Option(5, help="augmented versions per frame (columns after the original, 1-16)"),
    preset: str = typer.Option("paper", help="augmentation preset, e.g. paper | photometric | none "
                                             "(an unknown name lists them all)"),
    seed: int = typer.Option(0),
):
    """A grid: each row one frame (original first) and augmented copies, captioned with labels and parameters."""
    from ..learn.preview import augment_preview

    path = augment_preview(data, out, n=n, per_image=per_image, preset=preset, seed=seed)
    typer.echo(f"wrote {path}")


@data_app.command("inspect")
def inspect_cmd(
    data: Path = typer.Argument(..., help="dataset folder"),
    balance: str = typer.Option("none", help="show counts after undersample | oversample | none"),
):
    """Counts per trail, rig and class (what `trailnav train` would use), as JSON."""
    from ..learn import datasets as D

    samples = D.balance(D.scan(data), balance)
    typer.echo(json.dumps(D.summary(samples), indent=1))
