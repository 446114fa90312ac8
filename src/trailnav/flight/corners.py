"""Corner trials (``trailnav experiment corners``): short flights through one corner of a long world, each from
another start on its approach.

A 1 km flight flies each corner once, and whether the vehicle makes a tight corner depends on where in its small
weave it arrives: one flight is one draw. A trial flies one corner (e.g. validation world #900's tightest, about
80 deg in 6 m at s ~889 m: ``10000000900:889``) again, starting
(from the ground, as a flight does) a few metres further along the approach each time, in the very same world
(the 1 km world's length is kept), and passes when it needs no safety-pilot override. The pass counts tell a
real difference at a corner from bad luck; they are information, and a ship rule that uses them names them
before its numbers.
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from ..errors import BadInputError
from .simflight import DEFAULT_DISTANCE, FlightConfig, fly

LONG_START_S = FlightConfig().start_s  # where `experiment long` starts; it flies DEFAULT_DISTANCE["long"]
APPROACH_M = (45.0, 20.0)  # first and last start, metres before the corner
PAST_M = 15.0  # a trial ends this far past the corner
CLIMB_S = 8.0  # take-off and climb before the vehicle moves along the trail


def parse_corner(text: str) -> tuple[int, float]:
    """``SEED:S_M`` (a long world and the arc length of its corner) -> (seed, s)."""
    seed, sep, s = text.partition(":")
    try:
        corner = (int(seed), float(s))
    except ValueError:
        corner = None
    if not sep or corner is None:
        raise BadInputError(f"--corner {text!r}: expected SEED:S_M, e.g. 10000000900:889")
    if not APPROACH_M[0] + LONG_START_S <= corner[1] <= LONG_START_S + DEFAULT_DISTANCE["long"] - PAST_M:
        raise BadInputError(f"--corner {text!r}: the corner must lie {APPROACH_M[0]:g} m to "
                            f"{DEFAULT_DISTANCE['long'] - PAST_M:g} m along the 1 km trail, so that its approach "
                            f"and {PAST_M:g} m past it are in the world")
    return corner


def trial_config(seed: int, corner_s: float, start_s: float, model: str | None,
                 backend: str = "openvino-bf16", calib: str | None = None) -> FlightConfig:
    # The world's length (start + distance + margin) must equal the 1 km flight's, or it is a different world.
    goal_s = LONG_START_S + DEFAULT_DISTANCE["long"]
    return FlightConfig(seed=seed, trail="long", start_s=start_s, distance_m=goal_s - start_s, model=model,
                        backend=backend, calib=calib, max_time_s=CLIMB_S + (corner_s + PAST_M - start_s) / 0.9,
                        video=False, mcap=False)


def run_trial(seed: int, corner_s: float, start_s: float, model: str | None, backend: str = "openvino-bf16",
              calib: str | None = None) -> dict:
    """One flight through the corner; ``passed``: no safety-pilot override."""
    summary = fly(trial_config(seed, corner_s, start_s, model, backend, calib))
    return {"seed": seed, "corner_s": corner_s, "start_s": round(start_s, 2), "passed": summary["overrides"] == 0,
            "overrides": summary["overrides"], "override_time_s": summary["override_time_s"],
            "max_abs_lateral_m": summary["max_abs_lateral_m"], "distance_m": summary["distance_m"]}


def corner_trials(models: Mapping[str, str | None], corners: Sequence[tuple[int, float]], starts: int = 6,
                  backend: str = "openvino-bf16", calib: str | None = None,
                  on_trial: Callable[[dict], None] | None = None) -> dict:
    """Every model ({name: weights, or None for the ground-truth oracle}) through every corner from ``starts``
    starts evenly spaced over the approach -> {trials, table: {model: {seed: passed, trials, mean max lateral}}}."""
    if starts < 1:
        raise BadInputError(f"--starts must be >= 1, got {starts}")
    trials = []
    for seed, corner_s in corners:
        for start_s in np.linspace(corner_s - APPROACH_M[0], corner_s - APPROACH_M[1], starts):
            for name, path in models.items():
                oracle = path is None
                row = {"model": name, **run_trial(seed, corner_s, float(start_s), path,
                                                  "oracle" if oracle else backend, None if oracle else calib)}
                trials.append(row)
                if on_trial is not None:
                    on_trial(row)
    table: dict[str, dict] = {}
    for name in models:
        for seed, _ in corners:
            rows = [t for t in trials if t["model"] == name and t["seed"] == seed]
            table.setdefault(name, {})[str(seed)] = {
                "passed": sum(t["passed"] for t in rows), "trials": len(rows),
                "mean_max_abs_lateral_m": round(float(np.mean([t["max_abs_lateral_m"] for t in rows])), 3)}
    return {"corners": [list(c) for c in corners], "models": dict(models), "backend": backend, "trials": trials,
            "table": table}
