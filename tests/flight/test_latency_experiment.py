"""`trailnav experiment latency`: one flight per latency and world, a table with completed / passed beside the
autonomy, and a rerun that flies nothing already flown."""

import json

import pytest

pytest.importorskip("trailnav.sim.quadrotor")

from typer.testing import CliRunner  # noqa: E402

from trailnav.cli import app  # noqa: E402
from trailnav.errors import BadInputError  # noqa: E402
from trailnav.flight import latency_experiment as L  # noqa: E402


@pytest.mark.slow
def test_latency_table_and_resume(tmp_path, monkeypatch):
    cfg = L.LatencyExperimentConfig(latencies=(0.0, 400.0), flights=1, distance_m=6.0, trail="straight",
                                    backend="oracle")
    table = L.run_latency(cfg, tmp_path)
    r0, r400 = table["rows"]
    assert (r0["latency"], r400["latency"]) == ("0ms", "400ms")
    assert r0["capture_to_delivery_p50_ms"] == 0.0 and r400["capture_to_delivery_p50_ms"] >= 400.0
    assert r400["estimates_per_s"] < 3.0 < r0["estimates_per_s"]
    for r in (r0, r400):
        assert 0 <= r["passed"] <= r["completed"] <= r["flights"] == 1
    for name in ("latency.json", "latency.csv", "latency.md", "latency.png"):
        assert (tmp_path / name).is_file()
    assert "| 400ms |" in (tmp_path / "latency.md").read_text()
    summary = json.loads((tmp_path / "latency-400ms" / f"seed-{cfg.first_seed}" / "summary.json").read_text())
    assert summary["latency"] == {"trailnet": "fixed 400 ms"} and summary["split"] == "test"

    flown = []
    real = L.SimFlight

    class Counting(real):
        def run(self):
            flown.append(self.cfg.latency.trailnet_ms)
            return super().run()
    monkeypatch.setattr(L, "SimFlight", Counting)
    again = L.run_latency(L.LatencyExperimentConfig(latencies=(0.0, 400.0, 30.0), flights=1, distance_m=6.0,
                                                    trail="straight", backend="oracle"), tmp_path)
    assert flown == [30.0]  # the two flown before are reused
    assert [r["latency"] for r in again["rows"]] == ["0ms", "400ms", "30ms"]


def test_bad_latencies_and_training_worlds_are_refused():
    with pytest.raises(BadInputError, match="latency"):
        L.parse_latencies(["fast"])
    with pytest.raises(BadInputError, match="latency.trailnet_ms"):
        L.LatencyExperimentConfig(latencies=(-5.0,), backend="oracle").validate()
    with pytest.raises(BadInputError, match="train worlds"):
        L.LatencyExperimentConfig(first_seed=7, backend="oracle").validate()
    assert L.parse_latencies(["0", "measured"]) == (0.0, "measured")


@pytest.mark.slow
def test_cli(tmp_path):
    r = CliRunner().invoke(app, ["experiment", "latency", "--out", str(tmp_path / "o"), "--latency", "0",
                                 "--flights", "1", "--distance", "4", "--backend", "oracle"])
    assert r.exit_code == 0, r.output
    assert "| 0ms | 1/1 |" in r.output
