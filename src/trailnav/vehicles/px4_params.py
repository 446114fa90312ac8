"""PX4's parameter encoding on the MAVLink parameter protocol.

PARAM_VALUE and PARAM_SET carry every value in a float field. PX4 puts an integer parameter's bytes there
unchanged (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE: INT32 4 travels as the float whose bits are
0x00000004), where ArduPilot casts the number to float. MAVSDK and QGroundControl decode a PX4's values
bytewise, so the simulated PX4 encodes them that way and trailnav's PX4 client decodes them the same way.
"""

from __future__ import annotations

import struct

# MAV_PARAM_TYPE -> struct format of the integer types (REAL32 = 9 travels as itself)
_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
MAV_PARAM_TYPE_REAL32 = 9


def encode_param_value(value: float, param_type: int) -> float:
    """The float field's value for ``value`` of MAVLink type ``param_type``, as PX4 sends it."""
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        return float(value)
    raw = struct.pack(fmt, int(round(value))).ljust(4, b"\0")
    return struct.unpack("<f", raw)[0]


def decode_param_value(field: float, param_type: int) -> float:
    """The number a PX4's float field holds for a parameter of MAVLink type ``param_type``."""
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        return float(field)
    raw = struct.pack("<f", field)
    return float(struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0])
