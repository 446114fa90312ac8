"""Metric scale for monocular odometry: a similarity (Procrustes) alignment of the odometry's camera positions to
the vehicle's own (the paper's section IV-C).

Monocular odometry knows its trajectory only up to an unknown, slowly drifting scale and an arbitrary frame. The
vehicle's estimator (PX4's EKF: flow, IMU, range finder) knows its pose in metres. ``ScaleAligner`` keeps a circular
buffer of (odometry camera position, vehicle camera position) pairs, adding one only when the vehicle has moved far
enough since the last (enough parallax for the pair to say something), and fits Umeyama's similarity
``vehicle = s R vo + t`` on it. The window forgets old pairs, so a drifting scale is followed and a bad start is
outgrown. When the buffered positions lie nearly on a line (a straight trail) the rotation about that line is not
observable from positions alone; the aligner then takes the rotation from the camera orientations the pairs
carry (the vehicle's attitude is known from its IMU) and fits only scale and translation.

``umeyama`` is the textbook least-squares similarity (Umeyama 1991), usable on its own.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import BadInputError


@dataclass(frozen=True)
class Similarity:
    """``dst = scale * R @ src + t``; ``rms_m`` is the fit's residual over ``pairs`` pairs (destination units)."""

    scale: float
    R: np.ndarray
    t: np.ndarray
    rms_m: float = 0.0
    pairs: int = 0
    rotation_from: str = "positions"  # positions | orientations

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(points, dtype=np.float64) @ self.R.T + self.t


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Similarity:
    """Least-squares similarity mapping ``src`` (N x 3) onto ``dst`` (N x 3), N >= 3 non-collinear points."""
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise BadInputError(f"umeyama needs two N x 3 arrays with N >= 3, got {src.shape} and {dst.shape}")
    if not (np.isfinite(src).all() and np.isfinite(dst).all()):
        raise BadInputError("umeyama: NaN or inf in the points")
    ms, md = src.mean(0), dst.mean(0)
    xs, xd = src - ms, dst - md
    var_s = float((xs ** 2).sum()) / len(src)
    if var_s < 1e-18:
        raise BadInputError("umeyama: the source points are all the same")
    U, D, Vt = np.linalg.svd(xd.T @ xs / len(src))
    W = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        W[2, 2] = -1.0
    R = U @ W @ Vt
    s = float(np.trace(np.diag(D) @ W) / var_s) if with_scale else 1.0
    t = md - s * R @ ms
    res = dst - (s * src @ R.T + t)
    return Similarity(s, R, t, float(np.sqrt((res ** 2).sum(1).mean())), len(src))


def rotation_mean(rotations: np.ndarray) -> np.ndarray:
    """The chordal L2 mean of rotation matrices (N x 3 x 3): the rotation nearest their average."""
    U, _, Vt = np.linalg.svd(np.asarray(rotations, dtype=np.float64).sum(0))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return R


def similarity_with_rotation(src: np.ndarray, dst: np.ndarray, R: np.ndarray) -> Similarity:
    """Scale and translation for a known rotation: least squares on ``dst = s R src + t``."""
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    xs = (src - src.mean(0)) @ R.T
    xd = dst - dst.mean(0)
    den = float((xs ** 2).sum())
    if den < 1e-18:
        raise BadInputError("similarity: the source points are all the same")
    s = float((xs * xd).sum() / den)
    t = dst.mean(0) - s * R @ src.mean(0)
    res = dst - (s * src @ R.T + t)
    return Similarity(s, R, t, float(np.sqrt((res ** 2).sum(1).mean())), len(src), "orientations")


@dataclass
class ScaleConfig:
    buffer_pairs: int = 12  # circular buffer length: 12 pairs of 0.25 m follow a drifting scale within 3 m
    min_pairs: int = 6  # no alignment before this many pairs
    min_baseline_m: float = 0.25  # the vehicle moves this far between pairs (parallax)
    min_spread_m: float = 1.0  # the buffered vehicle positions span at least this far
    collinear_ratio: float = 0.05  # second / first singular value below this: positions are a line
    max_rms_fraction: float = 0.1  # a fit whose residual exceeds this share of the spread is not trusted

    def validate(self) -> "ScaleConfig":
        if self.buffer_pairs < self.min_pairs or self.min_pairs < 3:
            raise BadInputError("scale alignment needs buffer_pairs >= min_pairs >= 3")
        if self.min_baseline_m <= 0:
            raise BadInputError("scale alignment min_baseline_m must be > 0")
        return self


class ScaleAligner:
    """The circular buffer of pose pairs and the similarity fitted on it (module docstring)."""

    def __init__(self, config: ScaleConfig | None = None):
        self.cfg = (config or ScaleConfig()).validate()
        self.pairs: deque = deque(maxlen=self.cfg.buffer_pairs)
        self.current: Similarity | None = None
        self.epoch: int | None = None
        self.rejected = 0

    def reset(self) -> None:
        self.pairs.clear()
        self.current = None

    def add(self, vo_position, vehicle_position, vo_R_wc=None, vehicle_R_wc=None, epoch: int | None = None
            ) -> bool:
        """Offer a pair (odometry camera position and, optionally, orientation; the vehicle's camera position and
        orientation, both camera-to-world in the same camera axes). A new odometry ``epoch`` (a re-initialised
        odometry: another frame) empties the buffer. Returns whether the pair was kept; refits when it was."""
        vo_p = np.asarray(vo_position, dtype=np.float64).reshape(3)
        veh_p = np.asarray(vehicle_position, dtype=np.float64).reshape(3)
        if not (np.isfinite(vo_p).all() and np.isfinite(veh_p).all()):
            self.rejected += 1
            return False
        if epoch is not None and epoch != self.epoch:
            self.reset()
            self.epoch = epoch
        if self.pairs and np.linalg.norm(veh_p - self.pairs[-1][1]) < self.cfg.min_baseline_m:
            return False
        rot = None
        if vo_R_wc is not None and vehicle_R_wc is not None:
            rot = np.asarray(vehicle_R_wc, dtype=np.float64) @ np.asarray(vo_R_wc, dtype=np.float64).T
            if not np.isfinite(rot).all():
                rot = None
        self.pairs.append((vo_p, veh_p, rot))
        self.current = self.fit()
        return True

    def fit(self) -> Similarity | None:
        """The similarity on the buffer, or None while it cannot be trusted (too few pairs, too little spread)."""
        if len(self.pairs) < self.cfg.min_pairs:
            return None
        src = np.array([p[0] for p in self.pairs])
        dst = np.array([p[1] for p in self.pairs])
        sv = np.linalg.svd(dst - dst.mean(0), compute_uv=False) / np.sqrt(len(dst))
        spread = float(np.ptp(dst, axis=0).max())
        if spread < self.cfg.min_spread_m:
            return None
        rots = [p[2] for p in self.pairs if p[2] is not None]
        try:
            if sv[1] < self.cfg.collinear_ratio * sv[0]:
                if not rots:
                    return None
                sim = similarity_with_rotation(src, dst, rotation_mean(np.array(rots)))
            else:
                sim = umeyama(src, dst)
        except BadInputError:
            return None
        if not (sim.scale > 0 and np.isfinite(sim.scale)) or sim.rms_m > self.cfg.max_rms_fraction * spread:
            return None
        return sim

    @property
    def scale(self) -> float | None:
        return None if self.current is None else self.current.scale
