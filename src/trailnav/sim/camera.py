"""Pinhole cameras: configuration, intrinsics and pose conventions.

A camera pose is (position ENU, yaw, pitch, roll) of its optical axis: yaw CCW from +x, pitch positive DOWN
(cameras on the rigs and the drone look slightly down at the trail). In MuJoCo a camera looks along its
-z axis with +y up; ``camera_quat`` builds that orientation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import BadInputError


@dataclass
class CameraConfig:
    width: int = 640
    height: int = 360
    hfov_deg: float = 60.0  # horizontal field of view (the paper's rig views)
    pitch_deg: float = 8.0  # optical axis below the horizon
    near_m: float = 0.05
    far_m: float = 200.0

    def validate(self) -> "CameraConfig":
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise BadInputError(f"camera size {self.width}x{self.height} must be 16..4096 pixels per side")
        if not 5.0 <= self.hfov_deg <= 170.0:
            raise BadInputError(f"camera hfov_deg {self.hfov_deg} must be between 5 and 170")
        return self

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2 * math.atan(math.tan(math.radians(self.hfov_deg) / 2) * self.height / self.width))

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsics (square pixels, principal point at the image centre)."""
        f = (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        return np.array([[f, 0.0, self.width / 2], [0.0, f, self.height / 2], [0.0, 0.0, 1.0]])


def parse_size(text: str) -> tuple[int, int]:
    """'640x360' -> (640, 360), with a clear error for anything else."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise BadInputError(f"size {text!r} is not WIDTHxHEIGHT (e.g. 320x180)") from None
    CameraConfig(width=w, height=h).validate()
    return w, h


def camera_rotation(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """World-from-camera rotation (columns = camera x right, y up, z backward) for an optical axis at
    ``yaw`` (CCW) and ``pitch`` (positive down), rolled by ``roll`` (positive = right side down)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    fwd = np.array([cy * cp, sy * cp, -sp])
    right = np.array([sy, -cy, 0.0])
    up = np.cross(right, fwd)
    if roll:
        cr, sr = math.cos(roll), math.sin(roll)
        right, up = cr * right - sr * up, sr * right + cr * up
    return np.column_stack([right, up, -fwd])


def body_camera_rotation(R_body: np.ndarray, pitch: float) -> np.ndarray:
    """World-from-camera rotation of a camera fixed to a FLU body looking forward, tilted down by pitch."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    fwd_b = np.array([cp, 0.0, -sp])
    right_b = np.array([0.0, -1.0, 0.0])
    up_b = np.cross(right_b, fwd_b)
    return R_body @ np.column_stack([right_b, up_b, -fwd_b])


def project(K: np.ndarray, R_wc: np.ndarray, cam_pos: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (u right, v down) and depth along the optical axis of world points."""
    p = (np.asarray(points, dtype=float).reshape(-1, 3) - cam_pos) @ R_wc  # camera frame (x right, y up, z back)
    depth = -p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 2] + K[0, 0] * p[:, 0] / depth
        v = K[1, 2] - K[1, 1] * p[:, 1] / depth
    return np.column_stack([u, v]), depth
