"""`trailnav predict IMAGE...`: TrailNet on photos."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from ._app import app


@app.command()
def predict(
    images: list[Path] = typer.Argument(..., help="Image files (JPEG, PNG, ...), any size, or folders of them."),
    model: Path = typer.Option(None, "--model", "-m", help="Weights (.safetensors). Default: the shipped model."),
    json_out: bool = typer.Option(False, "--json", help='One JSON line per image: {"image", "vo", "lo"} ("lo" '
                                                        'only for a network with a lateral head).'),
    backend: str = typer.Option("torch-fp32", "--backend", "-b",
                                help="torch-fp32, torch-bf16, onnxruntime-fp32, openvino-bf16, openvino-int8."),
    calib: Path = typer.Option(None, "--calib", help="Frames to calibrate openvino-int8 on (first use only)."),
    mirror: Optional[bool] = typer.Option(None, "--mirror/--no-mirror", help="Test-time mirror averaging "
                                          "(default: as the weights' metadata says; the shipped model: on)."),
):
    """Trail orientation and lateral-offset probabilities (left, centre, right) for each image.

    A bad image gives an error line for that file; the others are still processed; the exit status is 1 if
    any failed.
    """
    from ..deploy.backends import create_backend
    from ..deploy.calib_option import check_calib
    from ..deploy.predict import format_result, predict_files

    check_calib(backend, calib)
    kw = {"calib": calib} if calib is not None else {}
    be = create_backend(backend, model, mirror=mirror, **kw)
    failed = 0
    results = predict_files(be, images)
    for r in results:
        if r.error is not None:
            failed += 1
            print(f"error: {r.error}", file=sys.stderr)
            if json_out:
                print(json.dumps(r.to_json()))
        else:
            print(json.dumps(r.to_json()) if json_out else format_result(r))
    if failed:
        print(f"{failed} of {len(results)} inputs failed", file=sys.stderr)
        raise typer.Exit(1)


@app.command("predict-video")
def predict_video_cmd(
    video: Path = typer.Argument(..., help="A video file (mp4, mov, avi, ...), e.g. your own trail footage."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for predictions.csv, overlay.mp4, timeline.png, "
                                                      "summary.json."),
    model: Path = typer.Option(None, "--model", "-m", help="Weights (.safetensors). Default: the shipped model."),
    backend: str = typer.Option("openvino-bf16", "--backend", "-b",
                                help="torch-fp32, torch-bf16, onnxruntime-fp32, openvino-bf16, openvino-int8."),
    calib: Path = typer.Option(None, "--calib", help="Frames to calibrate openvino-int8 on (first use only)."),
    mirror: Optional[bool] = typer.Option(None, "--mirror/--no-mirror", help="Test-time mirror averaging "
                                          "(default: as the weights' metadata says; the shipped model: on)."),
    every: int = typer.Option(1, help="Use every Nth frame."),
    max_frames: Optional[int] = typer.Option(None, help="Stop after this many frames."),
    overlay: bool = typer.Option(True, "--overlay/--no-overlay", help="Write overlay.mp4."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as one JSON line."),
):
    """TrailNet on every frame of a video, and the turn the pilot would command: a CSV, an overlay video and a
    timeline plot, to see what the network makes of a trail before flying it."""
    from ..deploy.backends import create_backend
    from ..deploy.calib_option import check_calib
    from ..deploy.video_predict import check_video_options, predict_video

    check_calib(backend, calib)
    check_video_options(video, out, every, max_frames)  # a bad video or option fails before the network loads
    kw = {"calib": calib} if calib is not None else {}
    be = create_backend(backend, model, mirror=mirror, **kw)
    summary = predict_video(be, video, out, every=every, max_frames=max_frames, overlay=overlay)
    if summary.get("warning"):
        print(f"warning: {video}: {summary['warning']}", file=sys.stderr)
    if json_out:
        print(json.dumps(summary))
    else:
        share = summary["winning_class_share"]

        def wins(head):  # {"left": 0.1, ...} as "left 10 %, centre 80 %, right 10 %"
            return ", ".join(f"{c} {100 * v:.0f} %" for c, v in share[head].items() if v is not None)

        lateral = f"; lateral {wins('lo')}" if share["lo"] else " (no lateral head)"
        print(f"{summary['frames_predicted']} frames ({summary['frames_unusable']} unusable), "
              f"{summary['duration_s']} s; orientation {wins('vo')}{lateral}; "
              f"mean turn {summary['turn_deg']['mean']} deg")
        print("wrote " + ", ".join(str(out / f) for f in summary["files"]))
