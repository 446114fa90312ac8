"""PX4's custom-mode encoding, checked against pymavlink's own PX4 table."""

import pytest
from pymavlink import mavutil

from trailnav.vehicles.px4_modes import base_mode, custom_mode, decode_custom_mode, encode_mode


def test_offboard_main_mode_in_bits_16_to_23():
    assert encode_mode("OFFBOARD") == (6, 0)
    assert custom_mode("OFFBOARD") == 6 << 16 == 393216
    assert custom_mode("AUTO.LOITER") == (4 << 16) | (3 << 24)
    assert custom_mode("AUTO.LAND") == (4 << 16) | (6 << 24)


@pytest.mark.parametrize("name,ours", [("MANUAL", "MANUAL"), ("POSCTL", "POSCTL"), ("ALTCTL", "ALTCTL"),
                                       ("OFFBOARD", "OFFBOARD"), ("LOITER", "AUTO.LOITER"), ("LAND", "AUTO.LAND"),
                                       ("TAKEOFF", "AUTO.TAKEOFF"), ("RTL", "AUTO.RTL"), ("MISSION", "AUTO.MISSION")])
def test_agrees_with_pymavlink(name, ours):
    flags, main, sub = mavutil.px4_map[name]
    assert encode_mode(ours) == (main, sub)
    assert decode_custom_mode((main << 16) | (sub << 24)) == ours
    assert base_mode(ours, armed=False) & 1  # custom mode flag
    assert bool(base_mode(ours, armed=True) & 128)
    assert not base_mode(ours, armed=False) & 128


def test_unknown():
    with pytest.raises(ValueError):
        encode_mode("WARP")
    assert decode_custom_mode(99 << 16).startswith("UNKNOWN")
