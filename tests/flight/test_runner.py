"""The runner keeps each module's rate on one clock and orders coinciding ticks by priority."""

import time

import pytest

from trailnav.errors import BadInputError
from trailnav.flight.bus import Bus
from trailnav.flight.runner import Runner, Task


def test_simulated_time_keeps_each_rate():
    calls = {"camera": [], "trailnet": [], "pilot": []}
    advanced = []
    tasks = [Task(name, rate, (lambda n: (lambda t: calls[n].append(t)))(name), priority=p)
             for name, rate, p in (("camera", 30, 0), ("trailnet", 30, 1), ("pilot", 20, 2))]
    stats = Runner(tasks, advance=advanced.append).run(until=10.0)
    assert len(calls["camera"]) == 301 and len(calls["pilot"]) == 201
    for name, rate in (("camera", 30), ("trailnet", 30), ("pilot", 20)):
        ts = calls[name]
        assert all(abs((b - a) - 1 / rate) < 1e-9 for a, b in zip(ts, ts[1:]))
        assert stats.tasks[name].achieved_rate_hz == pytest.approx(rate, rel=1e-9)
    # the world is advanced to each tick before the tick runs, never backwards
    assert advanced == sorted(advanced) and advanced[-1] == pytest.approx(10.0)
    assert stats.sim_s == pytest.approx(10.0)


def test_coinciding_ticks_run_in_priority_order():
    order = []
    tasks = [Task("pilot", 20, lambda t: order.append(("pilot", t)), priority=2),
             Task("camera", 30, lambda t: order.append(("camera", t)), priority=0),
             Task("trailnet", 30, lambda t: order.append(("trailnet", t)), priority=1)]
    Runner(tasks).run(until=0.1)
    at = [name for name, t in order if abs(t - 0.1) < 1e-12]
    assert at == ["camera", "trailnet", "pilot"]
    times = [t for _, t in order]
    assert times == sorted(times)


def test_messages_flow_through_the_bus_within_one_instant():
    bus = Bus()
    seen = []
    bus.subscribe(lambda topic, msg: seen.append(topic))
    got = []
    tasks = [Task("camera", 30, lambda t: bus.publish("frame", t), priority=0),
             Task("trailnet", 30, lambda t: bus.publish("trail", bus.latest("frame")), priority=1),
             Task("pilot", 20, lambda t: got.append((t, bus.latest("trail"))), priority=2)]
    Runner(tasks).run(until=1.0)
    # at t=0.1 the pilot sees the estimate of the frame taken at 0.1 (same instant, lower priority first)
    assert any(abs(t - 0.1) < 1e-12 and abs(est - 0.1) < 1e-12 for t, est in got)
    assert bus.counts["frame"] == 31 and seen.count("trail") == 31


def test_stop_condition_and_continuation():
    n = []
    r = Runner([Task("a", 10, lambda t: n.append(t))])
    s = r.run(stop=lambda: len(n) >= 5)
    assert s.stopped_by == "stop" and len(n) == 5
    r.run(until=1.0)
    assert len(n) == 11 and n[-1] == pytest.approx(1.0)


def test_latency_is_measured():
    r = Runner([Task("slow", 10, lambda t: time.sleep(0.02))])
    s = r.run(until=0.3)
    lat = s.tasks["slow"].summary()["latency_ms"]
    assert 15 <= lat["p50"] <= 200
    assert s.realtime_factor < 20  # 0.3 s simulated in ~0.08 s of sleeps


def test_real_time_mode_follows_the_wall_clock():
    ts = []
    r = Runner([Task("a", 20, lambda t: ts.append(time.monotonic()))], realtime=True)
    s = r.run(until=0.5)
    assert s.wall_s == pytest.approx(0.5, abs=0.15)
    assert 15 <= s.tasks["a"].achieved_rate_hz <= 25


def test_real_time_mode_skips_ticks_a_slow_task_missed():
    r = Runner([Task("slow", 50, lambda t: time.sleep(0.05))], realtime=True)
    s = r.run(until=0.6)
    st = s.tasks["slow"]
    assert st.skipped > 0 and st.over_budget > 0
    assert st.achieved_rate_hz < 30


def test_bad_tasks_are_clear_errors():
    with pytest.raises(BadInputError):
        Task("x", 0, lambda t: None)
    with pytest.raises(BadInputError):
        Runner([Task("x", 1, lambda t: None), Task("x", 2, lambda t: None)])
