"""The virtual safety pilot counts overrides correctly on scripted trajectories."""

import math

import numpy as np
import pytest

from trailnav.flight.safety import (Override, SafetyConfig, SafetyPilot, Situation, autonomy_pct,
                                    overridden_time, wrap_angle)
from trailnav.messages import VehicleState


def state(t, x=0.0, y=0.0, yaw=0.0):
    return VehicleState(t=t, position=np.array([x, y, 2.0]), velocity=np.zeros(3),
                        attitude=np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]), armed=True)


def fly_scripted(pilot, lateral_of_t, duration=20.0, rate=20.0, obstacle_of_t=None, width=1.5):
    """A vehicle flying east along the x axis with a scripted lateral offset; returns the action per tick."""
    actions = []
    for k in range(int(duration * rate) + 1):
        t = k / rate
        lat = lateral_of_t(t)
        obs = obstacle_of_t(t) if obstacle_of_t else math.inf
        s = Situation(t=t, lateral_offset=lat, yaw_error=0.0, centre_ahead=np.array([t + 2.0, 0.0]),
                      trail_width=width, obstacle_distance=obs)
        actions.append((t, pilot.update(state(t, x=t, y=lat), s, altitude=2.0)))
    pilot.finish(duration)
    return actions


def test_no_override_on_the_centre_line():
    p = SafetyPilot()
    acts = fly_scripted(p, lambda t: 0.2 * math.sin(t))
    assert p.overrides == [] and all(a is None for _, a in acts)
    assert autonomy_pct(p.overrides, 0.0, 20.0) == 100.0


def test_two_excursions_are_two_overrides_with_their_durations():
    # corridor half-width = 0.75 m (the trail edge); excursions to 1.4 m at t in [3, 5) and [10, 14)
    def lat(t):
        if 3.0 <= t < 5.0 or 10.0 <= t < 14.0:
            return 1.4
        return 0.0
    p = SafetyPilot(SafetyConfig(settle_s=0.5, min_override_s=1.0))
    acts = fly_scripted(p, lat)
    assert [o.reason for o in p.overrides] == ["left corridor", "left corridor"]
    o1, o2 = p.overrides
    assert o1.start_t == pytest.approx(3.0) and o2.start_t == pytest.approx(10.0)
    # back on the centre at 5.0 and 14.0, handed back after settling 0.5 s
    assert o1.end_t == pytest.approx(5.5) and o2.end_t == pytest.approx(14.5)
    assert o1.max_abs_lateral_m == pytest.approx(1.4)
    assert overridden_time(p.overrides, 0, 20) == pytest.approx(2.5 + 4.5)
    assert autonomy_pct(p.overrides, 0, 20) == pytest.approx(100 * (1 - 7.0 / 20))
    active = [t for t, a in acts if a is not None]
    assert min(active) == pytest.approx(3.0) and max(active) < 14.5


def test_override_steers_back_towards_the_centre():
    p = SafetyPilot()
    s = Situation(t=0.0, lateral_offset=1.5, yaw_error=0.0, centre_ahead=np.array([2.0, 0.0]), trail_width=1.5)
    a = p.update(state(0.0, x=0.0, y=1.5), s, altitude=2.0)
    assert a is not None and a.reason == "left corridor"
    assert a.teleop.moves and a.teleop.angular < 0  # vehicle left of the trail: turn right (clockwise)
    assert a.teleop.linear > 0.3
    assert a.setpoint.position[1] < 1.5 and a.setpoint.position[2] == 2.0 and a.setpoint.yaw < 0
    s = Situation(t=0.05, lateral_offset=-1.5, yaw_error=0.0, centre_ahead=np.array([2.0, 0.0]), trail_width=1.5)
    assert p.update(state(0.05, x=0.0, y=-1.5), s, altitude=2.0).teleop.angular > 0


def test_override_lasts_at_least_the_minimum():
    p = SafetyPilot(SafetyConfig(min_override_s=2.0, settle_s=0.0))
    fly_scripted(p, lambda t: 1.2 if 1.0 <= t < 1.1 else 0.0, duration=10)
    assert len(p.overrides) == 1 and p.overrides[0].duration_s == pytest.approx(2.0)


