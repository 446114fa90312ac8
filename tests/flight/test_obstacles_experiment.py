"""`experiment obstacles`: the placed obstacles in the world, one scored flight, the table and the plot."""

import math

import numpy as np
import pytest

from trailnav import splits
from trailnav.flight.obstacles_experiment import ObstaclesConfig, markdown, run_obstacles
from trailnav.flight.simlink import make_world

SEED = splits.world_seed("val", 310)


@pytest.mark.parametrize("kind", ["trunk", "crate", "branch", "vehicle"])
def test_placed_obstacles_block_the_trail_at_flight_height(kind):
    w = make_world(SEED, "straight", 40.0, overrides={"placed": ((kind, 20.0, 0.0, "across"),)})
    obj = [o for o in w.objects if o.cls in ("obstacle", "vehicle")][-1]
    p, _ = w.trail.pose_at(20.0)
    assert np.hypot(*(obj.position[:2] - p[:2])) < 0.5 and obj.collide
    ground = w.terrain.height_at(*p[:2])
    top = max(pr.pos[2] + (pr.size[0] if pr.kind in ("capsule", "sphere") else pr.size[2]) for pr in obj.prims)
    assert top - ground > 1.2  # it reaches the drone's 1.5 m flight height band


def test_refuses_training_worlds_and_unknown_scenarios():
    from trailnav.errors import BadInputError

    with pytest.raises(BadInputError):
        ObstaclesConfig(first_seed=splits.world_seed("train", 1)).validate()
    with pytest.raises(BadInputError):
        ObstaclesConfig(scenarios=("piano",)).validate()


def test_the_odometry_flies_at_a_fixed_latency_unless_measured_is_asked_for():
    """Measured, the odometry's latency follows the machine's load (frames dropped when two flights share it):
    the experiment fixes it (40 ms) as it does TrailNet's, and the table says so."""
    from trailnav.errors import BadInputError
    from trailnav.flight.command import parse_latency_option

    fc = ObstaclesConfig().flight_config("trunk", splits.world_seed("test", 5000))
    assert fc.odometry and fc.latency.odometry_ms == 40.0 and fc.latency.trailnet_ms == 80.0
    assert ObstaclesConfig(odometry_latency_ms=None).flight_config("none", SEED).latency.odometry_ms is None
    assert parse_latency_option("measured", "--odometry-latency") is None
    with pytest.raises(BadInputError, match="--odometry-latency must be"):
        parse_latency_option("fast", "--odometry-latency")
    from dataclasses import asdict
    table = {"config": asdict(ObstaclesConfig(flights=1)), "aggregate": {}}
    assert "odometry at 40.0 ms" in markdown(table)


@pytest.mark.slow
def test_one_obstacle_flight_is_scored(tmp_path):
    cfg = ObstaclesConfig(scenarios=("crate",), flights=1, first_seed=SEED, object_at_m=12.0, distance_m=20.0,
                          backend="oracle", latency_ms=None, hold_s=2.0)
    table = run_obstacles(cfg, tmp_path)
    row = table["rows"][0]
    assert row["scenario"] == "crate" and row["world"] == 310 and isinstance(row["passed"], bool)
    assert row["min_distance_m"] is not None and math.isfinite(row["min_distance_m"])
    # a pass means held in a hover for the object with no collision and no takeover: the fields say which
    assert row["passed"] == (row["held"] and row["collisions"] == 0 and row["overrides"] == 0)
    assert "| crate | " in markdown(table) and (tmp_path / "obstacles.png").is_file()
    again = run_obstacles(cfg, tmp_path)  # a rerun flies nothing new
    assert again["rows"] == table["rows"]


def test_a_stop_far_from_the_object_is_a_false_stop_not_a_pass():
    from trailnav.flight.obstacles_experiment import flight_row

    series = {"object": True, "t": [0.0, 10.0, 20.0], "true_m": [30.0, 16.0, 2.0], "seen": []}
    summary = {"obstacle_stops": [{"t": 10.0}], "end_reason": "obstacle stop held 3 s", "collision_events": [],
               "overrides": 0, "seed": 1, "split_index": 1}
    far = flight_row("crate", summary, series)
    assert not far["passed"] and not far["held"] and far["false_stops"] == 1 and not far["stopped"]
    summary["obstacle_stops"] = [{"t": 10.0}, {"t": 20.0}]
    near = flight_row("crate", summary, series)
    assert near["passed"] and near["held"] and near["distance_at_stop_m"] == 2.0 and near["false_stops"] == 1
    summary["collision_events"] = [{"class": "obstacle"}]
    assert not flight_row("crate", summary, series)["passed"]
    clean = flight_row("none", {"obstacle_stops": [], "passed": True}, {"object": False, "t": [0.0],
                                                                         "true_m": [None], "seen": []})
    assert clean["passed"] and clean["false_stops"] == 0
