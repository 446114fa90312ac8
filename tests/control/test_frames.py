"""ENU/FLU <-> NED/FRD, both ways, checked against independent facts (MAVROS conventions)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trailnav.control import frames as fr
from trailnav.control.frames import EARTH_RADIUS_M, PX4_SITL_HOME, global_to_ned, ned_to_global

finite = st.floats(-100, 100, allow_nan=False)


def test_positions():
    # 1 m east, 2 m north, 3 m up  ==  2 m north, 1 m east, 3 m up (z = -3 down)
    assert fr.enu_to_ned([1, 2, 3]) == pytest.approx([2, 1, -3])
    assert fr.ned_to_enu([2, 1, -3]) == pytest.approx([1, 2, 3])
    assert fr.flu_to_frd([1, 2, 3]) == pytest.approx([1, -2, -3])
    assert fr.frd_to_flu([1, -2, -3]) == pytest.approx([1, 2, 3])


@given(finite, finite, finite)
def test_vector_round_trips(x, y, z):
    v = np.array([x, y, z])
    assert fr.ned_to_enu(fr.enu_to_ned(v)) == pytest.approx(v)
    assert fr.frd_to_flu(fr.flu_to_frd(v)) == pytest.approx(v)


def test_yaw():
    # facing east: ENU yaw 0, NED yaw 90 deg; facing north: ENU 90, NED 0
    assert fr.yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)
    assert fr.yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)
    assert fr.yaw_ned_to_enu(math.pi / 2) == pytest.approx(0.0)
    assert fr.yaw_enu_to_ned(math.pi) == pytest.approx(-math.pi / 2)  # west
    for y in np.linspace(-3, 3, 13):
        assert fr.yaw_ned_to_enu(fr.yaw_enu_to_ned(y)) == pytest.approx(fr.wrap_angle(y))


def test_wrap_angle():
    assert fr.wrap_angle(math.pi) == pytest.approx(math.pi)
    assert fr.wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert fr.wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert fr.wrap_angle(np.float64(-7.0)) == pytest.approx(-7.0 + 2 * math.pi)  # numpy scalars, as sim passes


@given(st.floats(-1e3, 1e3, allow_nan=False))
def test_wrap_angle_lands_in_the_half_open_interval_on_the_same_angle(a):
    w = fr.wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9) and math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_the_simulator_wraps_angles_with_the_one_definition():
    from trailnav.sim import labels, trail

    assert trail.wrap_angle is fr.wrap_angle and labels.wrap_angle is fr.wrap_angle


@settings(max_examples=60)
@given(st.floats(-1.5, 1.5), st.floats(-1.4, 1.4), st.floats(-3.1, 3.1))
def test_attitude_conversion_matches_vector_conversion(roll, pitch, yaw):
    # The defining property: rotating a body vector in ENU/FLU and converting it equals converting the vector
    # to FRD and rotating it with the converted attitude.
    q_enu = fr.quat_from_euler(roll, pitch, yaw)
    q_ned = fr.quat_enu_flu_to_ned_frd(q_enu)
    v_flu = np.array([0.3, -1.2, 2.0])
    lhs = fr.enu_to_ned(fr.quat_rotate(q_enu, v_flu))
    rhs = fr.quat_rotate(q_ned, fr.flu_to_frd(v_flu))
    assert lhs == pytest.approx(rhs, abs=1e-9)
    back = fr.quat_ned_frd_to_enu_flu(q_ned)
    assert back == pytest.approx(fr.quat_normalize(q_enu), abs=1e-9)


def test_attitude_yaw_and_level():
    # level, facing north in ENU (yaw 90) is level facing north in NED (yaw 0)
    q_ned = fr.quat_enu_flu_to_ned_frd(fr.quat_from_yaw(math.pi / 2))
    r, p, y = fr.euler_from_quat(q_ned)
    assert (r, p, y) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    # nose up in ENU/FLU (pitch about +y left is nose DOWN in FLU); nose up = negative FLU pitch... check via vectors
    q_enu = fr.quat_from_euler(0.0, math.radians(-10.0), 0.0)  # FLU: negative pitch raises the nose
    nose = fr.quat_rotate(q_enu, [1, 0, 0])
    assert nose[2] > 0
    r, p, y = fr.euler_from_quat(fr.quat_enu_flu_to_ned_frd(q_enu))
    assert p == pytest.approx(math.radians(10.0), abs=1e-9)  # FRD: positive pitch is nose up
    assert y == pytest.approx(math.pi / 2, abs=1e-9)  # facing east


def test_normalise_rejects_nan():
    with pytest.raises(ValueError):
        fr.quat_normalize([math.nan, 0, 0, 0])


def test_rotate_z_is_the_yaw_part_of_a_quaternion_rotation():
    v = np.array([1.0, 2.0, 3.0])
    assert fr.rotate_z(v, math.pi / 2) == pytest.approx([-2.0, 1.0, 3.0])  # CCW seen from above
    for yaw in (-2.5, 0.3, 1.9):
        assert fr.rotate_z(v, yaw) == pytest.approx(fr.quat_rotate(fr.quat_from_yaw(yaw), v))


@pytest.mark.parametrize("north, east", [(0.0, 0.0), (10.0, -5.0), (-2500.0, 4000.0)])
def test_global_positions_round_trip_and_keep_distances(north, east):
    lat, lon = ned_to_global(north, east)
    n2, e2 = global_to_ned(lat, lon)
    assert n2 == pytest.approx(north, abs=1e-6) and e2 == pytest.approx(east, abs=1e-6)
    # a metre north is 1/111,195 of a degree of latitude on PX4's sphere; east shrinks with cos(latitude)
    lat1, lon1 = ned_to_global(north + 1.0, east)
    assert (lat1 - lat) * math.radians(1) * EARTH_RADIUS_M == pytest.approx(1.0, rel=1e-3)
    lat2, lon2 = ned_to_global(north, east + 1.0)
    assert (lon2 - lon) * math.radians(1) * EARTH_RADIUS_M * math.cos(math.radians(lat)) == pytest.approx(1.0, rel=1e-3)
    assert ned_to_global(0.0, 0.0) == PX4_SITL_HOME[:2]