def test_wiggling_at_the_edge_during_an_override_is_still_one_override():
    # in and out of the corridor while being brought back must not count as several overrides
    p = SafetyPilot(SafetyConfig(settle_s=0.5))
    fly_scripted(p, lambda t: (1.1 if int(t * 10) % 2 else 0.9) if 2 <= t < 4 else 0.0, duration=10)
    assert len(p.overrides) == 1


def test_obstacle_close_and_time_to_collision():
    # approaching an obstacle at 2 m/s: from 5 m at t=0; TTC < 1 s once closer than 2 m (t > 1.5)
    p = SafetyPilot()
    acts = fly_scripted(p, lambda t: 0.0, duration=3.0, obstacle_of_t=lambda t: max(5.0 - 2.0 * t, 0.6))
    assert len(p.overrides) == 1 and p.overrides[0].reason == "collision imminent"
    assert 1.3 <= p.overrides[0].start_t <= 1.6
    a = next(a for _, a in acts if a is not None)
    assert a.teleop.linear == pytest.approx(0.5)  # slowed down
    # a stationary obstacle nearer than the clearance triggers at once
    p2 = SafetyPilot()
    fly_scripted(p2, lambda t: 0.0, duration=1.0, obstacle_of_t=lambda t: 0.3)
    assert p2.overrides[0].reason == "obstacle close" and p2.overrides[0].start_t == 0.0


def test_geometric_time_to_collision_is_used_when_given():
    p = SafetyPilot()
    s = Situation(t=0.0, lateral_offset=0.0, yaw_error=0.0, centre_ahead=np.array([2.0, 0.0]), trail_width=1.5,
                  obstacle_distance=1.0, time_to_collision=math.inf)  # passing by a tree 1 m away: no override
    assert p.update(state(0.0), s, altitude=2.0) is None
    s = Situation(t=0.05, lateral_offset=0.0, yaw_error=0.0, centre_ahead=np.array([2.0, 0.0]), trail_width=1.5,
                  obstacle_distance=1.0, time_to_collision=0.6)
    assert p.update(state(0.05), s, altitude=2.0).reason == "collision imminent"


def test_open_override_is_closed_at_the_end_and_disabled_pilot_never_acts():
    p = SafetyPilot()
    fly_scripted(p, lambda t: 2.0 if t > 8 else 0.0, duration=10)
    assert len(p.overrides) == 1 and p.overrides[0].end_t == 10.0
    off = SafetyPilot(SafetyConfig(enabled=False))
    fly_scripted(off, lambda t: 3.0, duration=2)
    assert off.overrides == []


def test_autonomy_clips_to_the_flight_interval():
    ovs = [Override(start_t=-5.0, end_t=2.0, reason="x"), Override(start_t=9.0, end_t=None, reason="y")]
    assert overridden_time(ovs, 0.0, 10.0) == pytest.approx(3.0)
    assert autonomy_pct(ovs, 0.0, 10.0) == pytest.approx(70.0)


def test_wrap_angle():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_override_flies_around_a_blocked_way_back():
    # the way back to the centre (heading -90 deg, south) is blocked; only headings >= 40 deg off it are free
    def clearance(heading):
        off = abs(wrap_angle(heading - (-math.pi / 2)))
        return 3.0 if off >= math.radians(39) else 0.2
    p = SafetyPilot()
    s = Situation(t=0.0, lateral_offset=1.5, yaw_error=0.0, centre_ahead=np.array([0.0, 0.0]), trail_width=1.5,
                  clearance=clearance)
    a = p.update(state(0.0, x=0.0, y=1.5, yaw=-math.pi / 2), s, altitude=2.0)
    turn = math.atan2(a.teleop.angular, a.teleop.linear)
    assert abs(abs(turn) - math.radians(40)) < 1e-6  # the nearest free heading
    assert clearance(wrap_angle(-math.pi / 2 + turn)) == 3.0


