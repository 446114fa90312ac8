"""PX4's commander rules on the real QuadrotorSim, in simulated time (no wall clock, fast)."""

import numpy as np
import pytest

from trailnav.vehicles.autopilot import (MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_TEMPORARILY_REJECTED,
                                         AutopilotConfig, AutopilotEmulator)


def stream(ap, seconds, rate_hz, position=None, yaw=0.0):
    n = int(round(seconds * rate_hz))
    for _ in range(n):
        p = np.asarray(ap.sim.true_state().position) if position is None else position
        ap.setpoint(position=p, yaw=yaw)
        ap.step(1.0 / rate_hz)


def airborne(ap, z=1.5):
    stream(ap, 1.0, 20)
    assert ap.command_mode("OFFBOARD")[0] == MAV_RESULT_ACCEPTED
    assert ap.command_arm(True)[0] == MAV_RESULT_ACCEPTED
    stream(ap, 4.0, 20, position=np.array([0.0, 0.0, z]))
    assert not ap.landed and ap.sim.true_state().position[2] == pytest.approx(z, abs=0.15)


def test_offboard_refused_without_stream(sim):
    ap = AutopilotEmulator(sim)
    result, text = ap.command_mode("OFFBOARD")
    assert result == MAV_RESULT_TEMPORARILY_REJECTED and "not available" in text
    assert ap.mode == "AUTO.LOITER"


def test_offboard_needs_more_than_2hz(sim):
    ap = AutopilotEmulator(sim)
    stream(ap, 2.0, 2)  # exactly 2 Hz: not enough
    assert ap.command_mode("OFFBOARD")[0] != MAV_RESULT_ACCEPTED
    stream(ap, 1.0, 4)
    assert ap.command_mode("OFFBOARD")[0] == MAV_RESULT_ACCEPTED and ap.mode == "OFFBOARD"


def test_stale_stream_refused(sim):
    ap = AutopilotEmulator(sim)
    stream(ap, 1.0, 20)
    ap.step(0.6)  # the newest setpoint is 0.6 s old
    assert ap.command_mode("OFFBOARD")[0] != MAV_RESULT_ACCEPTED


def test_offboard_flight_and_failsafe_hold(sim):
    ap = AutopilotEmulator(sim)
    airborne(ap)
    held = sim.true_state().position.copy()
    for _ in range(9):
        ap.step(0.05)  # 0.45 s of silence: still OFFBOARD
    assert ap.mode == "OFFBOARD"
    ap.step(0.1)
    assert ap.mode == "AUTO.LOITER" and any("offboard signal lost" in e for _, e in ap.events)
    for _ in range(40):
        ap.step(0.05)
    assert sim.true_state().position == pytest.approx(held, abs=0.3)  # holds where it was
    assert ap.armed and not ap.landed


def test_failsafe_land_then_auto_disarm(sim):
    ap = AutopilotEmulator(sim, AutopilotConfig(failsafe="land"))
    airborne(ap, z=1.0)
    ap.step(0.6)
    assert ap.mode == "AUTO.LAND"
    for _ in range(200):
        ap.step(0.05)
        if not ap.armed:
            break
    assert ap.landed and not ap.armed
    assert any("auto disarm on land" in e for _, e in ap.events)


def test_arming_rules(sim):
    ap = AutopilotEmulator(sim)
    assert ap.command_mode("POSCTL")[0] == MAV_RESULT_DENIED  # no RC
    stream(ap, 1.0, 20)
    ap.command_mode("OFFBOARD")
    ap.command_arm(True)
    stream(ap, 3.0, 20, position=np.array([0.0, 0.0, 1.5]))
    assert ap.command_arm(False)[0] == MAV_RESULT_DENIED and ap.armed  # not in the air
    assert ap.command_arm(False, force=True)[0] == MAV_RESULT_ACCEPTED and not ap.armed


def test_preflight_auto_disarm(sim):
    ap = AutopilotEmulator(sim, AutopilotConfig(preflight_disarm_s=2.0))
    assert ap.command_arm(True)[0] == MAV_RESULT_ACCEPTED  # on the ground in Hold
    for _ in range(30):
        ap.step(0.1)
    assert not ap.armed and any("preflight" in e for _, e in ap.events)


