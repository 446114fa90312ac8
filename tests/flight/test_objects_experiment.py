"""`experiment objects` (flight.objects_experiment): a person placed on the trail, the stop measured against the
ground-truth distance, false stops where nothing stands, the safety pilot accepting a hold in front of a person,
the cache, the report and the one-line errors. TrailNet is the ground-truth oracle here (fast); the detectors
are fixed-answer stand-ins (tests/stand_ins.py)."""

import json

import pytest
from stand_ins import fixed_detector

from trailnav.errors import BadInputError
from trailnav.flight.objects_experiment import ObjectsConfig, run_objects
from trailnav.sim.world import WorldConfig, generate_world

pytestmark = pytest.mark.slow


def _cfg(detector_file, **kw):
    base = dict(scenarios=("person", "none"), flights=1, object_at_m=14.0, distance_m=20.0, detector=str(detector_file),
                detector_backend="torch-fp32", backend="oracle", latency_ms=None, hold_s=2.0)
    return ObjectsConfig(**{**base, **kw})


def test_a_detector_that_always_sees_a_person_stops_in_front_of_one_and_stops_falsely_elsewhere(tmp_path):
    det = fixed_detector(tmp_path / "person.safetensors", True)
    out = tmp_path / "objects"
    table = run_objects(_cfg(det), out)
    person, none = table["rows"]
    assert person["scenario"] == "person" and person["stopped"] and person["held"] and person["passed"]
    assert person["distance_at_stop_m"] > 3.0 and person["collisions"] == 0 and person["false_stops"] == 0
    assert none["stopped"] and none["false_stops"] >= 1 and not none["passed"]
    # the stop's most confident box, whatever the threshold: the fixed person's probability (conf x class, ~0.99)
    assert person["max_candidate_prob"] == pytest.approx(0.99, abs=0.02) and none["max_candidate_prob"] > 0.9
    summary = json.loads((out / "person" / f"seed-{person['seed']}" / "summary.json").read_text())
    assert summary["object_stop_candidates"] and all(p > 0.9 and name == "person"
                                                     for _, p, name in summary["object_stop_candidates"])
    assert set(person["max_candidate_prob_by_class"]) == {"person"}
    assert summary["overrides"] == 0  # the safety pilot accepts a hold with a person ahead on the trail
    assert summary["end_reason"] == "object stop held 2 s"
    assert table["scenarios"]["person"]["passed"] == 1 and table["scenarios"]["none"]["false_stops"] >= 1
    assert table["scenarios"]["none"]["false_stop_flights"] == 1 and table["scenarios"]["person"]["false_stop_flights"] == 0
    assert (out / "objects.png").stat().st_size > 0 and "| person | 1 | 1 | 1 |" in (out / "objects.md").read_text()
    stamp = (out / "person" / f"seed-{person['seed']}" / "summary.json").stat().st_mtime_ns
    again = run_objects(_cfg(det), out)  # cached: nothing flown again
    assert again["rows"] == table["rows"]
    assert (out / "person" / f"seed-{person['seed']}" / "summary.json").stat().st_mtime_ns == stamp


def test_a_blind_detector_does_not_stop_and_the_flight_fails(tmp_path):
    det = fixed_detector(tmp_path / "nothing.safetensors", False)
    table = run_objects(_cfg(det, scenarios=("person",)), tmp_path / "o")
    (row,) = table["rows"]
    assert not row["stopped"] and not row["passed"] and row["max_candidate_prob"] is None


def test_placed_objects_stand_where_asked():
    w = generate_world(5, WorldConfig.preset("straight", length_m=40.0,
                                             placed=(("person", 20.0, 3.5, "across"),)))
    person = w.objects_of("person")[-1]
    tp = w.trail.nearest(person.position[:2])
    assert tp.s == pytest.approx(20.0, abs=0.05) and tp.lateral_offset == pytest.approx(3.5, abs=0.05)


@pytest.mark.parametrize("kw, msg", [
    ({"scenarios": ("ghost",)}, "--scenario must be some of"),
    ({"object_at_m": 30.0}, "--object-at must be"),
    ({"flights": 0}, "--flights must be"),
    ({"detector": "none"}, "needs a detector"),
    ({"stop_min_prob": 1.5}, "object_stop_min_prob must be in"),
])
def test_bad_settings_are_one_line(tmp_path, kw, msg):
    det = fixed_detector(tmp_path / "d.safetensors", False)
    with pytest.raises(BadInputError, match=msg):
        _cfg(det, **kw).validate()
    assert not (tmp_path / "objects").exists()


