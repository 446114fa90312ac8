"""`trailnav bench stack`: every module of the live stack at once, per module and end to end."""

from __future__ import annotations

import json
from typing import Optional

import typer

from ._app import bench_app


@bench_app.command("stack")
def bench_stack(
    seconds: float = typer.Option(60.0, help="How long to measure."),
    camera: Optional[str] = typer.Option(None, help="A video file or camera device (default: a synthetic 640x360 "
                                                    "frame at 30 Hz; the odometry then sees no motion)."),
    backend: str = typer.Option("openvino-bf16", help="TrailNet's inference backend."),
    detector: str = typer.Option("auto", help="auto (the shipped detector), none, or a detector's .safetensors."),
    detector_hz: float = typer.Option(10.0, "--detector-hz", help="The detector's rate limit."),
    odometry: bool = typer.Option(True, "--odometry/--no-odometry", help="Run the visual odometry + obstacles."),
    vehicle: str = typer.Option("serve", help="serve: PX4Vehicle against a `trailnav sim serve` subprocess over "
                                              "loopback UDP; null: no vehicle I/O."),
    fault: list[str] = typer.Option([], "--fault", help="MODULE:KIND@S (trailnet, detector, odometry; crash: "
                                                        "dies once and is restarted, crash-loop: dies at every "
                                                        "restart, hang): S seconds in; repeatable, one per "
                                                        "module."),
    isolation: str = typer.Option("thread", help="thread: each perception module in a thread of this process; "
                                                 "process: each in a process of its own, killed and restarted "
                                                 "when it hangs or dies (frames through shared memory)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line only."),
):
    """Run fly --connect's stack (camera, TrailNet, detector, odometry + obstacles, pilot, vehicle) for a fixed
    time: per module its rate, latency p50 / p99, frames it never took and its CPU; frame capture to setpoint
    p50 / p99; the pilot loop's jitter; the whole stack's CPU share of the machine."""
    from ..control.bench_stack import bench_stack as run
    from ..errors import BadInputError

    if not detector_hz > 0:
        raise BadInputError(f"--detector-hz must be > 0, got {detector_hz}")
    result = run(seconds=seconds, camera=camera, backend=backend, detector=detector, detector_hz=detector_hz,
                 odometry=odometry, vehicle=vehicle, faults=tuple(fault), isolation=isolation)
    print(json.dumps(result) if as_json else json.dumps(result, indent=2))