def test_too_close_to_a_trunk_side_steps_away_and_waits_for_clearance():
    # on the centre line, heading east, a trunk 0.3 m away to the north-east: step away (to the right, south)
    p = SafetyPilot(SafetyConfig(min_override_s=0.0, settle_s=0.0))
    s = Situation(t=0.0, lateral_offset=0.0, yaw_error=0.0, centre_ahead=np.array([1.0, 0.0]), trail_width=1.5,
                  obstacle_distance=0.3, obstacle_heading=math.radians(45))
    a = p.update(state(0.0), s, altitude=2.0)
    assert a.reason == "obstacle close" and a.teleop.angular < 0  # turns right, away from the trunk
    # out of the trigger distance but inside the hysteresis: still overriding
    s2 = Situation(t=0.05, lateral_offset=0.0, yaw_error=0.0, centre_ahead=np.array([1.0, 0.0]), trail_width=1.5,
                   obstacle_distance=0.5, obstacle_heading=math.radians(90))
    assert p.update(state(0.05), s2, altitude=2.0) is not None
    s3 = Situation(t=0.1, lateral_offset=0.0, yaw_error=0.0, centre_ahead=np.array([1.0, 0.0]), trail_width=1.5,
                   obstacle_distance=0.7, obstacle_heading=math.radians(90))
    assert p.update(state(0.1), s3, altitude=2.0) is None and len(p.overrides) == 1


def _watch_progress(pilot, progress_of_t, duration=20.0, rate=20.0, stop_expected_of_t=None):
    acts = []
    for k in range(int(duration * rate) + 1):
        t = k / rate
        s = Situation(t=t, lateral_offset=0.0, yaw_error=0.0, centre_ahead=np.array([progress_of_t(t) + 1.0, 0.0]),
                      trail_width=1.5, progress_s=progress_of_t(t),
                      stop_expected=bool(stop_expected_of_t and stop_expected_of_t(t)))
        acts.append((t, pilot.update(state(t, x=progress_of_t(t)), s, altitude=2.0)))
    pilot.finish(duration)
    return acts


def test_a_drone_that_hovers_on_the_centre_line_is_taken_over():
    # on the centre line, aligned, but stuck at 10 m: the old metric scored this 100 %
    p = SafetyPilot(SafetyConfig(no_progress_s=5.0))
    _watch_progress(p, lambda t: min(t, 10.0))
    assert [o.reason for o in p.overrides] == ["no progress"]
    # taken over 5 s after the last metre was gained (t = 10), counted from then
    assert p.overrides[0].start_t == pytest.approx(10.0)
    assert autonomy_pct(p.overrides, 0.0, 20.0) == pytest.approx(50.0)


def test_a_no_progress_override_hands_back_only_once_the_drone_is_going_again():
    # stuck from t = 2 to 12 (taken over at ~7), then moving at 1 m/s
    p = SafetyPilot(SafetyConfig(no_progress_s=5.0, hand_back_progress_m=2.0, settle_s=0.5, min_override_s=1.0))
    _watch_progress(p, lambda t: min(t, 2.0) + max(0.0, t - 12.0))
    (ov,) = p.overrides
    assert ov.reason == "no progress" and ov.start_t == pytest.approx(2.0)
    assert ov.end_t == pytest.approx(14.5, abs=0.06)  # 2 m gained at t = 14, then settle_s


def test_an_accepted_stop_is_not_an_intervention():
    # holding for a person on the trail from t = 3 to 15: no takeover; the clock restarts after it
    p = SafetyPilot(SafetyConfig(no_progress_s=5.0))
    _watch_progress(p, lambda t: min(t, 3.0) + max(0.0, t - 15.0), stop_expected_of_t=lambda t: 3.0 <= t < 15.0)
    assert p.overrides == []


def test_without_progress_information_nothing_is_watched():
    p = SafetyPilot(SafetyConfig(no_progress_s=1.0))
    fly_scripted(p, lambda t: 0.0, duration=10.0)
    assert p.overrides == []
