"""`trailnav bench pilot --json`: the 20 Hz loop against a `sim serve` subprocess, and how busy the machine was."""

import json
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_the_loop_holds_its_period_and_the_json_says_how_loaded_the_machine_was():
    r = subprocess.run([sys.executable, "-m", "trailnav", "bench", "pilot", "--json", "--seconds", "3",
                        "--no-trailnet"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-1000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["vehicle"] == "serve" and res["backend"] is None and res["inference_p50_ms"] is None
    assert 45.0 <= res["period_p50_ms"] <= 55.0  # the absolute 20 Hz schedule
    assert sum(res["modes"].values()) >= 40  # ~60 ticks in 3 s, more than a starved CPU's worst
    assert len(res["load_avg_before"]) == len(res["load_avg_after"]) == 3
    assert all(v >= 0 for v in res["load_avg_before"] + res["load_avg_after"])
