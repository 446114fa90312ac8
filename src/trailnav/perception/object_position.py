"""Where a detected object stands relative to the drone, from its box alone: for an object stop that ignores
people and animals beside the trail.

Two estimates of the object's lateral offset (metres to the side of the drone's heading, + right):

- ``height_offset_m``: from the class's typical height. With square pixels the focal length cancels:
  offset = height * (box centre - image centre) / box height in pixels. Needs nothing but the box; wrong when
  the box is cut short (undergrowth over the legs, a crouching person, a foal).
- ``ground_offset_m``: the box's bottom centre (the object's feet) as a ray through the camera's intrinsics and
  attitude, met with the ground plane at the camera's height above the ground (the downward range finder). Needs
  the camera model and the vehicle's attitude; wrong when the feet are hidden (the ray meets the ground beyond
  the object) or the ground slopes between drone and object.

Both err toward "farther out" when part of the object is hidden, so ``lateral_offset_m`` takes the one nearer
the axis: an object either estimate puts on the path counts as on it. ``distance_ahead_m`` does the same for how
far ahead the object stands (its feet on the ground, or the class height over the box height times the focal
length), for a stop that holds for anything close whatever its offset.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.frames import quat_to_matrix
from ..messages import Detection
from ..sim.camera import body_camera_rotation

# Typical standing heights of the stop classes (adults, grown animals; metres). Real-world figures, not the
# simulator's: a crouching person or a foal reads as farther out than it is.
TYPICAL_HEIGHT_M = {"person": 1.7, "dog": 0.6, "cat": 0.3, "horse": 1.6, "cow": 1.4, "sheep": 0.9, "bird": 0.3}
# A ray this close to the horizon (or above it) meets the ground too far out to mean anything.
MIN_DEPRESSION_RAD = math.radians(1.0)


def height_offset_m(box: Detection, image_width: int) -> float | None:
    """Lateral offset (m, + right of the camera's axis) from the class's typical height; None for a class
    without one or a box without height."""
    height = TYPICAL_HEIGHT_M.get(box.name)
    if height is None or not box.h > 0:
        return None
    return height * (box.x + box.w / 2 - image_width / 2) / box.h


def ground_point(box: Detection, K: np.ndarray, R_level_cam: np.ndarray, camera_height_m: float) \
        -> tuple[float, float] | None:
    """(ahead, right) metres from the camera to where the box's bottom centre meets the ground plane, in the
    camera's heading frame. ``R_level_cam`` is the camera's rotation (columns: camera x right, y up, z back,
    as ``sim.camera.camera_rotation``) in a frame whose x points along the heading, y left, z up; i.e. the
    world-from-camera rotation with the yaw taken out. None when the ray does not meet the ground ahead."""
    if not (camera_height_m > 0 and math.isfinite(camera_height_m)):
        return None
    u = box.x + box.w / 2
    v = box.y + box.h  # the lowest visible pixel row: the feet, if they show
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    ray_cam = np.array([(u - cx) / fx, -(v - cy) / fy, -1.0])  # camera frame: x right, y up, z back
    ray = R_level_cam @ ray_cam
    horizontal = math.hypot(ray[0], ray[1])
    if not ray[2] < 0 or math.atan2(-ray[2], horizontal) < MIN_DEPRESSION_RAD:
        return None
    scale = camera_height_m / -ray[2]
    ahead, left = ray[0] * scale, ray[1] * scale
    if ahead <= 0:
        return None
    return float(ahead), float(-left)


def ground_offset_m(box: Detection, K: np.ndarray, R_level_cam: np.ndarray, camera_height_m: float) \
        -> float | None:
    """Lateral offset (m, + right of the heading) of the box's feet on the ground plane; None as ``ground_point``."""
    p = ground_point(box, K, R_level_cam, camera_height_m)
    return None if p is None else p[1]


def level_camera_rotation(attitude_wxyz, camera_pitch_rad: float) -> np.ndarray:
    """The camera's rotation in the heading frame (``ground_point``'s ``R_level_cam``) for a forward camera
    tilted down by ``camera_pitch_rad`` on a FLU body with ``attitude`` (quaternion wxyz, body -> ENU)."""
    R = quat_to_matrix(attitude_wxyz)
    yaw = math.atan2(R[1, 0], R[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    R_level = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ R  # the yaw taken out
    return body_camera_rotation(R_level, camera_pitch_rad)


def distance_ahead_m(box: Detection, K: np.ndarray, R_level_cam: np.ndarray | None = None,
                     camera_height_m: float | None = None) -> float | None:
    """How far ahead the object stands (m): the nearer of the class-height estimate (typical height x focal
    length / box height) and, given the attitude and height, its feet on the ground plane; None when neither."""
    estimates = []
    height = TYPICAL_HEIGHT_M.get(box.name)
    if height is not None and box.h > 0:
        estimates.append(height * float(K[1, 1]) / box.h)
    if R_level_cam is not None and camera_height_m is not None:
        p = ground_point(box, K, R_level_cam, camera_height_m)
        if p is not None:
            estimates.append(p[0])
    return min(estimates) if estimates else None


def lateral_offset_m(box: Detection, image_width: int, K: np.ndarray | None = None,
                     R_level_cam: np.ndarray | None = None, camera_height_m: float | None = None,
                     steer_rad: float = 0.0) -> float | None:
    """The object's lateral offset: of the estimates that can be made, the one nearest the axis (see the module
    doc); None when neither can.

    ``steer_rad`` (CCW from the heading, as the pilot's turn angle) measures the offset from the line the drone
    is turning onto instead of its heading: at a zigzag corner the heading can point at a person beside the
    trail while the path bends away from them. It needs how far ahead the object stands, so without ``K`` the
    offset stays the heading's."""
    if K is None:  # the class height alone, which needs no focal length: the heading's offset
        return height_offset_m(box, image_width)
    points = []  # (ahead, right) of each estimate that can be made
    height = TYPICAL_HEIGHT_M.get(box.name)
    if height is not None and box.h > 0:
        points.append((height * float(K[1, 1]) / box.h, height_offset_m(box, image_width)))
    if R_level_cam is not None and camera_height_m is not None:
        points.append(ground_point(box, K, R_level_cam, camera_height_m))
    # to the right of the steering line, whose unit vector in (ahead, right) is (cos s, -sin s)
    estimates = [None if p is None else p[0] * math.sin(steer_rad) + p[1] * math.cos(steer_rad) for p in points]
    known = [e for e in estimates if e is not None]
    return min(known, key=abs) if known else None
