"""`trailnav detect IMAGE|FOLDER|VIDEO...`: an object detector on photos and videos."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from ._app import app


@app.command()
def detect(
    inputs: list[Path] = typer.Argument(..., help="Image files, folders of them, or video files (mp4, mov, avi, "
                                                  "mkv, webm, ...)."),
    model: Path = typer.Option(None, "--model", "-m", help="An object detector's weights (.safetensors). Default: "
                                                           "models/detector.safetensors, or env TRAILNAV_DETECTOR."),
    backend: str = typer.Option("torch-fp32", "--backend", "-b",
                                help="torch-fp32, torch-bf16, onnxruntime-fp32, openvino-bf16, openvino-int8."),
    calib: Path = typer.Option(None, "--calib", help="Frames to calibrate openvino-int8 on (first use only)."),
    threshold: Optional[float] = typer.Option(None, "--threshold", help="Keep boxes whose class probability x box "
                                              "confidence is at least this (default: the weights' own, redtail's "
                                              "0.2)."),
    iou: Optional[float] = typer.Option(None, "--iou", help="IoU above which a box is dropped (default: the "
                                        "weights' own, redtail's 0.2)."),
    nms: Optional[str] = typer.Option(None, "--nms", help="redtail (its class-agnostic filter in cell order), "
                                      "standard (per-class, by score) or none (default: the weights' own)."),
    out: Path = typer.Option(None, "--out", "-o", help="Overlays (boxes and labels): a folder, or one image / .mp4 "
                                                       "file for a single input."),
    every: int = typer.Option(1, help="Videos: use every Nth frame."),
    max_frames: Optional[int] = typer.Option(None, help="Videos: stop after this many frames."),
    json_out: bool = typer.Option(False, "--json", help='One JSON line per image (and per video frame): {"image" '
                                  '| "video" and "frame", "width", "height", "rows": \\[\\[label, prob, x, y, w, h], '
                                  '...], "names"}; a video ends with a summary line.'),
):
    """Objects in each image or video frame as redtail's rows \\[label, prob, x, y, w, h]: label a PASCAL VOC
    class index (person 14), prob the class probability x box confidence, x y the box's top-left pixel and w h
    its size, in pixels of the original image.

    A missing or corrupt image, an unreadable video, or a frame the network cannot take gives an error line
    (and, with --json, a JSON line with "error") and is skipped; the exit status is 1 if any failed.
    """
    from ..deploy.backends import create_backend
    from ..deploy.calib_option import check_calib
    from ..deploy.detect_files import FileDetector, detect_inputs, format_result, inputs as items_of, plan_overlays
    from ..errors import BadInputError
    from ..perception.detect import NMS_MODES

    check_calib(backend, calib)
    for name, v in (("--threshold", threshold), ("--iou", iou)):
        if v is not None and not 0 < v <= 1:
            raise BadInputError(f"{name} must be in (0, 1], got {v}")
    if nms is not None and nms not in NMS_MODES:
        raise BadInputError(f"--nms must be one of {', '.join(NMS_MODES)}, got {nms!r}")
    if every < 1:
        raise BadInputError(f"--every must be >= 1, got {every}")
    if max_frames is not None and max_frames < 1:
        raise BadInputError(f"--max-frames must be >= 1, got {max_frames}")
    items = items_of(inputs)
    overlays = plan_overlays(items, out)  # a bad --out fails before the network loads
    kw = {"calib": calib} if calib is not None else {}
    be = create_backend(backend, model, task="detect", **kw)
    options = {k: v for k, v in (("prob_threshold", threshold), ("iou_threshold", iou), ("nms", nms))
               if v is not None}
    det = FileDetector(be, options)
    failed = results = 0
    for r in detect_inputs(det, items, overlays, every=every, max_frames=max_frames, progress=not json_out):
        if "frames" not in r:
            results += 1
        if "error" in r:
            failed += 1
            print(f"error: {r['error']}", file=sys.stderr)
        if r.get("warning"):
            print(f"warning: {r['warning']}", file=sys.stderr)
        if json_out:
            print(json.dumps(r), flush=True)
        else:
            line = format_result(r)
            if line:
                print(line, flush=True)
    if failed:
        print(f"{failed} of {results} inputs or frames failed", file=sys.stderr)
        raise typer.Exit(1)
