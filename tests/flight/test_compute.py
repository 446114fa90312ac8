"""Compute latency in simulated time: a module takes the newest input when free and delivers after its compute
time, stamped with the input's capture time (flight.compute), and flights obey it."""

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.flight.compute import DelayedCompute, LatencyConfig


@dataclass(frozen=True)
class Frame:
    t: float


def run(module, hz=30.0, until=1.0, poll_hz=None):
    """Frames at ``hz``, polled at every frame and (optionally) at ``poll_hz``; returns (delivery, capture)."""
    times = sorted({round(k / hz, 9) for k in range(int(until * hz) + 1)}
                   | ({round(k / poll_hz, 9) for k in range(int(until * poll_hz) + 1)} if poll_hz else set()))
    frames = {round(k / hz, 9) for k in range(int(until * hz) + 1)}
    out = []
    for t in times:
        if t in frames:
            module.offer(Frame(t))
        out += [(d, item.t) for d, item, _ in module.poll(t)]
    return out


def test_fixed_latency_takes_the_newest_frame_when_free():
    m = DelayedCompute(lambda f: (f.t, 0.0), latency_s=0.08)
    out = run(m, until=0.5)
    # frame 0 -> 0.08; free at 0.08, the newest frame then is 2/30 (0.0667) -> 0.16; then 5/30 at 0.16 -> 0.24 ...
    assert out[:3] == [(pytest.approx(0.08), 0.0), (pytest.approx(0.16), pytest.approx(2 / 30)),
                       (pytest.approx(0.24), pytest.approx(4 / 30))]
    assert all(d - c >= 0.08 - 1e-9 for d, c in out)
    assert m.dropped > 0  # the frames that came while it was busy and were overtaken


def test_measured_latency_is_each_calls_compute_time():
    m = DelayedCompute(lambda f: (f.t, 0.05), latency_s=None)
    out = run(m, until=0.3)
    assert out[0] == (pytest.approx(0.05), 0.0)
    # free at 0.05: the newest frame is 1/30, done at 0.10, when frame 3/30 has just come
    assert [round(c * 30) for _, c in out[:3]] == [0, 1, 3]
    assert m.compute_s[:3] == [0.05, 0.05, 0.05]


def test_zero_latency_delivers_every_frame_at_its_capture_time():
    m = DelayedCompute(lambda f: (f.t, 0.0), latency_s=0.0)
    out = run(m, until=0.5)
    assert [d for d, _ in out] == pytest.approx([c for _, c in out]) and len(out) == 16 and m.dropped == 0


def test_a_thread_gives_the_same_deliveries():
    with ThreadPoolExecutor(1) as ex:
        threaded = run(DelayedCompute(lambda f: (f.t, 0.04), None, ex), until=0.6, poll_hz=20.0)
    inline = run(DelayedCompute(lambda f: (f.t, 0.04), None), until=0.6, poll_hz=20.0)
    assert threaded == inline and len(inline) > 5


def test_bad_latency_is_one_line():
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(BadInputError, match="latency.trailnet_ms"):
            LatencyConfig(trailnet_ms=bad).validate()


# ---------------------------------------------------------------- in a flight
pytest.importorskip("trailnav.sim.quadrotor")

from trailnav.flight.simflight import FlightConfig, SimFlight  # noqa: E402


def oracle_flight(**kw):
    base = dict(trail="straight", distance_m=6.0, backend="oracle", render=False, video=False, mcap=False,
                end_margin_m=8.0, seed=20_000_000_101)
    base.update(kw)
    f = SimFlight(FlightConfig(**base), None)
    return f, f.run()


def test_a_flight_delivers_estimates_after_the_set_latency():
    _, s0 = oracle_flight()
    _, s150 = oracle_flight(latency=LatencyConfig(trailnet_ms=150.0))
    t0, t150 = s0["modules"]["trailnet"], s150["modules"]["trailnet"]
    assert t0["capture_to_delivery_ms"]["p50"] == pytest.approx(0.0, abs=1e-6)
    # compute time plus the wait for the module to get free (less than a frame period)
    assert 150.0 - 1e-6 <= t150["capture_to_delivery_ms"]["p50"] <= 150.0 + 1000 / 30
    assert t150["estimates_per_s"] == pytest.approx(1 / 0.15, rel=0.03)  # busy 150 ms per estimate
    assert t0["estimates_per_s"] == pytest.approx(30.0, rel=0.03)
    assert s150["latency"] == {"trailnet": "fixed 150 ms"} and s0["completed"] and s150["completed"]


def test_the_pilot_sees_capture_times():
    seen = []
    f = SimFlight(FlightConfig(trail="straight", distance_m=3.0, backend="oracle", render=False, video=False,
                               mcap=False, end_margin_m=6.0, seed=20_000_000_102,
                               latency=LatencyConfig(trailnet_ms=80.0)), None)
    f.bus.subscribe(lambda topic, msg: seen.append(msg) if topic == "/trail/estimate" else None)
    f.run()
    # an oracle "frame" is a 30 Hz tick: capture times on that grid, each delivered 80 ms after it was started
    caps = np.array([m.t for m in seen])
    assert np.allclose(caps * 30, np.round(caps * 30), atol=1e-6) and all(m.frame_t == m.t for m in seen)
    assert all(0.08 - 1e-9 <= m.latency_s <= 0.08 + 1 / 30 for m in seen)
