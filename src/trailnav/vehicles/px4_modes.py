"""PX4 flight modes in PX4's MAVLink encoding (custom_mode = main_mode << 16 | sub_mode << 24).

Names follow MAVROS / QGroundControl: "OFFBOARD", "POSCTL", "AUTO.LOITER" (Hold), "AUTO.LAND", ...
"""

from __future__ import annotations

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
              8: "RATTITUDE"}
AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 7: "RTGS",
                  8: "FOLLOW_TARGET", 9: "PRECLAND"}
OFFBOARD_MAIN = 6
AUTO_MAIN = 4

# Modes that need a pilot on the sticks (refused without RC, as PX4 does with COM_RC_IN_MODE).
MANUAL_MODES = {"MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED", "RATTITUDE"}


def mode_name(main: int, sub: int = 0) -> str:
    m = MAIN_MODES.get(main)
    if m is None:
        return f"UNKNOWN({main},{sub})"
    if m == "AUTO":
        return "AUTO." + AUTO_SUB_MODES.get(sub, f"UNKNOWN{sub}")
    return m


def encode_mode(name: str) -> tuple[int, int]:
    """Mode name -> (main_mode, sub_mode). Raises ValueError for unknown names."""
    name = name.upper()
    if name.startswith("AUTO."):
        sub = {v: k for k, v in AUTO_SUB_MODES.items()}.get(name[5:])
        if sub is None:
            raise ValueError(f"unknown PX4 auto mode {name!r}")
        return AUTO_MAIN, sub
    main = {v: k for k, v in MAIN_MODES.items()}.get(name)
    if main is None or name == "AUTO":
        raise ValueError(f"unknown PX4 mode {name!r}")
    return main, 0


def custom_mode(name: str) -> int:
    main, sub = encode_mode(name)
    return (main << 16) | (sub << 24)


def decode_custom_mode(custom: int) -> str:
    return mode_name((int(custom) >> 16) & 0xFF, (int(custom) >> 24) & 0xFF)


def base_mode(name: str, armed: bool) -> int:
    """HEARTBEAT base_mode flags as PX4 reports them for a mode."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if name in MANUAL_MODES:
        flags |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        flags |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    return flags
