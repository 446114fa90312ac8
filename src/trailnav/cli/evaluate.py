"""`trailnav eval`: accuracy, confusion and confidence per head on a labelled folder (logic in trailnav.learn)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._app import app


@app.command("eval")
def eval_cmd(
    data: list[str] = typer.Option(..., "--data", help="labelled folder(s): IDSIA layout, lateral rig, nine views"),
    model: Optional[Path] = typer.Option(None, "--model", help="weights (.safetensors); default: the shipped model"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON line"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="calibration plot PNG (default: "
                                                             "runs/eval/calibration-<model>.png; a run's "
                                                             "model.safetensors: calibration-<run>-model.png)"),
    split: Optional[str] = typer.Option(None, help="evaluate only this preset's test trails (paper | redtail)"),
    filelist: Optional[Path] = typer.Option(None, help="IDSIA '<path> <label>' list for paths without lc/sc/rc"),
    max_per_class: Optional[int] = typer.Option(None, help="evaluate at most N frames per class (quicker)"),
    batch_size: int = typer.Option(32),
    workers: int = typer.Option(2),
    precision: str = typer.Option("32", help="32 | bf16 (faster on CPUs with AMX)"),
    mirror: Optional[bool] = typer.Option(None, "--mirror/--no-mirror", help="test-time mirror averaging "
                                          "(default: as the weights' metadata says; the shipped model: on)"),
    breakdown: bool = typer.Option(False, "--breakdown", help="error rates by the frames' true yaw error, "
                                   "lateral offset, pitch, height, turn ahead, world kind and trail, and the "
                                   "lateral head's offset-reading noise (simulator data)"),
    backend: Optional[str] = typer.Option(None, help="evaluate a deployment backend instead of torch (e.g. "
                                                     "openvino-int8: what quantization costs; see trailnav predict)"),
    calib: Optional[Path] = typer.Option(None, help="calibration frames for --backend openvino-int8 (a folder; "
                                                    "not the evaluation data)"),
    ray: Optional[str] = typer.Option(None, "--ray", help="predict on Ray, a task per 16 batches: local, auto or a "
                                                          "cluster address (docs/scale.md); the folders must be "
                                                          "where the workers see them"),
):
    """Evaluate a model: one JSON line {"vo": {...}, "lo": {...}} and a reliability (calibration) plot."""
    from ..deploy.calib_option import check_calib
    from ..deploy.weights import default_model_path
    from ..errors import BadInputError
    from ..learn import datasets as D
    from ..learn.breakdown import format_breakdown
    from ..learn.evaluate import calibration_plot, evaluate_model, load_model
    from ..learn.origins import describe_splits
    from ..runs import check_output_file

    path = model or default_model_path()
    if precision not in ("32", "fp32", "bf16", "bf16-mixed"):
        raise BadInputError(f"--precision must be 32 or bf16, got {precision!r}")
    if batch_size < 1 or workers < 0 or (max_per_class is not None and max_per_class < 1):
        raise BadInputError("--batch-size and --max-per-class must be >= 1, --workers >= 0")
    suffix = f"-{backend}" if backend else ""
    # never in models/ or the cwd; a run's model.safetensors is named by its run folder, so runs do not share a plot
    name = f"{Path(path).resolve().parent.name}-model" if Path(path).stem == "model" else Path(path).stem
    out_plot = plot or Path("runs/eval") / f"calibration-{name}{suffix}.png"
    check_output_file(out_plot, (".png",))  # before the evaluation, whose numbers a bad path would lose
    check_calib(backend, calib)
    net, mirrored = load_model(path, mirror, backend, calib)
    paths = [p for v in data for p in v.split(",") if p]
    from .. import cluster

    if ray is not None:  # the workers read the folders at these paths (a filesystem they share)
        paths = [str(Path(p).resolve()) for p in paths]
    with cluster.session():
        result = evaluate_model(net, paths, trails=D.resolve_split(split, "test"),
                                filelist=D.read_filelist(filelist) if filelist else None, batch_size=batch_size,
                                workers=workers, precision=precision, max_per_class=max_per_class,
                                progress=not as_json, breakdown=breakdown, ray=cluster.check_address(ray),
                                ray_model={"weights": str(Path(path).resolve()), "mirror": mirror,
                                           "backend": backend, "calib": str(calib) if calib else None})
    worlds = describe_splits(result["splits"])  # which worlds (or footage) every number below was measured on
    calibration_plot(result, out_plot, title=f"{path.name}{suffix} on {worlds}")
    if as_json:
        slim = {k: ({kk: vv for kk, vv in v.items() if kk != "reliability"} if isinstance(v, dict) else v)
                for k, v in result.items()}
        slim["plot"] = str(out_plot)
        slim["mirror_average"] = mirrored
        slim["backend"] = backend or f"torch ({precision})"
        if backend is not None and net.temperatures:
            slim["int8_temperatures"] = net.temperatures
        typer.echo(json.dumps(slim))
    else:
        typer.echo(f"data: {worlds}")
        for head in ("vo", "lo"):
            if head in result:
                r = result[head]
                typer.echo(f"{head}: accuracy {r['accuracy']:.4f}  mean winning prob {r['mean_max_prob']:.3f}  "
                           f"ECE {r['ece']:.3f}  n {r['n']}  confusion {r['confusion']}")
        if result.get("bad_images"):
            typer.echo(f"skipped {result['bad_images']} unreadable images")
        if "breakdown" in result:
            typer.echo(format_breakdown(result["breakdown"]))
        if mirrored:
            typer.echo("(test-time mirror averaging on, as the weights ask; --no-mirror for the bare network)")
        typer.echo(f"calibration plot: {out_plot}")
