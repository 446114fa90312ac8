"""A local flight pool whose worker blocks (as one did at start-up): the pool stops it, keeps what landed and
reports the rest, instead of waiting forever."""

import operator
import time

import pytest

from trailnav.config import to_dict
from trailnav.errors import TrailnavError
from trailnav.flight.fleet import FlightJob, run_flights
from trailnav.flight.simflight import FlightConfig


def test_a_blocked_flight_worker_is_stopped_and_the_rest_kept(monkeypatch, tmp_path):
    monkeypatch.setenv("TRAILNAV_TEST_HANG", "flight-1")
    jobs = [FlightJob(label=f"job {k}", folder=str(tmp_path / str(k)), config=to_dict(FlightConfig(distance_m=5.0)),
                      index=k) for k in range(3)]
    landed = []
    t0 = time.monotonic()
    # operator.is_(job, None): a picklable stand-in for a flight function (a real flight is not the point here)
    with pytest.raises(TrailnavError, match="1 flight\\(s\\) never landed: no flight finished in 12 s"):
        run_flights(operator.is_, jobs, workers=2, progress=False, stall_s=12.0,
                    on_done=lambda job, result: landed.append(job.label))
    assert sorted(landed) == ["job 0", "job 2"]
    assert time.monotonic() - t0 < 60
