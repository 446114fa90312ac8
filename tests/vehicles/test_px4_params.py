"""PX4's bytewise parameter encoding (what MAVSDK and QGroundControl decode from a PX4)."""

import struct

import pytest

from trailnav.vehicles.px4_params import decode_param_value, encode_param_value


@pytest.mark.parametrize("value, ptype", [(4, 6), (1, 6), (0, 6), (65000, 5), (200, 1), (-7, 2)])
def test_integers_travel_as_their_bytes(value, ptype):
    field = encode_param_value(value, ptype)
    raw = struct.pack("<f", field)
    fmt = {1: "<B", 2: "<b", 5: "<I", 6: "<i"}[ptype]
    assert struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0] == value  # the float's bits are the integer's
    assert decode_param_value(field, ptype) == value
    assert field != float(value) or value == 0  # not a cast (ArduPilot's way)


def test_floats_travel_as_themselves():
    assert encode_param_value(0.7, 9) == pytest.approx(0.7) and decode_param_value(0.5, 9) == 0.5
