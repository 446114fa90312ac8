"""What `trailnav fly` (without --connect) and `trailnav demo` run: one simulated flight with live progress and
a short report. Kept here so the CLI files stay thin."""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..errors import TrailnavError
from ..runs import write_json
from .folder import DEMO_OUT, FLIGHT_OUTPUTS, prepare_flight_folder  # noqa: F401 (the CLI's and tests' names)
from .progress import flight_progress
from .simflight import HELD_OUT_SEED_BASE, FlightConfig, SimFlight

HEADLINE = ("distance_m", "mean_speed_mps", "autonomy_pct", "overrides", "mean_abs_lateral_m", "max_abs_lateral_m",
            "collisions", "realtime_factor")


def parse_latency_option(text: str, option: str = "--latency") -> float | None:
    """An experiment's ``--latency``: a number of ms, or 'measured' (None: each output's measured compute time)."""
    from ..errors import BadInputError

    if text == "measured":
        return None
    try:
        return float(text)
    except ValueError:
        raise BadInputError(f"{option} must be a number of ms or 'measured', got {text!r}") from None


def check_scenario_flights(scenarios, known, flights: int, object_at_m: float, distance_m: float) -> None:
    """The checks an object-placing experiment's settings share (objects, obstacles)."""
    from ..errors import BadInputError

    bad = [s for s in scenarios if s not in known]
    if bad or not scenarios:
        raise BadInputError(f"--scenario must be some of {', '.join(known)}, got {', '.join(bad) or 'none'}")
    if flights < 1:
        raise BadInputError(f"--flights must be >= 1, got {flights}")
    if not 10.0 <= object_at_m < distance_m:
        raise BadInputError(f"--object-at must be at least 10 m and short of --distance ({distance_m:g} m), "
                            f"got {object_at_m:g}")


def resolve_model(model: str | Path | None, backend: str) -> tuple[str | None, str]:
    """The weights to fly: the given file, else the shipped model. Returns (path or None for an oracle, note)."""
    if backend.startswith("oracle"):
        return None, "ground truth (no network)"
    if model is not None:
        return str(model), "given"
    from ..deploy.weights import default_model_path

    try:
        return str(default_model_path()), "shipped model"
    except TrailnavError as e:
        raise TrailnavError(f"{e} (or pass --model WEIGHTS, or --backend oracle to fly on ground truth)") from None


def fly_simulated(*, seed: int = HELD_OUT_SEED_BASE + 1, trail: str = "zigzag", distance: float | None = None,
                  out: Path | None = None, model: Path | None = None, backend: str = "openvino-bf16",
                  video: bool = True, mcap: bool = True, camera: str = "320x180", threads: int | None = None,
                  json_out: bool = False, settings: list[str] | None = None, altitude: float = 1.5,
                  calib: Path | None = None, replace: bool = False, detector: str = "auto",
                  odometry: bool = False, live: bool = False, live_port: int = 8765) -> dict:
    """Fly the simulated quadrotor along a freshly generated held-out trail and write the run folder
    (``replace``: over a finished flight there, see ``prepare_flight_folder``)."""
    from .. import config as config_io

    w, h = _parse_size(camera)
    model_path, note = resolve_model(model, backend)
    cfg = FlightConfig(seed=seed, trail=trail, distance_m=distance, backend=backend, model=model_path, video=video,
                       mcap=mcap, camera_width=w, camera_height=h, threads=threads, altitude_m=altitude,
                       calib=str(calib) if calib is not None else None, detector=detector,
                       odometry=odometry, live=live, live_port=live_port)
    if settings:
        cfg = config_io.override(cfg, settings)
    out = Path(out) if out is not None else Path("runs") / time.strftime(f"fly-{trail}-%Y%m%d-%H%M%S")
    cfg.validate()  # before the progress bar: a bad setting is one line, not a bar and then an error
    prepare_flight_folder(out, replace)
    goal = cfg.resolved_distance()
    label = f"{trail} seed {seed}"
    if cfg.live:
        print(f"live view: connect Foxglove to ws://127.0.0.1:{cfg.live_port} (layout: docs/foxglove-layout.json)",
              flush=True)
    with flight_progress(label, goal, enabled=not json_out) as cb:
        summary = SimFlight(cfg, out, progress=cb).run()
    summary["model_note"] = note
    if replace:  # the demo's flight: the next demo may replace it (_made_by_demo)
        summary["made_by"] = "demo"
        write_json(out / "summary.json", {**json.loads((out / "summary.json").read_text()), "made_by": "demo"})
    if json_out:
        print(json.dumps({k: v for k, v in summary.items() if k not in ("modules", "override_events",
                                                                          "collision_events")}, default=str))
    else:
        print_report(summary, out)
    return summary


def print_report(summary: dict, out: Path) -> None:
    for k in HEADLINE:
        print(f"{k:>20}: {summary.get(k)}")
    print(f"{'end':>20}: {summary.get('end_reason')}")
    note = summary.get("model_note", "")
    extra = ", ".join(x for x in (summary.get("backend"), note if note != summary.get("model") else "") if x)
    print(f"{'model':>20}: {summary.get('model')} ({extra})")
    stops = summary.get("object_stops") or []
    print(f"{'detector':>20}: {summary.get('detector')}"
          + (f" ({len(stops)} object stop{'' if len(stops) == 1 else 's'})" if "detector_backend" in summary else ""))
    mods = summary.get("modules", {})
    rates = ", ".join(f"{n} {m['achieved_rate_hz']:.0f} Hz/{m.get('inference_ms', m['latency_ms'])['p50']:.1f} ms"
                      for n, m in mods.items())
    print(f"{'modules':>20}: {rates}")
    written = [n for n in FLIGHT_OUTPUTS if n not in ("run.json", "events.json") and (out / n).is_file()]
    print(f"run folder: {out} ({', '.join(written)})")


def _parse_size(text: str) -> tuple[int, int]:
    from ..errors import BadInputError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise BadInputError(f"--sim-camera {text!r}: expected WIDTHxHEIGHT, e.g. 320x180") from None
    return w, h


def demo_flight(out: Path = DEMO_OUT, *, backend: str = "openvino-bf16", model: Path | None = None,
                distance: float | None = None, warn=print) -> dict:
    """`trailnav demo`: the main job on built-in defaults, the held-out 250 m zigzag with the shipped model.
    Without a shipped model (and no --model) it flies on ground-truth perception and says so."""
    if model is None and not backend.startswith("oracle"):
        try:
            resolve_model(None, backend)
        except TrailnavError as e:
            warn(f"note: {e}; the demo flies on ground-truth perception instead (--backend oracle)")
            backend = "oracle"
    return fly_simulated(out=out, backend=backend, model=model, distance=distance, replace=True)
