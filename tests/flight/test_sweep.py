"""`experiment sweep` (flight.sweep) and the flights' executors (flight.fleet): the grid, the table, and the same
flights serially, in local processes and on a real local Ray cluster whose worker dies mid-run."""

import csv
import os
from pathlib import Path

import pytest

from trailnav.errors import BadInputError
from trailnav.flight.sweep import SweepConfig, parse_axis, run_sweep, settings, wilson


def test_axes_parse_and_bad_ones_are_one_line():
    assert parse_axis("latency.trailnet_ms=0, 80,160") == ("latency.trailnet_ms", [0, 80, 160])
    assert parse_axis("backend=oracle,oracle-3class") == ("backend", ["oracle", "oracle-3class"])
    for bad in ("latency.trailnet_ms", "=1,2", "beta2_deg=", "beta2_deg=1,1"):
        with pytest.raises(BadInputError):
            parse_axis(bad)


def test_the_grid_is_models_x_backends_x_axes_and_checked_before_any_flight(tmp_path):
    cfg = SweepConfig(backends=("oracle", "oracle-3class"), vary=("beta2_deg=0,10", "latency.trailnet_ms=0,80"))
    grid = settings(cfg)
    assert len(grid) == 8 and len({s.name for s in grid}) == 8
    assert grid[0].name == "ground-truth_oracle_beta2_deg=0_latency.trailnet_ms=0"
    for bad, match in ((dict(vary=("beta2_deg=0", "beta2_deg=1")), "names a field twice"),
                       (dict(backends=("bogus",)), "--backend bogus"),
                       (dict(vary=("no_such_field=1,2",)), "no setting 'no_such_field'"),
                       (dict(vary=("beta2_deg=x,y",)), "expected a number"),
                       (dict(worlds=0), "--worlds must be at least 1"),
                       (dict(split="train2"), "--split")):
        with pytest.raises(BadInputError, match=match):
            run_sweep(SweepConfig(**{"backends": ("oracle",), **bad}), tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()  # refused before the run folder
    with pytest.raises(BadInputError, match="--workers and --ray exclude each other"):
        run_sweep(SweepConfig(backends=("oracle",), worlds=1), tmp_path / "y", workers=2, ray="local")
    assert not (tmp_path / "y").exists()


def test_wilson_interval():
    lo, hi = wilson(10, 10)
    assert hi == 1.0 and 0.722 < lo < 0.723  # 10/10 is not proof of 100 %: at least 72 % at 95 %
    lo, hi = wilson(0, 5)
    assert lo == 0.0 and 0.43 < hi < 0.44
    lo, hi = wilson(500, 1000)
    assert 0.469 < lo < 0.470 and 0.530 < hi < 0.531


def _rows(folder: Path) -> list[dict]:
    with open(folder / "sweep.csv") as f:
        return list(csv.DictReader(f))


def _traces(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("trace.csv"))}


@pytest.mark.slow
def test_a_sweep_is_the_same_flights_serially_in_processes_and_on_ray_though_a_worker_died(tmp_path, ray_local):
    """Two worlds x two latencies on ground truth (30 m): the same table and the same trace bytes serially, in
    two local processes and on a local Ray cluster of 2 CPUs where flight 1's worker dies once (os._exit, as a
    native crash; the ``ray_local`` fixture): Ray flies it again, once. A rerun over a finished folder flies
    nothing."""
    cfg = SweepConfig(worlds=2, distance_m=30.0, backends=("oracle",), vary=("latency.trailnet_ms=0,300",))
    serial = run_sweep(cfg, tmp_path / "serial", progress=False)
    assert [s["flights"] for s in serial["settings"]] == [2, 2]
    run_sweep(cfg, tmp_path / "pool", workers=2, progress=False)
    on_ray = run_sweep(cfg, tmp_path / "ray", ray="local", progress=False)
    assert ray_local["flight-1"].exists()  # the worker did die
    assert _rows(tmp_path / "serial") == _rows(tmp_path / "pool") == _rows(tmp_path / "ray")
    assert on_ray["settings"] == serial["settings"]
    traces = _traces(tmp_path / "serial")
    assert len(traces) == 4 and traces == _traces(tmp_path / "pool") == _traces(tmp_path / "ray")
    # latency changes the flight (the table is not four copies of one flight)
    assert traces[next(k for k in traces if "=0/" in k)] != traces[next(k for k in traces if "=300/" in k)]
    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "ray").rglob("trace.csv")}
    run_sweep(cfg, tmp_path / "ray", progress=False)
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes  # nothing flown again
    assert os.path.getsize(tmp_path / "ray" / "sweep.png") > 10_000
