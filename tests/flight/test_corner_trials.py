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
    from trailnav.flight import simlink
    from trailnav.flight.simflight import FlightConfig

    ct = _load()
    long_cfg = FlightConfig(seed=900900, trail="long")  # what `trailnav experiment long` flies
    trial = ct.trial_config(900900, 718.0, 690.0, model=None, backend="oracle")
    lengths = [c.start_s + c.resolved_distance() + c.end_margin_m for c in (long_cfg, trial)]
    assert lengths[0] == lengths[1]
    a, b = (simlink.make_world(900900, "long", n).trail for n in lengths)
    for s in (100.0, 718.0, 990.0):
        assert np.allclose(a.pose_at(s)[0], b.pose_at(s)[0]) and a.pose_at(s)[1] == b.pose_at(s)[1]
    row = ct.run_trial(900900, 718.0, 690.0, model=None, backend="oracle")
    assert row["passed"] and row["distance_m"] > 718.0 + ct.PAST_M - 690.0 - 2.0, row
