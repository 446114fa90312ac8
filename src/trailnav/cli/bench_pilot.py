"""`trailnav bench pilot`: the 20 Hz loop's period jitter while TrailNet runs in the same process."""

from __future__ import annotations

import json
import math

import typer

from ._app import bench_app


@bench_app.command("pilot")
def bench_pilot(
    backend: str = typer.Option("openvino-bf16", help="Inference backend running beside the loop."),
    seconds: float = typer.Option(20.0, help="How long to measure."),
    vehicle: str = typer.Option("serve", help="serve: PX4Vehicle against a `trailnav sim serve` subprocess "
                                              "over loopback UDP; null: no vehicle I/O."),
    no_trailnet: bool = typer.Option(False, help="Measure the loop alone (baseline)."),
    mcap: bool = typer.Option(False, "--mcap", help="Also write the flight log as `fly --connect` does (frames, "
                                                    "estimates, setpoints, states; a temporary file)."),
    live: bool = typer.Option(False, "--live", help="Also serve the flight log live as `fly --live` does, to a "
                                                    "viewer subscribed to every channel (implies --mcap)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line only."),
):
    """Loop period p50/p99 and jitter (|period - 50 ms|) of the pilot loop, TrailNet inference latency."""
    from ..control.bench import bench_pilot as run
    from ..errors import BadInputError

    if not (math.isfinite(seconds) and seconds >= 1.0):
        raise BadInputError(f"--seconds must be at least 1, got {seconds}")
    result = run(backend=None if no_trailnet else backend, seconds=seconds, vehicle=vehicle, mcap=mcap, live=live)
    if as_json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))
