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
    json_out: bool = typer.Option(False, "--json", help='One JSON line per image: {"image", "vo", "lo"}.'),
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
