"""`trailnav bench infer`: latency of each inference backend."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Optional

import typer

from ._app import bench_app


@bench_app.command("infer")
def bench_infer_cmd(
    backends: str = typer.Option("all", "--backends", help="Comma-separated backends, or 'all'."),
    model: Path = typer.Option(None, "--model", "-m",
                               help="Weights, a trail network's or an object detector's. Default: the shipped "
                                    "model, else a random-init TrailNet."),
    detector: str = typer.Option(None, "--detector", help="Time a random-init object detector of this network "
                                 "instead (yolo-small, yolo-redtail): speed does not depend on the weights."),
    iters: int = typer.Option(60, help="Timed calls per backend (over all rounds)."),
    rounds: int = typer.Option(5, help="Interleaved rounds over the backends."),
    threads: int = typer.Option(2, help="Intra-op threads for every runtime."),
    calib: Path = typer.Option(None, "--calib", help="Frames for openvino-int8 (default: synthetic, latency only)."),
    mirror: Optional[bool] = typer.Option(None, "--mirror/--no-mirror", help="Test-time mirror averaging (two "
                                          "passes per frame; default: as the weights' metadata says)."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
    out: Path = typer.Option(None, "--out", help="Also write the JSON here."),
    omp_wait_policy: str = typer.Option("PASSIVE", help="OpenMP wait policy for torch (PASSIVE or ACTIVE)."),
):
    """Median and p90 ms per frame at batch 1 as the model ships (mirror-averaged: two passes per frame), the
    single-pass ms beside it, and the speedup over torch-fp32 measured in the same run, on this CPU. An object
    detector (--model of a detector's weights, or --detector ARCH) is timed on its own input, one pass per
    frame, with its decode's ms beside it.

    torch's OpenMP threads spin by default; on a shared CPU that makes 2-thread torch several times slower
    than 1 thread, so the bench runs torch with OMP_WAIT_POLICY=PASSIVE (a fairer, conservative baseline).
    The policy must be set before torch starts, hence the re-exec.
    """
    policy = omp_wait_policy.upper()
    if policy not in ("PASSIVE", "ACTIVE"):  # checked before the re-exec: OpenMP ignores a value it does not know
        from ..errors import BadInputError
        raise BadInputError(f"--omp-wait-policy must be PASSIVE or ACTIVE, got {omp_wait_policy!r}")
    if os.environ.get("OMP_WAIT_POLICY", "").upper() != policy:
        env = dict(os.environ, OMP_WAIT_POLICY=policy)
        os.execve(sys.executable, [sys.executable, "-m", "trailnav", *sys.argv[1:]], env)
    from ..deploy.backends import BACKENDS
    from ..deploy.bench import bench_infer
    from ..deploy.calib_option import INT8_BACKEND, check_calib_with

    from ..errors import BadInputError
    from ..runs import check_output_file

    if iters < 1 or rounds < 1 or threads < 1:
        raise BadInputError("--iters, --rounds and --threads must be >= 1")
    if iters < rounds:  # each round times iters // rounds calls: fewer than one per round is not what was asked
        raise BadInputError(f"--iters ({iters}) must be at least --rounds ({rounds}): each round times "
                            f"iters // rounds calls")
    if out is not None:
        check_output_file(out, (".json",))  # before the minutes of measuring
    names = list(BACKENDS) if backends == "all" else [b.strip() for b in backends.split(",") if b.strip()]
    if not names:
        raise BadInputError(f"--backends {backends!r} names no backend; give 'all' or some of {', '.join(BACKENDS)}")
    check_calib_with(calib, INT8_BACKEND in names, f"a --backends list that holds {INT8_BACKEND}")
    if detector is not None:
        from .. import nets

        nets.check_task(detector, "detect")  # a typo fails before the minutes of measuring
    result = bench_infer(names, model, iters=iters, rounds=rounds, threads=threads, calib=calib, mirror=mirror,
                         detector=detector)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2) + "\n")
    if json_out:
        print(json.dumps(result))
        return
    m = result["machine"]
    mirrored = ", mirror-averaged (2 passes per frame)" if result["mirror_average"] else ""
    print(f"{result['model']} ({result['weights']}{mirrored}), batch 1, {threads} threads, load "
          f"{result['load_avg_before'][0]}")
    print(f"CPU: {m['cpu']}, {m['cores']} logical cores, ISA {m['isa']} (these speeds hold for this instruction set "
          f"only)")
    print(f"  {'backend':18s} {'per frame (median / p90)':>26s}  {'single pass':>11s}  vs torch-fp32")
    for name, r in result["backends"].items():
        print(f"  {name:18s} {r['median_ms']:9.2f} / {r['p90_ms']:7.2f} ms  {r['single_pass_ms']:8.2f} ms  "
              f"x{r['speedup']:.2f}")
    if "decode_ms" in result:
        print(f"  decode (redtail's rows, {result['decode_rows']} boxes): {result['decode_ms']:.2f} ms; "
              f"preprocess: {result['preprocess_ms']:.2f} ms")
