"""`trailnav train-detector` and `trailnav eval-detector`: an object detector on COCO folders (logic in
trailnav.learn.detector_train and trailnav.learn.detector_eval)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Optional

import typer

from ._app import app
from .train import _split_paths


@app.command("train-detector")
def train_detector_cmd(
    data: list[str] = typer.Option(..., "--data", help="COCO folder(s) (`trailnav sim dataset --rig detect`, or "
                                                       "your labelled photos); repeat or comma-separate"),
    out: Path = typer.Option(..., "--out", help="run folder (checkpoints, metrics, config, model.safetensors)"),
    val_data: list[str] = typer.Option([], "--val-data", help="validation COCO folder(s): loss and AP every epoch"),
    arch: Optional[str] = typer.Option(None, help="detector network: yolo-small | yolo-redtail (default "
                                                  "yolo-small; with --resume: the run's)"),
    init: Optional[Path] = typer.Option(None, help="start from these detector weights (.safetensors)"),
    class_map: list[str] = typer.Option([], "--map", help="NAME=VOC_NAME renames a category (NAME=- drops it)"),
    epochs: int = typer.Option(50),
    batch_size: int = typer.Option(16),
    lr: float = typer.Option(1e-3),
    weight_decay: float = typer.Option(5e-4),
    optimizer: Optional[str] = typer.Option(None, help="adamw | sgd (default adamw; with --resume: the run's)"),
    warmup_steps: int = typer.Option(100),
    coord_scale: float = typer.Option(5.0, help="YOLO loss weight of the box coordinates (redtail's 5)"),
    noobj_scale: float = typer.Option(0.5, help="YOLO loss weight of confidences where there is no object (0.5)"),
    hflip: bool = typer.Option(True, "--hflip/--no-hflip", help="random horizontal flips (boxes mirrored)"),
    jitter: float = typer.Option(0.3, help="colour jitter: brightness, contrast, saturation x [1-j, 1+j]; 0 off"),
    zoom: float = typer.Option(0.2, help="random scale in [1/(1+z), 1+z] and shift up to z/2 of the frame; 0 off"),
    precision: str = typer.Option("auto", help="auto | bf16-mixed | 32-true | 16-mixed (GPU)"),
    accelerator: str = typer.Option("auto", help="auto | cpu | gpu"),
    devices: str = typer.Option("auto", help="number of devices or 'auto'"),
    num_nodes: int = typer.Option(1, help="machines (Lightning's multi-node DDP; docs/scale.md)"),
    strategy: str = typer.Option("auto", help="auto | ddp | ..."),
    workers: int = typer.Option(2, help="DataLoader worker processes"),
    max_steps: int = typer.Option(-1, help="stop after this many optimiser steps (-1: epochs decide)"),
    max_minutes: Optional[float] = typer.Option(None, help="wall-clock budget in minutes"),
    limit_train_batches: float = typer.Option(1.0, help="fraction (<=1) or number (>1) of batches per epoch"),
    limit_val_batches: float = typer.Option(1.0, help="the same for each validation pass"),
    checkpoint_every: int = typer.Option(100, help="also checkpoint every N steps"),
    log_every: int = typer.Option(10, help="log the training metrics every N steps"),
    seed: int = typer.Option(0),
    resume: bool = typer.Option(False, "--resume", help="continue RUN_DIR from checkpoints/last.ckpt"),
    threads: Optional[int] = typer.Option(None, help="torch CPU threads"),
    no_progress: bool = typer.Option(False, "--no-progress", help="no progress bar (logs only)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON line: the run folder, weights, summary"),
):
    """Train an object detector (YOLO loss) on COCO folders; writes a run folder like `trailnav train`, whose
    model.safetensors `trailnav detect` and `trailnav eval-detector` read."""
    from ..learn.detector_train import DetectorTrainConfig, train_detector
    from ..learn.train import resumed_settings

    given = {k: v for k, v in {"arch": arch, "optimizer": optimizer}.items() if v is not None}
    fixed = {**(resumed_settings(out) if resume else {}), **given}
    ltb, lvb = (int(v) if math.isfinite(v) and v > 1 and v.is_integer() else v
                for v in (limit_train_batches, limit_val_batches))
    cfg = DetectorTrainConfig(**fixed, data=_split_paths(data), val_data=_split_paths(val_data), out=str(out),
                              init=str(init) if init else None, class_map=tuple(class_map), epochs=epochs,
                              batch_size=batch_size, lr=lr, weight_decay=weight_decay, warmup_steps=warmup_steps,
                              coord_scale=coord_scale, noobj_scale=noobj_scale, hflip=hflip, jitter=jitter, zoom=zoom,
                              precision=precision, accelerator=accelerator, devices=devices, num_nodes=num_nodes,
                              strategy=strategy, workers=workers,
                              max_steps=max_steps, max_minutes=max_minutes, limit_train_batches=ltb,
                              limit_val_batches=lvb, checkpoint_every_steps=checkpoint_every,
                              log_every_steps=log_every, seed=seed, resume=resume, threads=threads)
    run = train_detector(cfg, progress=not (no_progress or as_json))
    if os.environ.get("LOCAL_RANK", "0") != "0" or os.environ.get("NODE_RANK", "0") != "0":
        return
    if as_json:
        summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").is_file() else {}
        typer.echo(json.dumps({"run": str(run), "weights": str(run / "model.safetensors"), **summary}))
    else:
        typer.echo(f"run folder: {run}  (weights: {run / 'model.safetensors'})")


@app.command("eval-detector")
def eval_detector_cmd(
    data: list[str] = typer.Option(..., "--data", help="COCO folder(s) with ground truth (held-out worlds: "
                                                       "`trailnav sim dataset --rig detect --split test`)"),
    model: Optional[Path] = typer.Option(None, "--model", "-m", help="detector weights (.safetensors); default: "
                                                                     "models/detector.safetensors or env "
                                                                     "TRAILNAV_DETECTOR"),
    backend: str = typer.Option("torch-fp32", "--backend", "-b", help="torch-fp32, torch-bf16, onnxruntime-fp32, "
                                                                      "openvino-bf16, openvino-int8"),
    calib: Optional[Path] = typer.Option(None, "--calib", help="frames to calibrate openvino-int8 on (not the "
                                                               "evaluation data)"),
    class_map: list[str] = typer.Option([], "--map", help="NAME=VOC_NAME renames a category (NAME=- drops it)"),
    threshold: float = typer.Option(0.005, help="lowest detection score kept (low: the whole PR curve)"),
    nms: str = typer.Option("standard", help="standard (per class, by score) | redtail | none"),
    iou: float = typer.Option(0.5, help="NMS IoU threshold"),
    batch_size: int = typer.Option(16),
    plot: Optional[Path] = typer.Option(None, "--plot", help="precision-recall plot PNG (default: "
                                                             "runs/eval/pr-<model>.png)"),
    max_distance: Optional[float] = typer.Option(None, "--max-distance", help="score only objects at most this "
                                                 "many metres away (the simulator's distance_m; farther boxes "
                                                 "are ignored regions: neither found nor missed)"),
    pose: Optional[str] = typer.Option(None, "--pose", help="score only the people in this pose (standing | "
                                       "crouching; the simulator's): the others are ignored regions"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON line (without the curves)"),
):
    """COCO metrics of a detector by pycocotools: AP@0.5 per class, mean AP@0.5 over the stop classes (people
    and animals), COCO mAP@[.5:.95]; a precision-recall plot per stop class; the worlds (split) measured on."""
    from ..deploy.backends import create_backend
    from ..deploy.calib_option import check_calib
    from ..deploy.weights import default_detector_path
    from ..errors import BadInputError
    from ..learn.coco import parse_class_map
    from ..learn.detector_eval import describe, evaluate_detector, load_eval_data, pr_plot
    from ..perception.detect import NMS_MODES
    from ..runs import check_output_file

    for name, v in (("--threshold", threshold), ("--iou", iou)):
        if not 0 < v <= 1:
            raise BadInputError(f"{name} must be in (0, 1], got {v}")
    if nms not in NMS_MODES:
        raise BadInputError(f"--nms must be one of {', '.join(NMS_MODES)}, got {nms!r}")
    if batch_size < 1:
        raise BadInputError(f"--batch-size must be >= 1, got {batch_size}")
    if max_distance is not None and not (math.isfinite(max_distance) and max_distance > 0):
        raise BadInputError(f"--max-distance must be > 0 m, got {max_distance}")
    from ..sim.world import PERSON_POSES

    if pose is not None and pose not in PERSON_POSES:
        raise BadInputError(f"--pose must be one of {', '.join(PERSON_POSES)}, got {pose!r}")
    path = model or default_detector_path()
    name = f"{Path(path).resolve().parent.name}-model" if Path(path).stem == "model" else Path(path).stem
    out_plot = plot or Path("runs/eval") / f"pr-{name}{'' if backend == 'torch-fp32' else '-' + backend}.png"
    check_output_file(out_plot, (".png",))
    check_calib(backend, calib)
    images, splits = load_eval_data(list(_split_paths(data)), parse_class_map(class_map), max_distance, pose)
    be = create_backend(backend, path, task="detect", **({"calib": calib} if calib is not None else {}))
    result = evaluate_detector(be, images, splits, threshold=threshold, nms=nms, iou=iou, batch_size=batch_size,
                               progress=not as_json)
    worlds = describe(result["splits"])
    pr_plot(result, out_plot, title=f"{Path(path).name} ({backend}) on {worlds}")
    slim = {k: v for k, v in result.items() if k != "curves"}
    slim.update({"plot": str(out_plot), "model": str(path), "backend": backend, "max_distance_m": max_distance,
                 "pose": pose})
    if as_json:
        typer.echo(json.dumps(slim))
        return
    typer.echo(f"data: {worlds}" + (f", objects within {max_distance:g} m" if max_distance is not None else ""))
    typer.echo(f"mAP@[.5:.95] {result['map']:.4f}  mAP@0.5 {result['map50']:.4f}  stop classes AP@0.5 "
               f"{result['stop_classes_ap50'] if result['stop_classes_ap50'] is not None else '-'}  "
               f"({result['images']} images, {result['detections']} detections)")
    for cls, r in result["per_class"].items():
        typer.echo(f"  {cls:12s} AP@0.5 {r['ap50']:.4f}  AP@[.5:.95] {r['ap']:.4f}  boxes {r['boxes']}  at "
                   f"threshold {result['deployed_threshold']}: recall {r['recall_at_threshold']:.3f} precision "
                   f"{r['precision_at_threshold']:.3f}")
    if result["bad_images"]:
        typer.echo(f"skipped {result['bad_images']} unreadable images")
    typer.echo(f"precision-recall plot: {out_plot}")
