"""`trailnav train`: one stage of the paper's two-stage transfer learning (logic in trailnav.learn.train)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Optional

import typer

from ._app import app


def _split_paths(values: list[str] | None) -> tuple[str, ...]:
    out: list[str] = []
    for v in values or []:
        out.extend(x for x in v.split(",") if x)
    return tuple(out)


@app.command("train")
def train_cmd(
    stage: Optional[str] = typer.Option(None, help="vo: trunk + orientation head; lo: only the lateral head (rest "
                                                   "frozen); joint: fine-tune all (default vo; with --resume: the "
                                                   "run's)"),
    data: list[str] = typer.Option(..., "--data", help="dataset folder(s); repeat or comma-separate"),
    out: Path = typer.Option(..., "--out", help="run folder (checkpoints, metrics, config, model.safetensors)"),
    arch: Optional[str] = typer.Option(None, help="network (trailnav model list) (default trailnet; with --resume: "
                                                  "the run's)"),
    init: Optional[Path] = typer.Option(None, help="start from these weights (.safetensors), e.g. stage vo's model"),
    val_data: list[str] = typer.Option([], "--val-data", help="validation folder(s), never balanced"),
    epochs: int = typer.Option(10),
    batch_size: int = typer.Option(32),
    lr: float = typer.Option(3e-4),
    weight_decay: float = typer.Option(1e-4),
    optimizer: Optional[str] = typer.Option(None, help="adamw | sgd, momentum 0.9 (default adamw; with --resume: "
                                                       "the run's)"),
    warmup_steps: int = typer.Option(100),
    loss: str = typer.Option("paper", help="loss constants preset: paper | redtail"),
    augment: str = typer.Option("paper", help="augmentation preset, e.g. paper | photometric | none "
                                              "(an unknown name lists them all)"),
    aux_geometry: Optional[float] = typer.Option(None, help="weight of an auxiliary regression of each frame's "
                                                           "lateral offset and yaw error (simulator data; not the "
                                                           "paper's; default 0, off; with --resume: the run's)"),
    balance: str = typer.Option("undersample", help="undersample | oversample | none (per trail and class)"),
    max_items: Optional[int] = typer.Option(None, help="cap on balanced training items (redtail max_train_items)"),
    split: Optional[str] = typer.Option(None, help="trail split preset: paper | redtail (train trails; test for val)"),
    filelist: Optional[Path] = typer.Option(None, help="IDSIA '<path> <label>' list for paths without lc/sc/rc"),
    precision: str = typer.Option("auto", help="auto (bf16-mixed where bf16 is native: AMX CPUs, GPUs; else "
                                                "32-true) | bf16-mixed | 32-true | 16-mixed (GPU)"),
    accelerator: str = typer.Option("auto", help="auto | cpu | gpu"),
    devices: str = typer.Option("auto", help="number of devices or 'auto'"),
    num_nodes: int = typer.Option(1),
    strategy: str = typer.Option("auto", help="auto | ddp | ..."),
    workers: int = typer.Option(2, help="DataLoader worker processes"),
    max_steps: int = typer.Option(-1, help="stop after this many optimiser steps (-1: epochs decide)"),
    max_minutes: Optional[float] = typer.Option(None, help="wall-clock budget in minutes: stop there and write "
                                                           "the weights (the lr schedule still follows --max-steps)"),
    limit_train_batches: float = typer.Option(1.0, help="fraction (<=1) or number (>1) of batches per epoch"),
    limit_val_batches: float = typer.Option(1.0, help="the same for each validation pass"),
    checkpoint_every: int = typer.Option(100, help="also checkpoint every N steps"),
    log_every: int = typer.Option(10, help="log the training metrics (metrics.csv, TensorBoard) every N steps"),
    seed: int = typer.Option(0),
    resume: bool = typer.Option(False, "--resume", help="continue RUN_DIR from checkpoints/last.ckpt"),
    threads: Optional[int] = typer.Option(None, help="torch CPU threads"),
    no_progress: bool = typer.Option(False, "--no-progress", help="no progress bar (logs only)"),
):
    """Train TrailNet (or another network) for one stage; writes a self-describing run folder."""
    from ..learn.train import TrainConfig, resumed_settings, train

    # what the run cannot change comes from its checkpoint on --resume, unless given (then it is checked)
    given = {k: v for k, v in {"stage": stage, "arch": arch, "optimizer": optimizer,
                                "aux_geometry": aux_geometry}.items() if v is not None}
    fixed = {**(resumed_settings(out) if resume else {}), **given}  # the rest: TrainConfig's defaults
    # a batch count as an int (Lightning's convention); anything else is left for the checks to name
    ltb, lvb = (int(v) if math.isfinite(v) and v > 1 and v.is_integer() else v
                for v in (limit_train_batches, limit_val_batches))
    cfg = TrainConfig(**fixed, data=_split_paths(data), val_data=_split_paths(val_data), out=str(out),
                      init=str(init) if init else None, epochs=epochs, batch_size=batch_size, lr=lr,
                      weight_decay=weight_decay, warmup_steps=warmup_steps, loss=loss,
                      augment=augment, balance=balance, max_items=max_items, split=split,
                      filelist=str(filelist) if filelist else None, precision=precision, accelerator=accelerator,
                      devices=devices, num_nodes=num_nodes, strategy=strategy, workers=workers, max_steps=max_steps,
                      max_minutes=max_minutes,
                      limit_train_batches=ltb, limit_val_batches=lvb, checkpoint_every_steps=checkpoint_every,
                      log_every_steps=log_every, seed=seed, resume=resume, threads=threads)
    run = train(cfg, progress=not no_progress)
    if os.environ.get("LOCAL_RANK", "0") != "0" or os.environ.get("NODE_RANK", "0") != "0":
        return  # a DDP worker process: rank 0 reports
    typer.echo(f"run folder: {run}  (weights: {run / 'model.safetensors'})")
