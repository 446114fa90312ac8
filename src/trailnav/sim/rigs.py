"""Virtual camera rigs that stand in for the paper's data collection.

- ``idsia``: the IDSIA head-mounted rig, three cameras at the trail centre aimed left 30 deg (lc), straight
  (sc) and right 30 deg (rc); orientation labels lc=0, sc=1, rc=2.
- ``lateral``: the paper's wide-baseline rig, three forward cameras 0.5 m apart on a 1 m bar across the trail;
  ``left`` is the camera shifted LEFT of the trail centre (lateral label 0), ``centre`` 1, ``right`` 2.
- ``nine``: each lateral-rig camera with three virtual 60-deg views (lc/sc/rc): both labels.

Each rig pose gets realistic variety (height 1-2 m, pitch, small yaw/lateral jitter and roll); the jitter is
part of the recorded continuous labels, so the labels are the truth of every image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import BadInputError
from .trail import Trail

RIGS = ("idsia", "lateral", "nine")
VIEW_YAW = {"lc": math.radians(30.0), "sc": 0.0, "rc": math.radians(-30.0)}
VIEW_LABEL = {"lc": 0, "sc": 1, "rc": 2}
POS_OFFSET = {"left": 0.5, "centre": 0.0, "right": -0.5}  # metres LEFT of the bar centre
POS_LABEL = {"left": 0, "centre": 1, "right": 2}


@dataclass(frozen=True)
class RigCamera:
    name: str  # lc | left | left_lc ...
    folder: str  # path part under NNN/: videos/lc, lateral/left, nine/left_lc
    yaw_offset: float  # radians, CCW from the rig heading
    lateral: float  # metres LEFT of the rig centre
    vo: int  # orientation class, -1 if the rig has none
    lo: int  # lateral class, -1 if none


def rig_cameras(rig: str) -> list[RigCamera]:
    if rig == "idsia":
        return [RigCamera(v, f"videos/{v}", VIEW_YAW[v], 0.0, VIEW_LABEL[v], -1) for v in ("lc", "sc", "rc")]
    if rig == "lateral":
        return [RigCamera(p, f"lateral/{p}", 0.0, POS_OFFSET[p], -1, POS_LABEL[p]) for p in ("left", "centre", "right")]
    if rig == "nine":
        return [RigCamera(f"{p}_{v}", f"nine/{p}_{v}", VIEW_YAW[v], POS_OFFSET[p], VIEW_LABEL[v], POS_LABEL[p])
                for p in ("left", "centre", "right") for v in ("lc", "sc", "rc")]
    raise BadInputError(f"rig {rig!r} is not one of {', '.join(RIGS)}")


@dataclass(frozen=True)
class RigPose:
    """Where the rig centre is and how it is held."""

    s: float
    position: np.ndarray  # rig centre, ENU (z includes the height above ground)
    heading: float  # rig heading (trail tangent + yaw jitter)
    pitch: float  # camera pitch, positive down
    roll: float


def rig_poses(trail: Trail, n: int, rng: np.random.Generator, spacing_m: float = 0.4, start_m: float = 2.0,
              jitter: bool = True) -> list[RigPose]:
    """``n`` poses walking along the trail centre (like the IDSIA hiker), with per-pose variety."""
    if n < 1:
        raise BadInputError("need at least one rig pose per trail")
    end = max(trail.length - 8.0, start_m + 1.0)
    step = min(spacing_m, (end - start_m) / max(n - 1, 1))
    height = rng.uniform(1.0, 2.0)
    poses = []
    for k in range(n):
        s = start_m + k * step
        p, yaw = trail.pose_at(s)
        if jitter:
            height = float(np.clip(height + rng.normal(0, 0.03), 1.0, 2.0))  # a walker's height drifts slowly
            lat = float(np.clip(rng.normal(0, 0.12), -0.3, 0.3))
            dyaw = float(np.clip(rng.normal(0, math.radians(3)), -math.radians(8), math.radians(8)))
            pitch = math.radians(float(rng.uniform(6, 18)))
            roll = float(rng.normal(0, math.radians(2)))
        else:
            height, lat, dyaw, pitch, roll = 1.5, 0.0, 0.0, math.radians(10), 0.0
        normal = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        pos = p + lat * normal + np.array([0, 0, height])
        poses.append(RigPose(s, pos, yaw + dyaw, pitch, roll))
    return poses


def camera_pose(pose: RigPose, cam: RigCamera) -> tuple[np.ndarray, float]:
    """(position ENU, yaw) of one rig camera."""
    normal = np.array([-math.sin(pose.heading), math.cos(pose.heading), 0.0])
    return pose.position + cam.lateral * normal, pose.heading + cam.yaw_offset