def test_nan_setpoint_ignored(sim):
    ap = AutopilotEmulator(sim)
    ap.setpoint(position=np.array([np.nan, 0, 1]), yaw=0.0)
    assert not ap.offboard_stream_ok()
    ap.step(0.05)  # and the simulator never sees it


def test_velocity_setpoints_fly_at_that_velocity(sim):
    ap = AutopilotEmulator(sim)
    airborne(ap, z=1.5)
    x0 = sim.true_state().position.copy()
    for _ in range(80):  # 4 s at 1 m/s east (ENU +x), as a velocity-only SET_POSITION_TARGET would give
        ap.setpoint(velocity=np.array([1.0, 0.0, 0.0]), yaw=0.0)
        ap.step(0.05)
    moved = sim.true_state().position - x0
    assert 2.5 < moved[0] < 4.4 and abs(moved[1]) < 0.3 and abs(moved[2]) < 0.3  # from rest: some lag
    assert sim.true_state().velocity[0] == pytest.approx(1.0, abs=0.25)


def run_for(ap, seconds, until=None, dt=0.05):
    for _ in range(int(round(seconds / dt))):
        ap.step(dt)
        if until is not None and until():
            return True
    return until is None


def test_return_climbs_to_its_height_flies_home_and_lands_there(sim):
    ap = AutopilotEmulator(sim, AutopilotConfig(rtl_return_altitude_m=3.0))
    assert ap.arm_refusal() is None
    assert ap.command_mode("AUTO.RTL")[0] == MAV_RESULT_DENIED  # nothing to return from on the ground
    airborne(ap, z=1.5)
    home = ap.home.copy()
    stream(ap, 4.0, 20, position=home + np.array([3.0, -2.0, 1.5]))
    assert ap.command_mode("AUTO.RTL")[0] == MAV_RESULT_ACCEPTED
    climbed_at = None
    for k in range(600):
        ap.step(0.05)
        p = sim.true_state().position
        if climbed_at is None and p[2] > home[2] + 2.8:
            climbed_at = p.copy()
        if ap.landed:
            break
    assert climbed_at is not None and np.hypot(*(climbed_at[:2] - home[:2] - [3.0, -2.0])) < 0.6  # up first
    assert ap.landed and np.hypot(*(sim.true_state().position[:2] - home[:2])) < 0.6  # down at home
    assert any("RTL: landing at home" in e for _, e in ap.events)


def test_reposition_flies_to_the_point_in_hold_and_takeoff_takes_a_higher_altitude(sim):
    ap = AutopilotEmulator(sim)
    assert ap.command_reposition(np.array([1.0, 1.0, 2.0]))[0] == MAV_RESULT_DENIED  # not flying
    assert ap.command_arm(True)[0] == MAV_RESULT_ACCEPTED
    assert ap.command_takeoff(4.0)[0] == MAV_RESULT_ACCEPTED
    assert run_for(ap, 10.0, until=lambda: ap.mode == "AUTO.LOITER")
    assert sim.true_state().position[2] == pytest.approx(ap.home[2] + 4.0, abs=0.25)
    target = np.array([2.0, -1.0, 3.0])
    assert ap.command_reposition(target, yaw=0.5)[0] == MAV_RESULT_ACCEPTED and ap.mode == "AUTO.LOITER"
    assert run_for(ap, 10.0, until=lambda: np.linalg.norm(sim.true_state().position - target) < 0.2)
    assert ap.command_reposition(np.array([np.nan, 0.0, 2.0]))[0] == MAV_RESULT_DENIED


def test_takeoff_below_the_minimum_uses_mis_takeoff_alt(sim):
    ap = AutopilotEmulator(sim, AutopilotConfig(takeoff_altitude_m=2.0))
    ap.command_arm(True)
    assert ap.command_takeoff(0.5)[0] == MAV_RESULT_ACCEPTED
    assert any("minimum takeoff altitude" in e for _, e in ap.events)
    assert run_for(ap, 10.0, until=lambda: ap.mode == "AUTO.LOITER")
    assert sim.true_state().position[2] == pytest.approx(ap.home[2] + 2.0, abs=0.25)
