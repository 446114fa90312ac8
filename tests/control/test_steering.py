"""The controller formula against redtail-spec section 10 (the worked table) and the waypoint geometry."""

import math

import numpy as np
import pytest

from trailnav.control.frames import quat_from_euler, quat_from_yaw
from trailnav.control.steering import AngleFilter, SteeringConfig, body_command, next_waypoint, turn_angle
from trailnav.messages import TrailEstimate, VehicleState

VECTORS = {
    "rot_l": [0.932, 0.060, 0.006, 0.080, 0.848, 0.071],
    "rot_c": [0.040, 0.958, 0.001, 0.488, 0.375, 0.135],
    "rot_r": [0.000, 0.027, 0.971, 0.036, 0.407, 0.555],
    "tran_l": [0.011, 0.988, 0.000, 0.981, 0.008, 0.009],
    "tran_r": [0.000, 0.855, 0.144, 0.013, 0.031, 0.954],
    "LB": [0, 0, 1, 0, 1, 0],
    "RB": [1, 0, 0, 0, 1, 0],
}
# theta (deg), lin, ang, waypoint offset (x fwd, y left) with beta1 = beta2 = 10, 2 m (spec section 10)
TABLE = {
    "rot_l": (-9.3686, 0.98666, -0.16279, (1.9733, -0.3256)),
    "rot_c": (-3.9275, 0.99765, -0.06849, (1.9953, -0.1370)),
    "rot_r": (14.9299, 0.96624, 0.25764, (1.9325, 0.5153)),
    "tran_l": (-9.8496, 0.98526, -0.17106, (1.9705, -0.3421)),
    "tran_r": (10.8703, 0.98206, 0.18859, (1.9641, 0.3772)),
    "LB": (10.0, 0.98481, 0.17365, (1.9696, 0.3473)),
    "RB": (-10.0, 0.98481, -0.17365, (1.9696, -0.3473)),
}
BETA15 = {"rot_l": -14.0530, "rot_c": -5.8912, "rot_r": 22.3948, "tran_l": -14.7744, "tran_r": 16.3054}


def state_at(pos=(0.0, 0.0, 1.5), q=(1.0, 0.0, 0.0, 0.0)):
    return VehicleState(t=0.0, position=np.array(pos, float), velocity=np.zeros(3), attitude=np.array(q, float),
                        armed=True, mode="OFFBOARD", landed=False)


@pytest.mark.parametrize("name", list(TABLE))
def test_worked_table(name):
    theta, lin, ang, (wx, wy) = TABLE[name]
    est = TrailEstimate.from_raw(0.0, VECTORS[name])
    a = turn_angle(est, SteeringConfig())
    assert math.degrees(a) == pytest.approx(theta, abs=1e-3)
    assert body_command(a) == pytest.approx((lin, ang), abs=1e-4)
    wp, yaw = next_waypoint(state_at(), a, SteeringConfig(), altitude=1.5)
    assert wp[:2] == pytest.approx([wx, wy], abs=1e-3)
    assert wp[2] == 1.5
    assert yaw == pytest.approx(a, abs=1e-9)  # the new yaw = current yaw (0) + theta: it faces the waypoint


@pytest.mark.parametrize("name", list(BETA15))
def test_rover_betas(name):
    a = turn_angle(TrailEstimate.from_raw(0.0, VECTORS[name]), SteeringConfig(beta1_deg=15, beta2_deg=15))
    assert math.degrees(a) == pytest.approx(BETA15[name], abs=1e-3)


def test_renormalisation_changes_the_result():
    # rot_l's orientation head sums to 0.998: 10*(0.006-0.932)/0.998 = -9.2786; lateral 10*(0.071-0.080)/0.999
    est = TrailEstimate.from_raw(0.0, VECTORS["rot_l"])
    only_vo = turn_angle(est, SteeringConfig(beta2_deg=0.0))
    assert math.degrees(only_vo) == pytest.approx(-9.2786, abs=1e-4)
    assert math.degrees(only_vo) != pytest.approx(-9.26, abs=1e-3)  # the un-normalised value
    only_lo = turn_angle(est, SteeringConfig(beta1_deg=0.0))
    assert math.degrees(only_lo) == pytest.approx(-0.0901, abs=1e-4)
    # scaling a head by any factor changes nothing
    scaled = TrailEstimate(0.0, tuple(3 * v for v in est.vo), tuple(0.5 * v for v in est.lo))
    assert turn_angle(scaled) == pytest.approx(turn_angle(est), abs=1e-12)


