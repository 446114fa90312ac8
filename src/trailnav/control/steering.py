"""TrailNet probabilities -> turn angle -> next waypoint (paper Eq. 3; redtail spec sections 5.6-5.7).

    alpha = beta1 * (vo_right - vo_left) / sum(vo) + beta2 * (lo_right - lo_left) / sum(lo)

counter-clockwise (turn left) positive, clamped to +-90 degrees. The waypoint is ``waypoint_distance_m`` ahead
of the *current* position, turned by alpha in the body frame and rotated into the world by the full attitude
(roll and pitch included, as redtail does), at a held altitude, with the yaw facing it (carrot chasing: the
waypoint distance sets the speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..messages import TrailEstimate, VehicleState
from .frames import quat_rotate

MAX_TURN_DEG = 90.0  # redtail clamps theta to [-90, 90] degrees


@dataclass(frozen=True)
class SteeringConfig:
    beta1_deg: float = 10.0  # orientation head gain (redtail dnn_turn_angle)
    beta2_deg: float = 10.0  # lateral-offset head gain (redtail dnn_lateralcorr_angle)
    waypoint_distance_m: float = 2.0  # carrot distance ahead (redtail linear_speed)
    filter_innov_coeff: float = 1.0  # exponential filter gain k on the angle; 1 = no filtering (redtail default)
    use_lateral: bool = True  # False: orientation head only (as a 3-class network)

    def __post_init__(self):
        if not (0.0 <= self.beta1_deg <= 90.0 and 0.0 <= self.beta2_deg <= 90.0):
            raise ValueError("beta1_deg and beta2_deg must be in [0, 90] (redtail's range)")
        if not 0.0 < self.filter_innov_coeff <= 1.0:
            raise ValueError("filter_innov_coeff must be in (0, 1]")
        if not self.waypoint_distance_m > 0.0:
            raise ValueError("waypoint_distance_m must be > 0")


def _head_difference(p: tuple[float, float, float]) -> float:
    """(right - left) / (left + centre + right): each head is renormalised, as redtail does."""
    s = float(p[0]) + float(p[1]) + float(p[2])
    if not math.isfinite(s) or s <= 0.0:
        raise ValueError(f"trail head probabilities {tuple(p)} do not have a positive finite sum")
    return (float(p[2]) - float(p[0])) / s


def turn_angle(est: TrailEstimate, cfg: SteeringConfig = SteeringConfig()) -> float:
    """The raw (unfiltered) turn angle in radians, CCW positive, clamped to +-90 degrees.

    A 3-output network (``has_lateral`` False) contributes no lateral term, like redtail's p[3..5] := (0, 1, 0).
    Raises ValueError for probabilities that cannot be normalised (NaN, all zero).
    """
    deg = cfg.beta1_deg * _head_difference(est.vo)
    if cfg.use_lateral and est.has_lateral:
        deg += cfg.beta2_deg * _head_difference(est.lo)
    deg = min(MAX_TURN_DEG, max(-MAX_TURN_DEG, deg))
    return math.radians(deg)


class AngleFilter:
    """redtail's exponential filter on the turn angle: a = a*(1-k) + raw*k (k = 1 passes raw through)."""

    def __init__(self, k: float = 1.0):
        self.k = float(k)
        self.value = 0.0

    def reset(self) -> None:
        """Called whenever the network is switched on (redtail's ``initAutopilot``)."""
        self.value = 0.0

    def update(self, raw: float) -> float:
        self.value = self.value * (1.0 - self.k) + raw * self.k
        return self.value


def body_command(angle: float) -> tuple[float, float]:
    """(linear, angular) = (cos a, sin a): a full-deflection joystick point, so speed stays constant."""
    return math.cos(angle), math.sin(angle)


def waypoint_from_command(state: VehicleState, linear: float, angular: float, distance_m: float,
                          altitude: float) -> tuple[np.ndarray, float]:
    """redtail's ``computeNextWaypoint``: m = R(q) (lin, ang, 0) * distance; wp = pos + m with z = altitude.

    Returns (waypoint ENU, yaw facing it). When the horizontal offset is degenerate the current yaw is kept.
    """
    move_body = np.array([linear, angular, 0.0]) * distance_m
    wp = np.asarray(state.position, dtype=np.float64) + quat_rotate(state.attitude, move_body)
    wp[2] = altitude
    dx, dy = wp[0] - state.position[0], wp[1] - state.position[1]
    yaw = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-9 else state.yaw
    return wp, yaw


def next_waypoint(state: VehicleState, angle: float, cfg: SteeringConfig = SteeringConfig(),
                  altitude: float | None = None) -> tuple[np.ndarray, float]:
    """The waypoint ``cfg.waypoint_distance_m`` ahead, turned by ``angle`` (rad, CCW) from the body heading.

    ``altitude`` (ENU z) defaults to the current height. Returns (position ENU (3,), yaw facing the waypoint).
    """
    lin, ang = body_command(angle)
    z = float(state.position[2]) if altitude is None else float(altitude)
    return waypoint_from_command(state, lin, ang, cfg.waypoint_distance_m, z)
