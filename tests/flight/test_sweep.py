"""`experiment sweep` (flight.sweep): the grid, its checks and the pass-rate interval (the same sweep serially, in
local processes and on Ray: tests/test_cluster.py)."""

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