def test_clamp_to_90_degrees():
    est = TrailEstimate.from_raw(0.0, [1, 0, 0, 1, 0, 0])
    assert math.degrees(turn_angle(est, SteeringConfig(beta1_deg=60, beta2_deg=60))) == pytest.approx(-90.0)
    est = TrailEstimate.from_raw(0.0, [0, 0, 1, 0, 0, 1])
    assert math.degrees(turn_angle(est, SteeringConfig(beta1_deg=60, beta2_deg=60))) == pytest.approx(90.0)


def test_filter():
    f = AngleFilter(0.5)
    assert math.degrees(f.update(math.radians(10.0))) == pytest.approx(5.0)
    assert math.degrees(f.update(math.radians(10.0))) == pytest.approx(7.5)
    f.reset()
    assert f.value == 0.0
    assert AngleFilter(1.0).update(0.3) == 0.3  # k = 1: off, redtail's default
    assert SteeringConfig().filter_innov_coeff == 1.0


def test_three_class_network_has_no_lateral_term():
    est = TrailEstimate.from_raw(0.0, VECTORS["rot_l"][:3])
    assert not est.has_lateral
    assert math.degrees(turn_angle(est)) == pytest.approx(-9.2786, abs=1e-4)


def test_rot_l_turns_right_rot_r_turns_left():
    assert turn_angle(TrailEstimate.from_raw(0.0, VECTORS["rot_l"])) < 0  # clockwise = right
    assert turn_angle(TrailEstimate.from_raw(0.0, VECTORS["rot_r"])) > 0


def test_unnormalisable_raises():
    with pytest.raises(ValueError):
        turn_angle(TrailEstimate.from_raw(0.0, [0, 0, 0, 0, 1, 0]))
    with pytest.raises(ValueError):
        turn_angle(TrailEstimate.from_raw(0.0, [math.nan, 0.5, 0.5, 0, 1, 0]))


def test_bad_config_rejected():
    with pytest.raises(ValueError):
        SteeringConfig(beta1_deg=100)
    with pytest.raises(ValueError):
        SteeringConfig(filter_innov_coeff=0.0)


def test_waypoint_rotates_with_heading_and_position():
    yaw0 = math.radians(120.0)
    st = state_at(pos=(5.0, -3.0, 2.2), q=quat_from_yaw(yaw0))
    a = math.radians(-20.0)
    wp, yaw = next_waypoint(st, a, SteeringConfig(waypoint_distance_m=3.0), altitude=1.7)
    expect = np.array([5.0 + 3 * math.cos(yaw0 + a), -3.0 + 3 * math.sin(yaw0 + a), 1.7])
    assert wp == pytest.approx(expect, abs=1e-9)
    assert yaw == pytest.approx(yaw0 + a, abs=1e-9)
    assert float(np.linalg.norm(wp[:2] - st.position[:2])) == pytest.approx(3.0)


def test_waypoint_uses_full_attitude():
    # pitched nose-down by 30 deg: redtail rotates the body vector by the full attitude, so the horizontal
    # distance shrinks to 2 cos 30; z is still overwritten by the held altitude
    st = state_at(q=quat_from_euler(0.0, math.radians(30.0), 0.0))
    wp, yaw = next_waypoint(st, 0.0, SteeringConfig(), altitude=1.5)
    assert wp[0] == pytest.approx(2 * math.cos(math.radians(30.0)), abs=1e-9)
    assert wp[2] == 1.5 and yaw == pytest.approx(0.0)
    # rolled 90 deg: a left turn's y component is rotated into z, so the waypoint is only forward
    st = state_at(q=quat_from_euler(math.radians(90.0), 0.0, 0.0))
    wp, _ = next_waypoint(st, math.radians(30.0), SteeringConfig(), altitude=1.5)
    assert wp[1] == pytest.approx(0.0, abs=1e-9)
