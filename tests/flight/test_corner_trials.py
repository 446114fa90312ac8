"""scripts/corner_trials.py: a trial flies the 1 km flight's own world (not a shorter trail with other corners),
and the ground-truth oracle, which flies that trail at 100 %, makes the corner from a start on its approach."""

import importlib.util
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "corner_trials.py"


def _load():
    spec = importlib.util.spec_from_file_location("corner_trials", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_trial_world_is_the_long_flights_and_the_oracle_makes_the_corner():
    from trailnav.flight.simflight import FlightConfig, SimFlight

    ct = _load()
    # The worlds as the flights themselves build them: `trailnav experiment long` and a trial starting 28 m early.
    long_world = SimFlight(FlightConfig(seed=900900, trail="long", backend="oracle", video=False, mcap=False)).world
    trial_world = SimFlight(ct.trial_config(900900, 718.0, 690.0, model=None, backend="oracle")).world
    assert np.array_equal(long_world.trail.points, trial_world.trail.points)
    assert [o.position.tolist() for o in long_world.objects] == [o.position.tolist() for o in trial_world.objects]
    row = ct.run_trial(900900, 718.0, 690.0, model=None, backend="oracle")
    assert row["passed"] and row["distance_m"] > 718.0 + ct.PAST_M - 690.0 - 2.0, row
