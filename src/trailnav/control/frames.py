"""The one place where trailnav's frames meet PX4's.

Inside trailnav: world ENU (x east, y north, z up), body FLU (x forward, y left, z up).
PX4 / MAVLink:   local NED (x north, y east, z down), body FRD (x forward, y right, z down).

As MAVROS does it (mavlink/mavros #216): ENU -> NED is (x, y, z) -> (y, x, -z); FLU -> FRD is (x, -y, -z);
attitudes get the matching static rotations on both sides; yaw_ned = pi/2 - yaw_enu.
Quaternions are (w, x, y, z) and rotate body vectors into the world frame.

Global positions (GLOBAL_POSITION_INT, HOME_POSITION, DO_REPOSITION) tie local NED to latitude / longitude with
PX4's azimuthal equidistant projection about a reference point on a sphere of the Earth's mean radius; the
simulator's reference is PX4 SITL's default home.
"""

from __future__ import annotations

import math

import numpy as np

_S = math.sqrt(0.5)
# Static rotations (both are 180-degree turns, so each is its own inverse up to sign).
_Q_NED_ENU = np.array([0.0, _S, _S, 0.0])  # rotates ENU vectors into NED: swap x/y, flip z
_Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])  # rotates FRD vectors into FLU: flip y and z


def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]: the one definition, for the pilot, the simulator's labels and the safety pilot alike
    (-pi maps to +pi, so a yaw error has one value)."""
    a = math.fmod(float(a) + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


# ---------------------------------------------------------------- quaternion helpers (w, x, y, z)

def quat_multiply(a, b) -> np.ndarray:
    aw, ax, ay, az = (float(v) for v in a)
    bw, bx, by, bz = (float(v) for v in b)
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_normalize(q) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} cannot be normalised")
    q = q / n
    return -q if q[0] < 0.0 else q  # canonical sign (w >= 0) so equal rotations compare equal


def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = quat_normalize(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_rotate(q, v) -> np.ndarray:
    """Rotate vector ``v`` by quaternion ``q`` (body -> world)."""
    return quat_to_matrix(q) @ np.asarray(v, dtype=np.float64)


def rotate_z(v, angle: float) -> np.ndarray:
    """Rotate a 3-vector by ``angle`` radians about +z (counter-clockwise seen from above); z is unchanged."""
    x, y, z = np.asarray(v, dtype=np.float64).reshape(3)
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * x - s * y, s * x + c * y, z])


def quat_from_yaw(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Z-Y-X (yaw, then pitch, then roll) Euler angles, as MAVLink's ATTITUDE message uses them."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def euler_from_quat(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw), Z-Y-X."""
    w, x, y, z = quat_normalize(q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


# ---------------------------------------------------------------- vectors

def enu_to_ned(v) -> np.ndarray:
    """World position or velocity: ENU (x, y, z) -> NED (y, x, -z)."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([y, x, -z])


def ned_to_enu(v) -> np.ndarray:
    """World position or velocity: NED (x, y, z) -> ENU (y, x, -z) (the same swap; it is an involution)."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([y, x, -z])


def flu_to_frd(v) -> np.ndarray:
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([x, -y, -z])


def frd_to_flu(v) -> np.ndarray:
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([x, -y, -z])


# ---------------------------------------------------------------- attitudes

def quat_enu_flu_to_ned_frd(q) -> np.ndarray:
    """Attitude body-FLU->world-ENU  ->  body-FRD->world-NED."""
    return quat_normalize(quat_multiply(quat_multiply(_Q_NED_ENU, q), _Q_FLU_FRD))


def quat_ned_frd_to_enu_flu(q) -> np.ndarray:
    """Attitude body-FRD->world-NED  ->  body-FLU->world-ENU."""
    return quat_normalize(quat_multiply(quat_multiply(_Q_NED_ENU, q), _Q_FLU_FRD))


def yaw_enu_to_ned(yaw: float) -> float:
    return wrap_angle(math.pi / 2.0 - yaw)


def yaw_ned_to_enu(yaw: float) -> float:
    return wrap_angle(math.pi / 2.0 - yaw)


EARTH_RADIUS_M = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH
PX4_SITL_HOME = (47.397742, 8.545594, 488.0)  # latitude, longitude (degrees), altitude AMSL (m) of PX4 SITL


def ned_to_global(north: float, east: float, origin=PX4_SITL_HOME) -> tuple[float, float]:
    """Local NED north / east (m) about ``origin`` -> (latitude, longitude) in degrees."""
    lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
    x, y = north / EARTH_RADIUS_M, east / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return origin[0], origin[1]
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon)


def global_to_ned(lat_deg: float, lon_deg: float, origin=PX4_SITL_HOME) -> tuple[float, float]:
    """(latitude, longitude) in degrees -> local NED north / east (m) about ``origin``; the inverse of
    ``ned_to_global``."""
    lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
    lat, dlon = math.radians(lat_deg), math.radians(lon_deg) - lon0
    cos_c = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(dlon)
    cos_c = min(max(cos_c, -1.0), 1.0)
    c = math.acos(cos_c)
    k = c / math.sin(c) if c > 1e-12 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(dlon)) * EARTH_RADIUS_M
    east = k * math.cos(lat) * math.sin(dlon) * EARTH_RADIUS_M
    return north, east
