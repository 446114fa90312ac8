"""`trailnav export`: a weights file to ONNX or OpenVINO IR (optionally int8)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..errors import BadInputError
from ._app import app


@app.command("export")
def export_cmd(
    model: Path = typer.Option(None, "--model", "-m", help="Weights (.safetensors). Default: the shipped model."),
    to: str = typer.Option(..., "--to", help="onnx or openvino."),
    out: Path = typer.Option(..., "--out", "-o", help="Output file (.onnx, or .xml with its .bin beside it)."),
    int8: bool = typer.Option(False, "--int8", help="OpenVINO only: NNCF post-training int8 quantization."),
    calib: Path = typer.Option(None, "--calib", help="Folder of frames to calibrate int8 on."),
    calib_limit: int = typer.Option(300, help="At most this many calibration frames (evenly spaced)."),
    mirror: Optional[bool] = typer.Option(None, "--mirror/--no-mirror", help="Build test-time mirror averaging "
                                          "into the graph (default: as the weights' metadata says)."),
):
    """Export a network: a trail network with its softmax (redtail's deploy form: input `data` BGR 0..255,
    output `out`), an object detector with its activated YOLO output (RGB 0..255 in; `trailnav detect` decodes)."""
    from .. import nets
    from ..deploy import export
    from ..deploy.calib_option import check_calib_with
    from ..deploy.weights import default_model_path, load_for_inference, read_header, task_of

    if to not in ("onnx", "openvino"):
        raise BadInputError(f"--to must be onnx or openvino, got {to!r}")
    if int8 and to != "openvino":
        raise BadInputError("--int8 needs --to openvino")
    if int8 and calib is None:
        raise BadInputError("--int8 needs --calib DIR (a folder of frames)")
    check_calib_with(calib, int8, "--int8")  # not an fp32 export when int8 was meant; a missing folder now
    if calib_limit < 1:
        raise BadInputError(f"--calib-limit must be >= 1, got {calib_limit}")
    if to == "onnx" and out.suffix.lower() != ".onnx" or to == "openvino" and out.suffix.lower() != ".xml":
        raise BadInputError(f"--out {out}: --to {to} writes a {'.onnx' if to == 'onnx' else '.xml'} file")
    path_in = model if model is not None else default_model_path()
    task = task_of(read_header(path_in)[1])
    if task == "detect" and mirror:
        raise BadInputError("--mirror: an object detector has no mirror averaging (a flipped frame's boxes are "
                            "another frame's)")
    net, meta = load_for_inference(path_in, mirror, task=task)
    if to == "onnx":
        path = export.export_onnx(net, out)
    else:
        frames = export.load_calibration_frames(calib, calib_limit, model=net) if int8 else None
        path = export.export_openvino(net, out, int8=int8, calib_frames=frames)
    mirrored = ", mirror-averaged" if isinstance(net, nets.MirrorAveraged) else ""
    temps = ""
    if int8 and not export.is_detector(net):
        import openvino as ov

        t = export.read_temperatures(ov.Core().read_model(str(path)))
        temps = "; temperatures " + " ".join(f"{h} {v:.3f}" for h, v in t.items()) + " (float confidence kept)"
    print(f"wrote {path} ({meta['arch']}{', int8' if int8 else ''}{mirrored}{temps})")
