"""`trailnav model compare`: candidates against a baseline on the choice sets, as the ship rules run it."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from ._app import model_app


@model_app.command("compare")
def compare(
    model: list[str] = typer.Option(..., "--model", help="NAME=WEIGHTS, or NAME=WEIGHTS+WEIGHTS+... for the "
                                                         "uniform average of several files (repeatable)."),
    baseline: Optional[str] = typer.Option(None, help="The variant the others are tested against, NAME or "
                                                      "NAME+mirror (default: the first model's first variant)."),
    data_root: Path = typer.Option(Path("data/sim"), help="Folder holding the sets."),
    vo_set: list[str] = typer.Option([], "--vo-set", help="Orientation set(s) under --data-root (repeatable; "
                                                         "default choice2_idsia, diag_zz_h4_idsia; '' skips "
                                                         "the head)."),
    lo_set: list[str] = typer.Option([], "--lo-set", help="Lateral set(s) under --data-root (repeatable; default "
                                                         "choice2_lateral, diag_zz_h4_lateral; '' skips the "
                                                         "head)."),
    mirror: str = typer.Option("auto", help="auto: each model as its file says (the shipped model "
                                            "mirror-averaged); on | off: every model mirror-averaged | bare; both: "
                                            "NAME and NAME+mirror of every model."),
    precision: str = typer.Option("bf16", help="bf16 (as the ship rules ran) | 32."),
    logits: Optional[Path] = typer.Option(None, help="Keep (and reuse) each model's logits per set here "
                                                     "(NAME__SET.npz), so a rerun costs nothing."),
    out: Optional[Path] = typer.Option(None, help="Write the result here too (JSON)."),
    threads: int = typer.Option(2, help="Torch threads."),
):
    """Run every model on every frame of the choice sets and its mirror, print each variant's accuracy per set,
    then one JSON object: pooled accuracy per head, an exact McNemar test of every variant against the baseline,
    and on the default sets the ship rule's verdict (ship_by_rule). Never run it on the held-out sets; write the
    rule down (commit) before its numbers (docs/training.md)."""
    import torch

    from ..errors import BadInputError
    from ..learn.compare import DEFAULT_SETS, compare as run_compare, parse_models

    if threads < 1:
        raise BadInputError(f"--threads must be >= 1, got {threads}")
    torch.set_num_threads(threads)
    sets = {"vo": vo_set if vo_set else list(DEFAULT_SETS["vo"]),
            "lo": lo_set if lo_set else list(DEFAULT_SETS["lo"])}
    result = run_compare(parse_models(model), data_root, sets, mirror=mirror, baseline=baseline,
                         precision=precision, logits_dir=logits,
                         log=lambda line: print(line, file=sys.stderr, flush=True))
    text = json.dumps(result, indent=1)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    print(text)
