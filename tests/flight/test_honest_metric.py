"""The autonomy metric counts every intervention: a hovering network is taken over, a collision fails the flight,
and the summary says what a real drone would not have had (oracle) and which split the world is from."""

import math

import numpy as np
import pytest

pytest.importorskip("trailnav.sim.quadrotor")

from trailnav.flight.simflight import FlightConfig, SimFlight  # noqa: E402
from trailnav.messages import TrailEstimate  # noqa: E402
from trailnav.sim.quadrotor import CollisionEvent  # noqa: E402
from trailnav import splits  # noqa: E402


@pytest.mark.slow
def test_a_network_that_only_hovers_scores_far_below_100():
    # an estimator whose every estimate is unusable: the pilot hovers on the trail (today's metric: 100 %)
    def broken(frame, t):
        return TrailEstimate(t=t, vo=(math.nan, math.nan, math.nan), frame_t=frame.t)
    cfg = FlightConfig(trail="straight", distance_m=6.0, end_margin_m=8.0, seed=splits.world_seed("test", 103),
                       camera_width=32, camera_height=18, video=False, mcap=False, max_time_s=120.0)
    f = SimFlight(cfg, None, estimator=broken, estimator_info={"backend": "broken"})
    s = f.run()
    reasons = {o["reason"] for o in s["override_events"]}
    assert reasons == {"no progress"}, reasons
    assert s["autonomy_pct"] < 20.0 and not s["passed"]
    assert s["completed"]  # the safety pilot flew it to the end, and that time counts against the network
    assert s["oracle"] == []  # a network flight, on the drone's own sensors


def test_a_collision_ends_the_flight_and_it_is_not_completed():
    cfg = FlightConfig(trail="straight", distance_m=10.0, backend="oracle", render=False, video=False, mcap=False,
                       end_margin_m=8.0, seed=splits.world_seed("test", 104))
    holder = {}

    def progress(info):
        f = holder["f"]
        if info["distance_m"] > 3.0 and not f.link.sim.collisions:  # a tree the drone hit at 3 m
            f.link.sim.collisions.append(CollisionEvent(f.link.sim.t, "tree17", "tree", np.zeros(3), 1.0))

    f = holder["f"] = SimFlight(cfg, None, progress=progress)
    s = f.run()
    assert s["end_reason"] == "collision with tree tree17"
    assert not s["completed"] and not s["passed"] and s["collisions"] == 1
    assert s["distance_m"] < 6.0


def test_the_summary_names_its_oracle_inputs_and_the_worlds_split():
    cfg = FlightConfig(trail="straight", distance_m=3.0, backend="oracle", render=False, video=False, mcap=False,
                       end_margin_m=6.0, seed=splits.world_seed("test", 105))
    s = SimFlight(cfg, None).run()
    assert any("ground truth" in o for o in s["oracle"])
    assert (s["split"], s["split_index"], s["seed"]) == ("test", 105, splits.world_seed("test", 105))
    assert s["passed"] == (s["completed"] and s["overrides"] == 0)


def test_the_default_flight_world_is_a_test_world():
    assert splits.split_of(FlightConfig().seed) == "test"
