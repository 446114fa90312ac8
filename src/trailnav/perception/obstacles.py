"""Obstacles in the flight corridor from the odometry's scaled points (the paper's section IV-C, last step).

``ObstacleFinder.update`` takes one odometry result, the vehicle's pose at that frame and the similarity that
gives the odometry metric scale (``perception.scale``), and returns ``Obstacles``: the points, now in metres in
the vehicle's levelled body frame (FLU, yaw only: a pitched or rolled airframe does not tilt the corridor), that
lie in a box ahead along the flight direction (``CorridorConfig``: half width, a height band around the flight
height, a reach), their count, and the distance to the nearest of them counted robustly (the ``min_points``-th
nearest, so a few stray points do not stop the drone).

No result when nothing is known: odometry not tracking, no scale yet, or a vehicle pose with NaN in it. Then the
finder returns None (and says why in ``unknown_reason``); it never reports "clear" for what it cannot see, and the
pilot's staleness rule (``obstacles_max_age_s``) retires the last result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import BadInputError
from ..messages import Obstacles
from .odometry import OdometryResult
from .scale import Similarity


@dataclass(frozen=True)
class CameraMount:
    """Where the forward camera sits on the body (FLU metres) and how far it looks down."""

    offset_m: tuple[float, float, float] = (0.12, 0.0, -0.04)  # the simulated drone's (sim.quadrotor)
    pitch_deg: float = 8.0

    def body_from_camera(self) -> np.ndarray:
        """Rotation taking OpenCV camera axes (x right, y down, z forward) to the FLU body."""
        p = math.radians(self.pitch_deg)
        fwd = np.array([math.cos(p), 0.0, -math.sin(p)])
        right = np.array([0.0, -1.0, 0.0])
        down = np.cross(fwd, right)
        return np.column_stack([right, down, fwd])

    def camera_pose(self, R_body: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(world-from-camera rotation in OpenCV axes, camera position) for a body pose (R world-from-FLU)."""
        return R_body @ self.body_from_camera(), np.asarray(position) + R_body @ np.asarray(self.offset_m)


@dataclass
class CorridorConfig:
    half_width_m: float = 0.6  # the airframe's half span plus a margin
    below_m: float = 0.5  # the band around the flight height (the ground under it is left out)
    above_m: float = 0.5
    reach_m: float = 6.0
    min_range_m: float = 0.3
    min_points: int = 5  # points needed to call it an obstacle; also which nearest point is the distance

    def validate(self) -> "CorridorConfig":
        if not (self.half_width_m > 0 and self.reach_m > self.min_range_m >= 0 and self.min_points >= 1):
            raise BadInputError("obstacle corridor needs half_width_m > 0, reach_m > min_range_m >= 0, min_points >= 1")
        return self


def yaw_level(R_body: np.ndarray) -> np.ndarray:
    """World-from-level rotation: the body's yaw only."""
    yaw = math.atan2(R_body[1, 0], R_body[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def in_corridor(points_level: np.ndarray, cfg: CorridorConfig, direction_rad: float = 0.0) -> np.ndarray:
    """Which levelled FLU points (N x 3, metres, origin at the vehicle) lie in the corridor along ``direction_rad``
    (0 = straight ahead, + to the left)."""
    c, s = math.cos(direction_rad), math.sin(direction_rad)
    x = c * points_level[:, 0] + s * points_level[:, 1]
    y = -s * points_level[:, 0] + c * points_level[:, 1]
    z = points_level[:, 2]
    return (x >= cfg.min_range_m) & (x <= cfg.reach_m) & (np.abs(y) <= cfg.half_width_m) & \
        (z >= -cfg.below_m) & (z <= cfg.above_m)


def corridor_obstacles(t: float, points_level: np.ndarray, cfg: CorridorConfig, direction_rad: float = 0.0,
                       frame_t: float | None = None) -> Obstacles:
    """``Obstacles`` from levelled FLU points (module docstring); ``nearest_m`` is inf when fewer than
    ``min_points`` are in the corridor."""
    pts = np.asarray(points_level, dtype=np.float64).reshape(-1, 3)
    inside = in_corridor(pts, cfg, direction_rad)
    hit = pts[inside]
    nearest = math.inf
    if len(hit) >= cfg.min_points:
        dist = np.sort(np.hypot(hit[:, 0], hit[:, 1]))
        nearest = float(dist[cfg.min_points - 1])
    return Obstacles(t=t, nearest_m=nearest, in_corridor=int(len(hit)), points_body=pts.astype(np.float32),
                     frame_t=frame_t)


class ObstacleFinder:
    """Odometry result + vehicle pose + scale -> ``Obstacles`` (module docstring)."""

    def __init__(self, corridor: CorridorConfig | None = None, mount: CameraMount | None = None):
        self.corridor = (corridor or CorridorConfig()).validate()
        self.mount = mount or CameraMount()
        self._R_bc = self.mount.body_from_camera()
        self.unknown_reason = "no odometry yet"

    def points_level(self, vo: OdometryResult, sim: Similarity, R_body: np.ndarray) -> np.ndarray:
        """The odometry's points in metres in the levelled body frame, origin at the vehicle."""
        body = sim.scale * vo.points_cam @ self._R_bc.T + np.asarray(self.mount.offset_m)
        return body @ (yaw_level(R_body).T @ R_body).T

    def update(self, vo: OdometryResult, sim: Similarity | None, R_body: np.ndarray | None,
               direction_rad: float = 0.0) -> Obstacles | None:
        if not vo.ok:
            self.unknown_reason = f"odometry {vo.status}" + (f" ({vo.note})" if vo.note else "")
            return None
        if sim is None:
            self.unknown_reason = "no metric scale yet (too little motion since the odometry started)"
            return None
        if R_body is None or not np.isfinite(R_body).all():
            self.unknown_reason = "no valid vehicle attitude"
            return None
        self.unknown_reason = ""
        return corridor_obstacles(vo.t, self.points_level(vo, sim, R_body), self.corridor, direction_rad,
                                  frame_t=vo.t)
