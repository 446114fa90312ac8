"""Closed-loop flights in the simulator (ground-truth perception, no rendering: fast): determinism, module
rates on the run clock, and the safety pilot taking over and handing back in a real flight."""

import pytest

pytest.importorskip("trailnav.sim.quadrotor")

from trailnav.flight.simflight import FlightConfig, SimFlight  # noqa: E402

TIMING_KEYS = {"realtime_factor", "wall_s", "modules"}


def short_flight(**kw):
    base = dict(trail="zigzag", distance_m=8.0, backend="oracle", render=False, video=False, mcap=False,
                end_margin_m=8.0)
    base.update(kw)
    f = SimFlight(FlightConfig(**base), None)
    return f, f.run()


@pytest.mark.slow
def test_same_seed_same_summary_and_trace():
    f1, s1 = short_flight(seed=900_101)
    f2, s2 = short_flight(seed=900_101)
    strip = lambda s: {k: v for k, v in s.items() if k not in TIMING_KEYS}  # noqa: E731
    assert strip(s1) == strip(s2)
    assert f1.trace.rows == f2.trace.rows
    assert s1["completed"] and s1["distance_m"] >= 8.0
    _, s3 = short_flight(seed=900_102)
    assert strip(s3) != strip(s1)  # another seed, another world


def test_modules_keep_their_rates_in_simulated_time():
    f, s = short_flight(seed=900_103, trailnet_hz=30.0, pilot_hz=20.0)
    mods = s["modules"]
    assert mods["trailnet"]["achieved_rate_hz"] == pytest.approx(30.0, rel=1e-6)
    for name in ("pilot", "safety", "recorder"):
        assert mods[name]["achieved_rate_hz"] == pytest.approx(20.0, rel=1e-6)
    # 3 estimates for every 2 pilot steps over the same span of simulated time
    assert mods["trailnet"]["ticks"] / mods["pilot"]["ticks"] == pytest.approx(1.5, rel=0.01)
    assert s["flight_time_s"] > 0 and s["mean_speed_mps"] == pytest.approx(s["path_length_m"] / s["flight_time_s"], abs=1e-3)


@pytest.mark.slow
def test_safety_pilot_takes_over_and_hands_back_in_flight():
    # a violent injected rotation (60 deg/s for 2 s) throws the vehicle off the trail: the safety pilot must
    # take over, bring it back, and the network must then finish the trail on its own
    f, s = short_flight(seed=900_104, distance_m=25.0, disturbances=((6.0, "left"),), disturbance_rate_dps=60.0)
    assert s["overrides"] >= 1 and s["override_events"][0]["reason"] in ("left corridor", "collision imminent")
    assert 0.0 < s["autonomy_pct"] < 100.0
    assert s["autonomy_pct"] == pytest.approx(100 * (1 - s["override_time_s"] / s["flight_time_s"]), abs=0.01)
    assert s["completed"], s["end_reason"]
    last = f.safety.overrides[-1]
    assert last.end_t is not None and last.end_t < f.end_t  # handed back before the end
    kinds = [e["kind"] for e in f.events]
    assert kinds.index("disturbance_start") < kinds.index("override_start") < kinds.index("override_end")
    # while overriding, the pilot obeyed the teleop channel (operator override precedence)
    assert f.pilot.counters["joy_commands"] > 0


def test_flight_runs_the_network_as_its_weights_ask(tmp_path, monkeypatch):
    """The trail module follows the file's mirror-averaging flag (``--set mirror=`` overrides it), and a
    mirror-averaged network gets one inference thread unless ``threads`` is set or the CPU lacks native bf16
    (docs/flight.md, speed)."""
    import torch

    from trailnav import nets
    from trailnav.deploy.weights import save_weights
    from trailnav.flight import simflight
    from trailnav.flight.simflight import make_estimator

    monkeypatch.setattr(simflight, "native_bf16", lambda: True)

    model = nets.build("giusti", seed=0)
    plain = save_weights(tmp_path / "plain.safetensors", model, "giusti", provenance={})
    flagged = save_weights(tmp_path / "flagged.safetensors", model, "giusti", provenance={},
                           inference={"mirror_average": True})

    def mode(**kw):
        info = make_estimator(FlightConfig(backend="torch-fp32", **kw))[1]
        return info["mirror_average"], info["inference_threads"]

    threads = torch.get_num_threads()  # torch-fp32 sets the process-wide count; put it back for later tests
    try:
        assert mode(model=str(plain)) == (False, None)
        assert mode(model=str(flagged)) == (True, 1)
        assert mode(model=str(flagged), mirror=False) == (False, None)
        assert mode(model=str(flagged), threads=2) == (True, 2)
        monkeypatch.setattr(simflight, "native_bf16", lambda: False)  # f32 network: the runtime's threads
        assert mode(model=str(flagged)) == (True, None)
    finally:
        torch.set_num_threads(threads)


@pytest.mark.slow
def test_a_take_off_off_the_centre_line_and_turned_comes_back_to_the_trail():
    import math

    import numpy as np

    from trailnav.errors import BadInputError

    for sign in (1, -1):
        f, s = short_flight(seed=900_105, distance_m=20.0, start_lateral_m=0.5 * sign, start_yaw_deg=20.0 * sign)
        a = f.trace.arrays()
        assert 0.4 < sign * a["lateral"][0] < 0.8  # navigation starts where it took off (after the climb)
        assert math.degrees(a["yaw_error"][0]) == pytest.approx(20.0 * sign, abs=2.0)
        back = np.flatnonzero(np.abs(a["lateral"]) < 0.15)
        assert len(back) and a["t"][back[0]] - a["t"][0] < 8.0  # steered back to the centre line
        assert s["completed"] and s["autonomy_pct"] == 100.0
    with pytest.raises(BadInputError, match="start_lateral_m"):
        FlightConfig(start_lateral_m=9.0).validate()
    with pytest.raises(BadInputError, match="start_yaw_deg"):
        FlightConfig(start_yaw_deg=float("nan")).validate()
