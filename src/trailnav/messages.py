"""Typed, timestamped messages between modules (the role of PX4's uORB topics).

Conventions used by every message:
- ``t`` is seconds on the run's clock: simulated time in simulation, wall-clock (time.monotonic) on a drone.
- World frame is ENU (x east, y north, z up); body frame is FLU (x forward, y left, z up).
  NED/FRD exist only at the MAVLink boundary (``trailnav.control.frames``).
- Quaternions are (w, x, y, z) and rotate body vectors into the world frame.
- Yaw is radians, counter-clockwise from world +x (ENU).

Messages are frozen dataclasses; arrays inside are not copied, so producers must not mutate them after
publishing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

# Class order of both TrailNet heads, as in redtail (label_map.txt: lc, sc, rc).
HEAD_CLASSES = ("left", "centre", "right")


@dataclass(frozen=True)
class CameraFrame:
    """One camera image. ``image`` is HxWx3 (or HxWx4 for bgra8) uint8 in ``encoding`` order."""

    t: float
    image: np.ndarray
    encoding: Literal["rgb8", "bgr8", "bgra8"] = "rgb8"
    K: np.ndarray | None = None  # 3x3 intrinsics in pixels, if known
    pose: tuple[np.ndarray, np.ndarray] | None = None  # (position ENU, quaternion wxyz) of the camera, if known
    seq: int = 0


@dataclass(frozen=True)
class TrailEstimate:
    """TrailNet's output for one frame: two 3-way softmaxes, each (left, centre, right).

    ``vo``: view orientation. left = the camera faces left of the trail direction (IDSIA ``lc``; turn right).
    ``lo``: lateral offset. left = the vehicle is shifted left of the trail centre (turn right).
    A 3-output (orientation-only) network reports ``lo = (0, 1, 0)`` and ``has_lateral = False``.
    """

    t: float
    vo: tuple[float, float, float]
    lo: tuple[float, float, float] = (0.0, 1.0, 0.0)
    has_lateral: bool = True
    frame_t: float | None = None  # timestamp of the camera frame it came from
    latency_s: float = 0.0

    @property
    def raw(self) -> tuple[float, ...]:
        """The 6-vector in redtail's output order: vo left, centre, right, lo left, centre, right."""
        return (*self.vo, *self.lo)

    @classmethod
    def from_raw(cls, t: float, raw, *, frame_t: float | None = None, latency_s: float = 0.0) -> "TrailEstimate":
        v = [float(x) for x in np.asarray(raw, dtype=np.float64).ravel()]
        if len(v) == 3:
            return cls(t, tuple(v), (0.0, 1.0, 0.0), False, frame_t, latency_s)
        if len(v) != 6:
            raise ValueError(f"a trail estimate needs 3 or 6 values, got {len(v)}")
        return cls(t, tuple(v[:3]), tuple(v[3:]), True, frame_t, latency_s)

    def is_finite(self) -> bool:
        return all(math.isfinite(x) for x in self.raw)


@dataclass(frozen=True)
class Detection:
    """One object box in pixels of the original camera image (top-left corner plus size), as redtail's YOLO."""

    label: int
    name: str
    prob: float
    x: float
    y: float
    w: float
    h: float


@dataclass(frozen=True)
class Detections:
    t: float
    boxes: tuple[Detection, ...]
    image_width: int
    image_height: int
    frame_t: float | None = None
    latency_s: float = 0.0  # capture to delivery (compute time), as TrailEstimate's


@dataclass(frozen=True)
class DepthFrame:
    """Metric depth along the optical axis (metres; NaN where unknown) in the camera's frame."""

    t: float
    depth: np.ndarray  # HxW float32
    K: np.ndarray  # 3x3 intrinsics
    scale_confident: bool = True
    frame_t: float | None = None


@dataclass(frozen=True)
class Obstacles:
    """What the obstacle module found in the flight corridor ahead."""

    t: float
    nearest_m: float  # distance to the nearest obstacle point in the corridor (inf if none)
    in_corridor: int = 0  # number of obstacle points inside the corridor
    points_body: np.ndarray | None = None  # Nx3 FLU points (metres), for logging
    frame_t: float | None = None


@dataclass(frozen=True)
class OdometryMap:
    """What the visual odometry knows in metres, for viewers and the log: its camera position in the vehicle's
    frame and, at a keyframe, its points in the world frame (None between keyframes)."""

    t: float
    camera_position: np.ndarray  # (3,) ENU metres
    points: np.ndarray | None = None  # (N, 3) ENU metres


@dataclass(frozen=True)
class VehicleState:
    """Pose and velocity of the vehicle (the PX4FLOW + EKF role), plus autopilot status."""

    t: float
    position: np.ndarray  # (3,) ENU metres
    velocity: np.ndarray  # (3,) ENU m/s
    attitude: np.ndarray  # (4,) quaternion wxyz, body FLU -> world ENU
    armed: bool = False
    mode: str = "MANUAL"  # PX4 main mode name, e.g. "OFFBOARD", "POSCTL"
    connected: bool = True
    landed: bool = True
    # Downward range finder (the paper's Lidar Lite V3): distance (m) from the sensor to the ground along its beam,
    # which tilts with the vehicle; None when there is no fresh reading (no return, out of range, no sensor).
    range_m: float | None = None

    @property
    def yaw(self) -> float:
        w, x, y, z = (float(v) for v in self.attitude)
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class TeleopCommand:
    """One joystick message after the dead zone, in redtail's meaning (spec section 5.8).

    Axes are in [-1, 1], +1 = forward / left / up / yaw left. ``enable_dnn`` (A button) and ``disable_dnn``
    (B button) switch the network on and off; ``debug_left`` / ``debug_right`` (LB / RB) simulate a DNN turn.
    """

    t: float
    linear: float = 0.0
    angular: float = 0.0
    altitude: float = 0.0
    yaw: float = 0.0
    enable_dnn: bool = False
    disable_dnn: bool = False
    debug_left: bool = False
    debug_right: bool = False

    @property
    def moves(self) -> bool:
        """True when any axis is non-zero, i.e. this message overrides the network (redtail's rule)."""
        return any(v != 0.0 for v in (self.linear, self.angular, self.altitude, self.yaw))


@dataclass(frozen=True)
class Setpoint:
    """A position-and-yaw setpoint in the world ENU frame, what the pilot sends to the vehicle."""

    t: float
    position: np.ndarray  # (3,) ENU metres
    yaw: float  # radians, ENU
    source: str = "trail"  # trail | teleop | hover | takeoff | land | idle
    reason: str = ""  # why (e.g. the fault that caused a hover)
    velocity_ff: np.ndarray | None = field(default=None)  # optional feed-forward velocity ENU
    turn_angle: float | None = None  # radians: the filtered turn angle the setpoint steers by (trail following)
