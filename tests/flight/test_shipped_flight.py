"""The shipped network flies a held-out test world: models/trailnet.safetensors on the backend and settings that
`trailnav fly` uses by default (not the ground-truth oracle), 50 m of a zigzag, with no takeover and no collision.

The world is fixed up front (test world 0 of ``trailnav.splits``), never picked for passing: a model that
fails it fails this test.

One setting differs from `trailnav fly`: each estimate reaches the pilot a fixed 100 ms after its frame was
captured, instead of after the inference's measured wall time. Measured, the outcome depends on how busy the
test machine is: with other jobs on a 2-vCPU machine (load 7-11) inference slowed, the drone stalled again and
again, and the safety pilot took over 15 times for "no progress" on a flight the network kept within 0.06 m of
the centre. 100 ms is more than the mirror-averaged network takes per frame on an AVX2-only CPU (73-78 ms in
the README's `make demo` runs), so the test asks no more of the compute than such a companion computer gives,
and its result is the network's alone, on any machine.
"""

import inspect
import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("trailnav.sim.quadrotor")

from trailnav import splits  # noqa: E402
from trailnav.flight.command import fly_simulated, resolve_model  # noqa: E402

SEED = splits.world_seed("test", 0)
DISTANCE_M = 50.0
LATENCY_MS = 100.0


@pytest.mark.slow
def test_the_shipped_network_flies_50_m_of_a_held_out_test_world_with_no_override_and_no_collision(tmp_path):
    # flown by the `trailnav fly` command in its own process, as a user runs it (the inference runtime's threads
    # then live and die with that process, not with the test session's)
    backend = inspect.signature(fly_simulated).parameters["backend"].default  # what `trailnav fly` flies
    model, note = resolve_model(None, backend)
    assert note == "shipped model" and model.endswith("trailnet.safetensors")
    out = tmp_path / "flight"
    r = subprocess.run([sys.executable, "-m", "trailnav", "fly", "--seed", str(SEED), "--distance", str(DISTANCE_M),
                        "--no-video", "--json", "--out", str(out), "--set", f"latency.trailnet_ms={LATENCY_MS}"],
                       capture_output=True, text=True, timeout=900, env={**os.environ, "OMP_NUM_THREADS": "2"})
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    where = (f"seed {SEED}: {summary.get('end_reason')}, {summary.get('distance_m')} m, "
             f"overrides {summary.get('override_events')}, collisions {summary.get('collision_events')}")
    assert splits.split_of(SEED) == "test"
    assert summary["backend"] == backend and summary["model"] == model  # the network, not the oracle
    assert summary["latency"] == {"trailnet": f"fixed {LATENCY_MS:g} ms", "detector": "measured"}
    assert summary["oracle"] == []
    # the shipped detector flies too, by default, and in a forest with no one in it never stops the drone
    assert summary["detector"].endswith("detector.safetensors") and summary["object_stops"] == []
    assert summary["mirror_average"] is True  # as the shipped weights ask: two passes per frame
    assert summary["completed"], where
    assert summary["overrides"] == 0, where
    assert summary["collisions"] == 0, where
    assert summary["distance_m"] >= DISTANCE_M - 1.0, where  # along the trail, from the start point
