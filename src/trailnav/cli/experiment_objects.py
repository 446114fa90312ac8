"""`trailnav experiment objects`: the object stop for people and animals on held-out trails
(flight.objects_experiment)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..control.pilot import DEFAULT_STOP_LATERAL_M
from ._app import FLIGHT_RAY, FLIGHT_WORKERS, experiment_app


@experiment_app.command("objects")
def objects(
    out: Path = typer.Option(Path("runs/objects"), help="Output folder (objects.json/.md/.png, one run folder per "
                                                        "flight); a rerun flies only what is missing."),
    scenario: list[str] = typer.Option([], "--scenario", help="person (standing on the trail), crouching, "
                                                              "animal, walking (away along the trail), leaves "
                                                              "(steps off after the stop), beside (a person off "
                                                              "the trail) or none; repeatable. Default: all."),
    flights: int = typer.Option(10, help="Test worlds per scenario."),
    first_seed: Optional[int] = typer.Option(None, help="First world seed (default: test world #3000; a "
                                                        "validation seed, 10000000000 + k, to choose settings)."),
    object_at: float = typer.Option(35.0, "--object-at", help="Where the object stands, metres along the trail."),
    distance: float = typer.Option(60.0, help="Metres a flight without a stop flies."),
    detector: str = typer.Option("auto", help="Detector weights (default: the shipped models/detector.safetensors)."),
    detector_backend: str = typer.Option("openvino-bf16", help="The detector's inference backend."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights (default: the shipped model)."),
    backend: str = typer.Option("openvino-bf16", help="TrailNet's inference backend."),
    latency: str = typer.Option("80", help="TrailNet's latency in ms, or 'measured'."),
    centre_band: float = typer.Option(1.0, "--centre-band", help="Only boxes centred in the middle this share of "
                                                                 "the frame's width stop the drone (1.0: any box, "
                                                                 "redtail's rule)."),
    stop_lateral: float = typer.Option(DEFAULT_STOP_LATERAL_M or 0.0, "--stop-lateral",
                                       help="Only objects standing within this many metres of the drone's heading "
                                            "stop the drone (the pilot's object_stop_lateral_m); 0: any, redtail's "
                                            "rule."),
    stop_threshold: Optional[float] = typer.Option(None, "--stop-threshold", help="Only boxes at least this "
                                                   "probable stop the drone (default: the detector's own, from "
                                                   "its weights; redtail: 0.2)."),
    class_threshold: list[str] = typer.Option([], "--class-threshold", help="CLASS=P: boxes of that VOC class "
                                              "stop the drone at probability P or more (repeatable; default: "
                                              "the detector's own per-class thresholds, if it has any)."),
    workers: int = FLIGHT_WORKERS,
    ray: Optional[str] = FLIGHT_RAY,
):
    """Fly held-out zigzags with a person, an animal, a person beside the trail, or nothing, ahead: did the
    drone stop, how far from the object, did it touch it, and did it stop where there was nothing to stop for."""
    from .. import cluster
    from ..flight.command import parse_latency_option, resolve_model
    from ..flight.detection import parse_class_thresholds
    from ..flight.objects_experiment import SCENARIOS, ObjectsConfig, markdown, run_objects
    from ..flight.progress import flight_progress

    latency_ms = parse_latency_option(latency)
    class_min_prob = parse_class_thresholds(class_threshold) if class_threshold else None
    model_path, _ = resolve_model(model, backend)
    kw = {} if first_seed is None else {"first_seed": first_seed}
    cfg = ObjectsConfig(scenarios=tuple(scenario) or tuple(SCENARIOS), flights=flights, object_at_m=object_at,
                        distance_m=distance, detector=detector, detector_backend=detector_backend,
                        backend=backend, model=model_path, latency_ms=latency_ms, centre_fraction=centre_band,
                        lateral_m=stop_lateral or None, stop_min_prob=stop_threshold,
                        class_min_prob=class_min_prob, **kw)
    cfg.validate()  # before the first progress bar
    with cluster.session():
        table = run_objects(cfg, out, progress_ctx=lambda label, goal: flight_progress(label[:28], goal),
                            workers=workers, ray=ray)
    print(markdown(table), end="")
    print(f"wrote {out / 'objects.md'}, objects.json and objects.png")
