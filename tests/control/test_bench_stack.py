"""`trailnav bench stack`: every module of the live stack at once; what it reports per module and end to end."""

import json
import subprocess
import sys

import pytest
from stand_ins import fixed_detector

from trailnav.control.bench_stack import bench_stack
from trailnav.errors import BadInputError


@pytest.mark.slow
def test_every_module_runs_at_its_own_rate_and_the_setpoint_follows_the_frame(tmp_path):
    det = fixed_detector(tmp_path / "d.safetensors", True)
    res = bench_stack(seconds=4.0, backend="torch-fp32", detector=str(det), detector_hz=5.0, odometry=True,
                      vehicle="null")
    mods = res["modules"]
    assert set(mods) == {"trailnet", "detector", "odometry"}
    assert mods["detector"]["rate_hz"] <= 5.5  # its own rate limit, whatever TrailNet does
    assert all(m["rate_hz"] > 0 and m["error"] is None for m in mods.values())
    assert mods["odometry"]["rate_hz"] > mods["detector"]["rate_hz"]  # a cheap module is not held to a slow one's pace
    lat = mods["trailnet"]["latency_ms"]
    c2s = res["capture_to_setpoint_ms"]
    assert lat["p50"] <= c2s["p50"] <= lat["p99"] + 2 * 50.0 + 50.0  # inference, then at most a tick or two
    assert 19.0 <= res["pilot"]["rate_hz"] <= 20.5 and res["pilot"]["jitter_ms"]["p50"] < 10.0
    assert 0.0 < res["cpu"]["process_share_of_machine"] <= 1.0
    # frames a busy module never took are counted (the camera runs at 30 Hz)
    assert mods["detector"]["frames_not_taken"] > 0


@pytest.mark.slow
def test_a_dead_trailnet_and_a_hung_odometry_are_named_and_the_pilot_hovers_within_half_a_second_of_staleness():
    res = bench_stack(seconds=11.0, backend="torch-fp32", detector="none", odometry=True, vehicle="serve",
                      faults=("odometry:hang@6", "trailnet:crash@7"))
    hung, dead = res["faults"]
    assert hung["module"] == "odometry" and hung["status_at_end"] == "stale" and hung["error"] is None
    assert hung["results_of_others_after"]["trailnet"] > 0  # TrailNet went on until its own fault
    assert dead["module"] == "trailnet" and "trailnet crashed" in dead["error"] and "restarting" in dead["error"]
    assert dead["hover_after_stale_s"] is not None and 0.0 <= dead["hover_after_stale_s"] <= 0.5
    # restarted after its 0.5 s back-off, it estimates again
    assert dead["restarts"] == 1 and dead["status_at_end"] in ("ok", "stale") and dead["own_results_after"] > 0
    assert res["modules"]["trailnet"]["restarts"] == 1 and res["pilot"]["overruns"] == 0


def test_a_module_that_keeps_dying_is_restarted_with_back_off_then_declared_crashed():
    import time

    from trailnav.control.live import FrameWorker

    class Frames:  # a new frame every 10 ms
        def wait_newer(self, seq):
            time.sleep(0.01)
            return type("F", (), {"seq": seq + 1})()

    class Quick(FrameWorker):
        name = "quick"
        RESTART_BACKOFF_S = (0.05, 0.1)

        def compute(self, frame, seconds_of):
            return frame.seq

    w = Quick(Frames())
    time.sleep(0.1)
    assert w.status() == "ok" and w.latest is not None
    w.inject_fault("crash")  # once: restarted, and it computes again
    time.sleep(0.3)
    assert w.restarts == 1 and w.status() == "ok" and "restarting in 0.05 s" in w.error
    w.inject_fault("crash-loop")
    deadline = time.monotonic() + 3.0
    while w.status() != "crashed" and time.monotonic() < deadline:
        time.sleep(0.02)
    assert w.status() == "crashed" and w.restarts == 2 and "after 2 restarts" in w.error
    w.close()


def test_bad_settings_are_one_line():
    with pytest.raises(BadInputError, match="--seconds must be at least 2"):
        bench_stack(seconds=1.0)
    for spec in ("trailnet", "trailnet:explode@3", "pilot:crash@1", "trailnet:crash@-1", "odometry:crash-loop"):
        with pytest.raises(BadInputError, match="--fault"):
            bench_stack(seconds=3.0, faults=(spec,))
    r = subprocess.run([sys.executable, "-m", "trailnav", "bench", "stack", "--detector-hz", "0"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "--detector-hz must be > 0" in r.stderr
