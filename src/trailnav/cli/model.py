"""`trailnav model list` and `trailnav model info ARCH`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from ._app import model_app


@model_app.command("list")
def list_models(json_out: bool = typer.Option(False, "--json", help="One JSON object per line.")):
    """The networks: the paper's Table I trail networks, with their parameter counts beside the paper's, and the
    object detectors (task "detect")."""
    from .. import nets

    infos = [nets.arch_info(a, task=None) for a in nets.ALL_ARCHS]
    if json_out:
        for i in infos:
            print(json.dumps(i))
        return
    t = Table("arch", "task", "params", "paper (Table I)", "outputs", "description")
    for i in infos:
        t.add_row(i["arch"], i["task"], f"{i['params']:,}", i["paper"]["params"], str(i["outputs"]),
                  i["description"])
    Console(width=max(Console().width, 150)).print(t)


@model_app.command("info")
def info(arch: str = typer.Argument(..., help="A network name (see `trailnav model list`)."),
         json_out: bool = typer.Option(False, "--json", help='Print {"arch", "params", "outputs", "input"}.')):
    """One network: parameters, outputs, input shape."""
    from .. import nets

    i = nets.arch_info(arch, task=None)
    if json_out:
        print(json.dumps({k: i[k] for k in ("arch", "task", "params", "outputs", "input")}))
        return
    print(f"{i['arch']}: {i['description']}")
    print(f"  parameters {i['params']:,} (paper, Table I: {i['paper']['params']}), outputs {i['outputs']}, "
          f"input {'x'.join(map(str, i['input']))} {i.get('input_format', 'BGR 0..255')}")


@model_app.command("calibrate")
def calibrate(weights: Path = typer.Argument(..., help="Trained weights (.safetensors)."),
              data: list[Path] = typer.Option(..., "--data", help="Calibration folder(s): never the evaluation set."),
              out: Path = typer.Option(..., "--out", help="Where to write the calibrated weights."),
              target_confidence: float = typer.Option(None, "--target-confidence",
                                                      help="Soften (or sharpen) each head to this mean winning "
                                                           "probability instead of the NLL fit, e.g. 0.8."),
              dtype: str = typer.Option("float16", help="float32 | float16 | bfloat16 (float16 halves the file)."),
              mirror_average: Optional[bool] = typer.Option(None, "--mirror-average/--no-mirror-average",
                                                            help="Ask for test-time mirror averaging in the "
                                                                 "written file (default: as the input says)."),
              json_out: bool = typer.Option(False, "--json", help="Print the result as one JSON object.")):
    """Fit one softmax temperature per head on a calibration set and fold it into the heads' weights.

    No prediction changes (the argmax is the same), only how confident the probabilities are; the
    temperatures and the calibration data are recorded in the file's provenance."""
    from ..errors import BadInputError
    from ..learn.calibrate import calibrate_weights

    from ..runs import check_output_file

    if dtype not in ("float32", "float16", "bfloat16"):
        raise BadInputError(f"--dtype must be float32, float16 or bfloat16, got {dtype!r}")
    if target_confidence is not None and not 1 / 3 < target_confidence < 1:
        raise BadInputError(f"--target-confidence must be between 1/3 and 1, got {target_confidence}")
    check_output_file(out, (".safetensors",))  # before the inference pass
    try:
        res = calibrate_weights(weights, data, out, target_confidence=target_confidence, dtype=dtype,
                                progress=not json_out, mirror_average=mirror_average)
    except ValueError as e:
        raise BadInputError(str(e)) from None
    if json_out:
        typer.echo(json.dumps(res))
    else:
        for head, t in res["temperatures"].items():
            typer.echo(f"{head}: T = {t:.3f}, mean winning probability {res['before'][head]:.3f} -> "
                       f"{res['after'][head]:.3f}")
        typer.echo(f"wrote {out}")
