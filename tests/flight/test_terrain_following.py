"""Terrain following in simulated flights from the downward range finder alone: over hills the link holds the
pilot's height above the ground from the odometry's height minus the Lidar's reading, holds its estimate through
dropouts, and never asks the terrain map during the flight."""

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from trailnav.control.frames import wrap_angle  # noqa: E402
from trailnav.control.loop import PilotLoop  # noqa: E402
from trailnav.flight import simlink  # noqa: E402
from trailnav.flight.oracle import OracleConfig, oracle_estimate  # noqa: E402


class FlightCfg:
    beta1_deg, beta2_deg, waypoint_distance_m, pilot_hz, altitude_m = 10.0, 10.0, 2.0, 20.0, 1.5


def no_map(*_):
    raise AssertionError("the flight loop asked the terrain map")


@pytest.fixture(scope="module")
def hill_flight():
    """45 s along a 70 m trail over 6 m hills (the long trail's terrain), with a 1.5 s range finder outage."""
    world = simlink.make_world(11, "long", 70.0)
    link = simlink.SimLink(world, seed=11, with_camera=False)
    p, yaw = world.trail.pose_at(3.0)
    link.reset(p, yaw)
    link.settle(1.0)  # (before the flight: the true ground is allowed here)
    pilot = simlink.make_pilot(FlightCfg, climb_m=FlightCfg.altitude_m - link.height_above_ground())
    loop = PilotLoop(pilot, link, request_interval_s=0.25)
    link.sim.ground_height = no_map  # from here on nothing may look at the map
    ground = world.terrain.height_at  # the test's own ground truth
    pilot.start()
    rf = link.vehicle.rangefinder
    normal_cfg, outage_cfg = rf.cfg, dataclasses.replace(rf.cfg, dropout_rate=1.0)
    t, t_nav, rows, outage = link.sim.t, None, [], None
    for _ in range(45 * 20):
        t += 0.05
        link.advance(t)
        if t_nav is not None and outage is None and t - t_nav > 15.0:
            outage = (t, t + 1.5)
        rf.cfg = outage_cfg if outage and outage[0] <= t < outage[1] else normal_cfg
        truth = link.true_state()
        tp = world.trail.nearest(truth.position[:2])
        loop.tick(t, trail=oracle_estimate(t, wrap_angle(truth.yaw - tp.tangent_yaw), tp.lateral_offset,
                                           OracleConfig()))
        if pilot.mode == "navigate":
            t_nav = t if t_nav is None else t_nav
            x, y, z = truth.position
            rows.append((t, z - ground(x, y), pilot.altitude - link._ground0, link.terrain.ground_z, ground(x, y),
                         link.last_state.position[2]))
    return link, pilot, np.array(rows), outage


@pytest.mark.slow
def test_height_above_ground_held_from_the_range_finder(hill_flight):
    link, pilot, rows, outage = hill_flight
    assert pilot.mode == "navigate" and not link.collisions()
    t, hag, target, est, ground = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4]
    steady = (t > t[0] + 5.0) & ~((t >= outage[0]) & (t < outage[1] + 3.0))
    assert np.ptp(ground[steady]) > 2.0  # real hills under the path: holding absolute height would be metres off
    # The ground estimate (odometry height - tilted range) is within centimetres of the true ground under the
    # vehicle (measured, seed 11: p95 5 cm, worst 12 cm: the odometry's 2 cm height noise, the Lidar's 1.5 cm and
    # the physics height field's 1 m grid against the smooth terrain function)
    est_err = np.abs(est[steady] - ground[steady])
    assert np.percentile(est_err, 95) < 0.08 and est_err.max() < 0.2
    # The height above ground follows the pilot's target with PX4's lag behind the moving ground (a position
    # loop with MPC_Z_P 1 trails a ground rising at r m/s by about r metres); measured on seed 11: sd 0.17 m,
    # worst 0.38 m, lowest 1.1 m above the ground
    err = hag[steady] - target[steady]
    assert np.std(err) < 0.3 and np.abs(err).max() < 0.75
    assert hag[steady].min() > 0.7


@pytest.mark.slow
def test_estimate_held_through_a_range_finder_outage(hill_flight):
    link, _, rows, outage = hill_flight
    t, est = rows[:, 0], rows[:, 3]
    during = (t >= outage[0] + 0.1) & (t < outage[1])
    assert np.ptp(est[during]) == 0.0  # no reading: the last estimate, unchanged
    after = (t >= outage[1] + 0.3) & (t < outage[1] + 3.0)
    assert np.abs(est[after] - rows[after, 4]).max() < 0.2  # back on the sensor once returns come back
    s = link.sensor_stats()
    assert s["terrain_following"] and s["longest_gap_s"] >= 1.45
    assert s["dropouts"] >= 150 and s["readings"] > 3000  # 100 Hz in flight, the outage's samples among them
    assert s["estimate_held"] >= 30 and s["estimate_updates"] > s["estimate_held"]


@pytest.mark.slow
def test_no_ground_truth_in_the_flight_loop(hill_flight):
    link, _, rows, _ = hill_flight
    assert link.oracle_inputs() == []
    # what the pilot sees as its height is the range-derived height above the take-off ground
    pilot_z, hag = rows[:, 5], rows[:, 1]
    assert np.percentile(np.abs(pilot_z - link._ground0 - hag), 95) < 0.1


def test_flat_world_reports_the_range_without_terrain_following():
    world = simlink.make_world(3, "straight", 30.0)
    link = simlink.SimLink(world, seed=3, with_camera=False)
    assert not link.terrain_following
    p, yaw = world.trail.pose_at(3.0)
    link.reset(p + [0.0, 0.0, 2.0], yaw)
    link.advance(link.sim.t + 0.1)  # falling, disarmed, from 2 m
    s = link.state()
    truth = link.true_state()
    down = truth.position[2] - 0.05 - world.terrain.height_at(*truth.position[:2])
    assert s.range_m == pytest.approx(down, abs=0.08)
    assert s.position[2] == pytest.approx(truth.position[2], abs=0.1)  # no terrain shift on flat ground
    assert link.sensor_stats() == {"terrain_following": False, **link.vehicle.rangefinder.stats()}
    assert math.isfinite(link.sensor_stats()["longest_gap_s"])
