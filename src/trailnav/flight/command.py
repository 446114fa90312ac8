"""What `trailnav fly` (without --connect) and `trailnav demo` run: one simulated flight with live progress and
a short report. Kept here so the CLI files stay thin."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from ..errors import TrailnavError
from ..runs import process_alive, write_json
from .progress import flight_progress
from .simflight import HELD_OUT_SEED_BASE, FlightConfig, SimFlight

DEMO_OUT = Path("runs/demo")
# what a simulated flight writes into its run folder (SimFlight.run and write_reports)
FLIGHT_OUTPUTS = ("run.json", "summary.json", "events.json", "trace.csv", "topdown.png", "onboard.mp4", "flight.mcap")
HEADLINE = ("distance_m", "mean_speed_mps", "autonomy_pct", "overrides", "mean_abs_lateral_m", "max_abs_lateral_m",
            "collisions", "realtime_factor")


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


def prepare_flight_folder(out: Path, replace: bool = False) -> Path:
    """Make ``out`` ready for one flight, in one line if it cannot be, before the world is built: a finished
    flight there is refused (``replace``: removed, as the demo's own folder is on every `make demo`); what an
    unfinished one left (a killed run) is removed, so no earlier video or log lies beside the new summary."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise TrailnavError(f"{out}: is a file; --out names a folder")
    summary = out / "summary.json"
    if summary.is_file() and not (replace and _made_by_demo(out)):
        raise TrailnavError(f"{out}: already holds a flight (summary.json); choose another --out or remove it")
    if not summary.is_file() and (out / "run.json").is_file():  # no summary yet: killed, or still flying?
        try:
            owner = json.loads((out / "run.json").read_text()).get("process")
        except (OSError, ValueError, AttributeError):
            owner = None
        if process_alive(owner) and owner.get("pid") != os.getpid():
            raise TrailnavError(f"{out}: a flight is running there now (process {owner.get('pid')}); wait for it "
                                "or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / ".write-test", "wb"):  # really write: permission bits say nothing to root, /sys refuses
            pass
        (out / ".write-test").unlink()
        for name in FLIGHT_OUTPUTS:
            (out / name).unlink(missing_ok=True)
    except OSError as e:
        raise TrailnavError(f"{out}: cannot write the run folder ({e.strerror or e})") from None
    return out


def _made_by_demo(out: Path) -> bool:
    """Whether the finished flight in ``out`` is a demo's, which the next demo may replace (the default runs/demo
    always: its flights from before this mark were demos too); never a `fly` or `experiment long` flight."""
    try:
        return json.loads((out / "summary.json").read_text()).get("made_by") == "demo" or \
            out.resolve() == DEMO_OUT.resolve()
    except (OSError, ValueError, AttributeError):
        return False


def fly_simulated(*, seed: int = HELD_OUT_SEED_BASE + 1, trail: str = "zigzag", distance: float | None = None,
                  out: Path | None = None, model: Path | None = None, backend: str = "openvino-bf16",
                  video: bool = True, mcap: bool = True, camera: str = "320x180", threads: int | None = None,
                  json_out: bool = False, settings: list[str] | None = None, altitude: float = 1.5,
                  calib: Path | None = None, replace: bool = False) -> dict:
    """Fly the simulated quadrotor along a freshly generated held-out trail and write the run folder
    (``replace``: over a finished flight there, see ``prepare_flight_folder``)."""
    from .. import config as config_io

    w, h = _parse_size(camera)
    model_path, note = resolve_model(model, backend)
    cfg = FlightConfig(seed=seed, trail=trail, distance_m=distance, backend=backend, model=model_path, video=video,
                       mcap=mcap, camera_width=w, camera_height=h, threads=threads, altitude_m=altitude,
                       calib=str(calib) if calib is not None else None)
    if settings:
        cfg = config_io.override(cfg, settings)
    out = Path(out) if out is not None else Path("runs") / time.strftime(f"fly-{trail}-%Y%m%d-%H%M%S")
    cfg.validate()  # before the progress bar: a bad setting is one line, not a bar and then an error
    prepare_flight_folder(out, replace)
    goal = cfg.resolved_distance()
    label = f"{trail} seed {seed}"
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
