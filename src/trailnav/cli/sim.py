"""`trailnav sim dataset | preview | bench | world`: the forest-trail simulator's commands."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import sim_app


def _world_config(preset: str, length: Optional[float], overrides: list[str]):
    from ..config import override
    from ..sim.world import WorldConfig

    cfg = WorldConfig.preset(preset)
    if length is not None:
        cfg = override(cfg, {"length_m": float(length)})
    return override(cfg, overrides or []).validate()


@sim_app.command("dataset")
def dataset(
    out: Path = typer.Option(..., help="Output folder (created; an unfinished one is resumed)."),
    rig: str = typer.Option("idsia", help="idsia (lc/sc/rc views), lateral (1 m bar), nine (both) or detect "
                                          "(people, animals, vehicles; COCO boxes in DIR/annotations.json)."),
    trails: int = typer.Option(1, help="Number of trails (folders 001..NNN)."),
    seed: int = typer.Option(0, help="Dataset seed; trail i uses world seed BASES[split] + SeedSequence((seed, i))."),
    split: str = typer.Option("train", help="Which worlds: train (training data), val (choosing between "
                                            "candidates) or test (measuring a released model once); the three "
                                            "never share a world (trailnav.splits, docs/training.md)."),
    frames_per_trail: int = typer.Option(300, help="Rig poses per trail (each gives one image per camera)."),
    workers: int = typer.Option(0, help="Processes (0 = one per core)."),
    size: str = typer.Option("320x180", help="Image size WxH (loaders resize to 320x180 anyway)."),
    hfov: float = typer.Option(60.0, help="Horizontal field of view of each view, degrees."),
    preset: str = typer.Option("default", help="World preset: default, tiny, paper250, hilly1km, straight, zigzag."),
    set_: list[str] = typer.Option([], "--set", help="World config override key=value (repeatable), e.g. people=2."),
    min_visible: float = typer.Option(0.25, help="--rig detect: an object with a smaller visible share of its "
                                                 "silhouette gets no box (it is listed in ignored_boxes)."),
    empty_fraction: float = typer.Option(0.15, help="--rig detect: share of frames aimed where no object is."),
    quiet: bool = typer.Option(False, help="No progress bar."),
    ray: Optional[str] = typer.Option(None, "--ray", help="Render on Ray, a task per trail: local (a Ray "
                                                          "instance on this machine), auto (the cluster this "
                                                          "machine is in) or a cluster address; docs/scale.md."),
):
    """Render a labelled rig dataset in the IDSIA-compatible layout (see docs/simulator.md)."""
    from ..config import override
    from ..sim.camera import parse_size
    from ..sim.dataset import DatasetConfig, write_dataset
    from ..sim.world import WorldConfig

    w, h = parse_size(size)
    overrides = dict(override(WorldConfig(), set_).__dict__) if set_ else {}
    keys = [a.split("=", 1)[0].strip() for a in set_]
    cfg = DatasetConfig(rig=rig, trails=trails, seed=seed, split=split, frames_per_trail=frames_per_trail,
                        width=w, height=h,
                        hfov_deg=hfov, world_preset=preset,
                        world_overrides={k: overrides[k] for k in keys}, detect_min_visible=min_visible,
                        detect_empty_fraction=empty_fraction).validate()
    from .. import cluster

    with cluster.session():
        summary = write_dataset(out, cfg, workers=workers, progress=not quiet, ray=ray)
    keys = ("rig", "seed", "split", "trails_done", "images", "coco", "last_run_s")
    print(json.dumps({k: summary[k] for k in keys if k in summary}))


@sim_app.command("preview")
def preview(
    seed: int = typer.Option(0, help="World seed."),
    out: Path = typer.Option(Path("sim_preview.png"), help="PNG to write."),
    preset: str = typer.Option("default", help="World preset: default, tiny, paper250, hilly1km, straight, zigzag."),
    length: Optional[float] = typer.Option(None, help="Trail length in metres (overrides the preset)."),
    frames: int = typer.Option(6, help="Number of frames along the trail (1-48)."),
    size: str = typer.Option("320x180", help="Frame size WxH."),
    set_: list[str] = typer.Option([], "--set", help="World config override key=value (repeatable), e.g. people=2."),
):
    """Frames along the trail plus a top-down map, in one PNG."""
    from ..sim.camera import parse_size
    from ..sim.preview import write_preview

    cfg = _world_config(preset, length, set_)
    path = write_preview(seed, out, cfg, frames=frames, size=parse_size(size))
    print(path)


@sim_app.command("bench")
def bench(
    json_out: bool = typer.Option(False, "--json", help="Print one JSON line."),
    seed: int = typer.Option(0, help="World seed."),
    frames: int = typer.Option(60, help="Frames per measurement."),
    threads: int = typer.Option(1, help="llvmpipe threads (1 = one core, the issue's target; 0 = all)."),
):
    """Rendering frame rates and physics steps per second."""
    from ..errors import BadInputError
    from ..sim.bench import run_bench

    if frames < 5:
        raise BadInputError(f"--frames must be at least 5 (fewer do not give a frame rate), got {frames}")
    res = run_bench(seed=seed, frames=frames, threads=threads or None)
    if json_out:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:22s} {v}")


@sim_app.command("world")
def world_info(
    seed: int = typer.Option(0, help="World seed."),
    preset: str = typer.Option("default", help="World preset."),
    length: Optional[float] = typer.Option(None, help="Trail length in metres."),
    set_: list[str] = typer.Option([], "--set", help="World config override key=value (repeatable)."),
):
    """Print a JSON summary of a generated world (trail, objects by class)."""
    from collections import Counter

    from ..config import to_dict
    from ..sim.world import generate_world

    w = generate_world(seed, _world_config(preset, length, set_))
    print(json.dumps({"seed": seed, "length_m": round(w.trail.length, 2), "config": to_dict(w.config),
                      "surface": w.look.surface, "objects": dict(Counter(o.cls for o in w.objects))}))
