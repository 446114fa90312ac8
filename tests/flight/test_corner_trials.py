"""`trailnav experiment corners` (trailnav.flight.corners): a trial flies the 1 km flight's own world (not a
shorter trail with other corners), the ground-truth oracle, which flies that trail at 100 %, makes the corner
from a start on its approach, and bad arguments are one clear line before any flight."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from trailnav.cli import app
from trailnav.errors import BadInputError
from trailnav.flight import corners as ct


@pytest.mark.slow
def test_trial_world_is_the_long_flights_and_the_oracle_makes_the_corner(tmp_path):
    from trailnav.flight.simflight import FlightConfig, SimFlight

    # The worlds as the flights themselves build them: `trailnav experiment long` and a trial starting 45 m early.
    long_world = SimFlight(FlightConfig(seed=900900, trail="long", backend="oracle", video=False, mcap=False)).world
    trial_world = SimFlight(ct.trial_config(900900, 718.0, 673.0, model=None, backend="oracle")).world
    assert np.array_equal(long_world.trail.points, trial_world.trail.points)
    assert [o.position.tolist() for o in long_world.objects] == [o.position.tolist() for o in trial_world.objects]
    out = tmp_path / "corners.json"
    r = CliRunner().invoke(app, ["experiment", "corners", "--model", "gt=oracle", "--corner", "900900:718",
                                 "--starts", "1", "--out", str(out)])
    assert r.exit_code == 0, (r.output, r.exception)
    res = json.loads(out.read_text())
    (row,) = res["trials"]
    assert row["start_s"] == 673.0 and row["model"] == "gt"  # one start: the first, 45 m before the corner
    assert row["passed"] and row["distance_m"] > 718.0 + ct.PAST_M - 673.0 - 2.0, row
    assert res["table"] == {"gt": {"900900": {"passed": 1, "trials": 1,
                                              "mean_max_abs_lateral_m": round(row["max_abs_lateral_m"], 3)}}}
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"table": res["table"]}


@pytest.mark.parametrize("args, says", [
    (["--model", "gt=oracle", "--corner", "900900"], "SEED:S_M"),
    (["--model", "gt=oracle", "--corner", "x:718"], "SEED:S_M"),
    (["--model", "gt=oracle", "--corner", "900900:990"], "must lie"),
    (["--model", "gt=oracle", "--corner", "900900:10"], "must lie"),
    (["--model", "oracle", "--corner", "900900:718"], "NAME=WEIGHTS"),
    (["--model", "a=missing.safetensors", "--corner", "900900:718"], "no such file"),
    (["--model", "gt=oracle", "--corner", "900900:718", "--starts", "0"], "--starts"),
])
def test_bad_arguments_are_one_clear_error(args, says):
    r = CliRunner().invoke(app, ["experiment", "corners", *args])
    assert isinstance(r.exception, BadInputError) and says in str(r.exception), (r.output, r.exception)
