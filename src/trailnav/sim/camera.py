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


@dataclass(frozen=True)
class CameraResponse:
    """A camera's exposure and colour response, applied to rendered frames: out = (gain * wb * in) ** gamma.

    Real forest footage is exposed for the dark understorey, so the sky burns out white and colours shift
    with the camera; randomising this per trail is cheap domain randomisation."""

    gain: float = 1.0
    gamma: float = 1.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @classmethod
    def random(cls, rng: np.random.Generator) -> "CameraResponse":
        wb = 1.0 + rng.uniform(-0.06, 0.06, 3)
        return cls(float(rng.uniform(0.9, 1.45)), float(rng.uniform(0.8, 1.1)), tuple(float(v) for v in wb / wb.mean()))

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        if self.gain == 1.0 and self.gamma == 1.0 and self.white_balance == (1.0, 1.0, 1.0):
            return rgb
        lut = np.empty((3, 256), np.uint8)
        x = np.arange(256) / 255.0
        for c in range(3):
            lut[c] = np.clip(255.0 * np.clip(x * self.gain * self.white_balance[c], 0, 1) ** self.gamma + 0.5, 0, 255)
        out = np.empty_like(rgb)
        for c in range(3):
            out[..., c] = lut[c][rgb[..., c]]
        return out
