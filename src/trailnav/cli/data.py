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
    data: Path = typer.Argument(..., help="dataset folder, or a COCO detection folder (annotations.json + "
                                          "images/) or COCO JSON file"),
    balance: str = typer.Option("none", help="show counts after undersample | oversample | none"),
    map_: list[str] = typer.Option([], "--map", help="COCO: category NAME=VOC_NAME, or NAME=- to drop it "
                                                     "(repeatable)"),
):
    """Counts per trail, rig and class (what `trailnav train` would use) and the trails per world split (train,
    val, test) or footage (real, video), as JSON. For a COCO detection folder: images and boxes per VOC class,
    images without boxes, boxes clipped to their image, ignore regions and the split of a simulated set."""
    from ..learn import coco

    if coco.is_coco_folder(data):
        typer.echo(json.dumps(coco.load_coco(data, coco.parse_class_map(map_)).summary(), indent=1))
        return
    from ..learn import datasets as D
    from ..learn.origins import split_counts, trail_origins
    from ..learn.video_import import warn_incomplete

    samples = D.balance(D.scan(data), balance)
    warn_incomplete([data])
    origins = trail_origins(data)
    report = D.summary(samples)
    report["splits"] = split_counts(origins)
    report["trail_splits"] = {t: o["split"] for t, o in origins.items()}
    typer.echo(json.dumps(report, indent=1))


@data_app.command("import-video")
def import_video_cmd(
    videos: list[Path] = typer.Argument(..., help="video files of one camera of one trail (mp4, mov, avi, ...)"),
    out: Path = typer.Option(..., "--out", help="dataset root (created; a rerun with the same settings resumes)"),
    trail: int = typer.Option(..., help="trail number: the frames go to NNN/ (1-999)"),
    label: str = typer.Option(..., help="lc | sc | rc (the IDSIA rig's left-, straight-, right-looking camera: "
                                        "orientation), left | centre | right (camera left of, on, right of the "
                                        "trail centre: lateral offset), or POS_VIEW, e.g. left_sc (both)"),
    every: int = typer.Option(1, help="keep every Nth frame (neighbouring frames are near duplicates)"),
    size: str = typer.Option("320x180", help="WxH the frames are stored at (the network's input), or 'native'"),
    max_frames: Optional[int] = typer.Option(None, help="at most this many frames per video"),
    quality: int = typer.Option(92, help="JPEG quality 1-100"),
):
    """Turn trail footage into a training / evaluation set (the IDSIA or lateral-rig layout), one label per call."""
    from ..learn.video_import import ImportSettings, canonical_label, import_videos
    from ..sim.camera import parse_size

    dims = None if size.strip().lower() == "native" else parse_size(size)
    settings = ImportSettings(trail=trail, label=canonical_label(label), every=every, size=dims,
                              max_frames=max_frames, quality=quality)
    result = import_videos(videos, out, settings)
    for r in result["imports"]:
        typer.echo(f"{r['video']}: {r['frames']} frames in {Path(out) / r['folder']} "
                   f"({r['frames_written']} written, {r['frames_kept']} already there)")
    typer.echo(f"{out}: check with `trailnav data inspect {out}`; the record is {Path(out) / 'import.json'}")
