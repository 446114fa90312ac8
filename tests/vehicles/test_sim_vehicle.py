"""The pilot flying the real QuadrotorSim through SimulatedVehicle, in simulated time."""

import math

import numpy as np
import pytest

from trailnav.control.loop import PilotLoop
from trailnav.control.pilot import LANDED, NAVIGATE, Pilot, PilotConfig
from trailnav.messages import TrailEstimate
from trailnav.vehicles.sim import SimulatedVehicle

ROT_L = [0.932, 0.060, 0.006, 0.080, 0.848, 0.071]


def fly(sim, probs, seconds, odometry=False):
    v = SimulatedVehicle(sim, odometry=odometry)
    pilot = Pilot(PilotConfig(takeoff_altitude_m=1.5))
    pilot.start()
    loop = PilotLoop(pilot, v)
    track = []
    for _ in range(int(seconds * 20)):
        t = v.clock()
        loop.tick(t, trail=TrailEstimate.from_raw(t, probs))
        v.step(0.05)
        track.append((pilot.mode, sim.true_state().position.copy(), sim.true_state().yaw))
    return v, pilot, loop, track


def test_takeoff_and_straight_flight(sim):
    v, pilot, loop, track = fly(sim, [0, 1, 0, 0, 1, 0], 10.0)
    assert [r for _, r, _ in loop.requests][:2] == ["offboard", "arm"]
    assert pilot.mode == NAVIGATE
    p = track[-1][1]
    assert p[0] > 8.0 and abs(p[1]) < 0.5  # east along +x (yaw 0)
    assert p[2] == pytest.approx(pilot.altitude, abs=0.2) and pilot.altitude > 1.1
    speeds = [np.linalg.norm(b[1][:2] - a[1][:2]) * 20 for a, b in zip(track[-40:], track[-39:])]
    assert 1.0 < np.mean(speeds) < 2.5  # a 2 m carrot commands roughly 1-2 m/s


def test_rot_l_turns_the_vehicle_right(sim):
    v, pilot, loop, track = fly(sim, ROT_L, 8.0)
    yaws = [y for m, _, y in track if m == NAVIGATE]
    assert yaws[-1] < yaws[0] - math.radians(20)  # clockwise: right
    assert track[-1][1][1] < -0.5  # heading east, a right turn goes south (-y)


def test_land_and_disarm(sim):
    v, pilot, loop, track = fly(sim, [0, 1, 0, 0, 1, 0], 6.0)
    pilot.land()
    for _ in range(20 * 10):
        loop.tick(v.clock(), trail=TrailEstimate.from_raw(v.clock(), [0, 1, 0, 0, 1, 0]))
        v.step(0.05)
        if pilot.mode == LANDED:
            break
    assert pilot.mode == LANDED and sim.landed
    assert not sim.collisions  # a landing, not a crash


def test_setpoints_are_flown_in_the_estimate_frame():
    """PX4 tracks setpoints on its own estimate: with odometry 1 m off to the left, a vehicle told to fly
    straight ahead of its estimated pose still flies where its nose points (no crabbing by atan(1/2))."""
    from trailnav.sim.quadrotor import QuadrotorConfig, QuadrotorSim

    sim = QuadrotorSim(world=None, config=QuadrotorConfig(pos_drift_mps=0.0, yaw_drift_rad_per_s=0.0), seed=0)
    sim.reset(np.array([0.0, 0.0, 0.0]), 0.0)
    sim._odo_pos_err[:2] = (0.0, 1.0)  # the estimate says 1 m further north than the truth
    try:
        v, pilot, loop, track = fly(sim, [0, 1, 0, 0, 1, 0], 12.0, odometry=True)
        assert pilot.mode == NAVIGATE
        (_, p0, _), (_, p1, yaw) = track[-40], track[-1]
        heading = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
        assert abs(heading - yaw) < math.radians(4)  # it moves along its nose
        assert abs(yaw) < math.radians(4) and abs(p1[1]) < 0.3  # ... east, on the line it started on
    finally:
        sim.close()