def _moving_flight(motion, **kw):
    from trailnav.flight.simflight import FlightConfig, SimFlight

    cfg = FlightConfig(trail="straight", distance_m=20.0, backend="oracle", detector="none", video=False, mcap=False,
                       world_overrides={"placed": (("person", 14.0, 0.0, "towards"),)}, placed_motion=motion, **kw)
    return SimFlight(cfg)


def _geom_shift(flight, obj, before):
    import numpy as np

    sim = flight.link.sim
    ids = [i for i, n in enumerate(sim._geom_names) if n and n.startswith(f"{obj.name}_")]
    return np.asarray(sim.model.geom_pos[ids]) - before[ids]


def test_a_person_who_leaves_walks_off_the_trail_once_the_stop_has_held():
    """flight.actors "leave": nothing until the object stop has held placed_leave_after_s, then sideways at
    placed_speed_mps to 6 m from the centre line; the world, the physics geoms and the event follow."""
    import numpy as np

    f = _moving_flight("leave", placed_speed_mps=1.0, placed_leave_after_s=2.0)
    obj, before = f.actor.obj, f.link.sim.model.geom_pos.copy()
    start = obj.position.copy()
    f.actor.tick(0.0, f)
    f.object_stops.append({"t": 0.5})
    f._object_stop = "person ahead (box 0.30 of frame height)"
    f.actor.tick(2.0, f)
    assert np.allclose(obj.position, start)  # the stop has held 1.5 s of 2
    for k in range(1, 130):
        f.actor.tick(2.5 + 0.05 * k, f)
    tp = f.trail.nearest(obj.position[:2])
    assert abs(tp.lateral_offset) == pytest.approx(6.0, abs=1e-4) and tp.s == pytest.approx(14.0, abs=0.05)
    assert [e["kind"] for e in f.events] == ["object_leaves", "object_off_trail"]
    shift = _geom_shift(f, obj, before)
    assert np.allclose(shift[:, :2], (obj.position - start)[:2], atol=1e-9)  # the drone can hit it where it is


def test_a_walking_person_walks_along_the_trail_from_the_start_of_navigation():
    f = _moving_flight("walk", placed_speed_mps=0.5)
    obj = f.actor.obj
    f.actor.tick(1.0, f)
    assert f.actor.s == pytest.approx(14.0, abs=0.01)  # no navigation yet: standing
    f.nav_t0 = 1.0
    for k in range(1, 41):
        f.actor.tick(1.0 + 0.05 * k, f)
    assert f.actor.s == pytest.approx(15.0, abs=0.01)  # 2 s at 0.5 m/s
    assert f.trail.nearest(obj.position[:2]).s == pytest.approx(15.0, abs=0.05)
    assert f.actor.position_at([0.0, 3.0]).tolist()[1] == pytest.approx(list(obj.position[:2]))


def test_a_per_class_threshold_reaches_the_pilot(tmp_path):
    det = fixed_detector(tmp_path / "person.safetensors", True)  # a person at ~0.99 everywhere
    out = tmp_path / "objects"
    table = run_objects(_cfg(det, scenarios=("person",), class_min_prob={"person": 1.0}), out)
    row = table["rows"][0]
    assert not row["stopped"] and row["max_candidate_prob_by_class"]["person"] > 0.9  # seen, but under its own 1.0
    summary = json.loads((out / "person" / f"seed-{row['seed']}" / "summary.json").read_text())
    assert summary["object_stop_class_min_prob"] == {"person": 1.0}
    assert "(person 1)" in (out / "objects.md").read_text()
    with pytest.raises(BadInputError, match="not a VOC class"):
        _cfg(det, class_min_prob={"deer": 0.3}).validate()


def test_the_table_says_which_lateral_rule_the_flights_flew_under():
    """The header names the pilot's far limit only where it is tighter than the lateral limit asked for."""
    from dataclasses import asdict

    from trailnav.flight.objects_experiment import markdown

    def header(lateral_m):
        return markdown({"config": asdict(ObjectsConfig(lateral_m=lateral_m)), "scenarios": {}}).splitlines()[0]

    assert "within 2 m of the drone's heading and turning line (1 m beyond 7 m ahead)" in header(2.0)
    assert "within 0.5 m of the drone's heading and turning line," in header(0.5)
    assert "within" not in header(None)
