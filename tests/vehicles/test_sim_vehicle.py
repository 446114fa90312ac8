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
