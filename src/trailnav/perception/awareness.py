"""Visual odometry, metric scale and obstacles as one module: a camera frame and the vehicle's pose when it was
taken in, ``Obstacles`` (or nothing, while unknown) out. The same module runs in simulated flights
(``flight.simflight``) and in ``fly --connect``.

Per frame: the odometry (``perception.odometry``) tracks it; when it is tracking and the vehicle's pose is
finite, the pair (odometry camera position, vehicle camera position) is offered to the scale aligner
(``perception.scale``); with a trusted similarity the obstacle finder (``perception.obstacles``) puts the points
in metres in the vehicle's frame and looks into the corridor ahead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..control.frames import quat_to_matrix
from ..messages import CameraFrame, Obstacles, VehicleState
from .obstacles import CameraMount, CorridorConfig, ObstacleFinder
from .odometry import OdometryConfig, OdometryResult, VisualOdometry, pinhole_K
from .scale import ScaleAligner, ScaleConfig, Similarity


@dataclass
class AwarenessConfig:
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)
    mount: CameraMount = field(default_factory=CameraMount)
    hfov_deg: float = 60.0  # the camera's field of view, for frames that carry no intrinsics (a live camera)


@dataclass(frozen=True)
class AwarenessInput:
    """A frame and the vehicle's own pose estimate at its capture time (``t`` = the frame's)."""

    t: float
    frame: CameraFrame
    state: VehicleState | None


@dataclass(frozen=True)
class AwarenessOutput:
    t: float
    odometry: OdometryResult
    obstacles: Obstacles | None  # None: unknown (``unknown_reason`` says why)
    similarity: Similarity | None
    unknown_reason: str = ""
    metric_position: np.ndarray | None = None  # the odometry's camera position in the vehicle's frame (metres)
    vehicle_camera: np.ndarray | None = None  # the vehicle's own camera position, for comparison

    def world_points(self) -> np.ndarray:
        """The odometry's points in metres in the world frame (through its similarity); none before the scale."""
        if self.similarity is None:
            return np.zeros((0, 3))
        od = self.odometry
        return self.similarity.apply(od.points_cam @ od.R_wc.T + od.position)

    def map_message(self, t: float):
        """The ``OdometryMap`` of this output at ``t`` (points only at a keyframe), or None before the scale."""
        from ..messages import OdometryMap

        if self.metric_position is None:
            return None
        return OdometryMap(t, np.asarray(self.metric_position, float),
                           self.world_points() if self.odometry.keyframe else None)


def _finite_pose(state: VehicleState | None) -> bool:
    return state is not None and np.isfinite(state.position).all() and np.isfinite(state.attitude).all() and \
        float(np.linalg.norm(state.attitude)) > 0.5


class Awareness:
    """The module (module docstring). Call it with an ``AwarenessInput``; it returns (output, compute seconds),
    the form ``flight.compute.DelayedCompute`` takes."""

    def __init__(self, config: AwarenessConfig | None = None):
        self.cfg = config or AwarenessConfig()
        self.vo = VisualOdometry(self.cfg.odometry)
        self.aligner = ScaleAligner(self.cfg.scale)
        self.finder = ObstacleFinder(self.cfg.corridor, self.cfg.mount)
        self.counts = {"frames": 0, "tracking": 0, "known": 0, "bad_vehicle_pose": 0}
        self.notes: list[tuple[float, str]] = []  # (t, what happened): initialised, lost, frozen, ...

    def __call__(self, item: AwarenessInput) -> tuple[AwarenessOutput, float]:
        c0 = time.perf_counter()
        out = self.step(item)
        return out, time.perf_counter() - c0

    def step(self, item: AwarenessInput) -> AwarenessOutput:
        f = item.frame
        K = f.K if f.K is not None else pinhole_K(f.image.shape[1], f.image.shape[0], self.cfg.hfov_deg)
        vo = self.vo.process(item.t, f.image, K, f.encoding)
        self.counts["frames"] += 1
        if vo.note and vo.note != "waiting for parallax" and (not self.notes or self.notes[-1][1] != vo.note):
            self.notes.append((round(item.t, 3), vo.note))
        sim = metric = veh_cam = R_body = None
        if vo.ok:
            self.counts["tracking"] += 1
        if _finite_pose(item.state):
            R_body = quat_to_matrix(item.state.attitude)
            R_cam, veh_cam = self.cfg.mount.camera_pose(R_body, item.state.position)
            if vo.ok:
                self.aligner.add(vo.position, veh_cam, vo.R_wc, R_cam, epoch=vo.epoch)
        else:
            self.counts["bad_vehicle_pose"] += 1
        if vo.ok and self.aligner.epoch == vo.epoch:
            sim = self.aligner.current
        if sim is not None:
            metric = sim.apply(vo.position[None])[0]
        obstacles = self.finder.update(vo, sim, R_body)
        if obstacles is not None:
            self.counts["known"] += 1
        return AwarenessOutput(item.t, vo, obstacles, sim, self.finder.unknown_reason if obstacles is None else "",
                               metric, veh_cam)

    def stats(self) -> dict:
        c = self.counts
        n = max(c["frames"], 1)
        return {"frames": c["frames"], "tracking_pct": round(100.0 * c["tracking"] / n, 1),
                "obstacles_known_pct": round(100.0 * c["known"] / n, 1), "reinits": max(self.vo.reinits, 0),
                "keyframes": self.vo.keyframes, "bad_vehicle_pose": c["bad_vehicle_pose"],
                "scale": None if self.aligner.scale is None else round(self.aligner.scale, 4),
                "notes": [{"t": t, "note": n} for t, n in self.notes[:50]]}
