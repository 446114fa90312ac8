"""A trail as a smooth curve: centreline generation (straight, gentle, zigzag, presets) and geometry queries.

The centreline is built from a curvature profile kappa(s): heading is its integral, position the integral of
the heading. That makes every kind of trail smooth (continuous tangent) and lets sharp turns be expressed as a
short arc of small radius. Everything is in the world ENU frame; z is filled in from the terrain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..control.frames import wrap_angle  # noqa: F401  (the one definition; sim.labels imports it from here)
from ..errors import BadInputError

TRAIL_KINDS = ("straight", "gentle", "zigzag", "mixed")
SAMPLE_M = 0.25  # centreline sample spacing


@dataclass(frozen=True)
class TrailPoint:
    """The trail point nearest a query: arc length s, ENU point, tangent yaw, signed lateral offset, width.

    ``lateral_offset`` > 0 means the query point is LEFT of the centre line (looking along the trail direction).
    """

    s: float
    point: np.ndarray
    tangent_yaw: float
    lateral_offset: float
    width: float


class Trail:
    """A sampled centreline with per-sample arc length, tangent yaw and width."""

    def __init__(self, points: np.ndarray, widths: np.ndarray):
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
            raise BadInputError("a trail needs at least 2 points of (x, y, z)")
        self.points = points
        self.widths = np.asarray(widths, dtype=np.float64)
        d = np.diff(points[:, :2], axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        yaw = np.arctan2(d[:, 1], d[:, 0])
        self.yaw = np.concatenate([yaw, yaw[-1:]])
        self._tree = cKDTree(points[:, :2])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def pose_at(self, s: float) -> tuple[np.ndarray, float]:
        """Centreline point (ENU, on the ground) and tangent yaw at arc length s (clamped to the trail)."""
        s = float(np.clip(s, 0.0, self.length))
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2))
        f = (s - self.s[i]) / max(self.s[i + 1] - self.s[i], 1e-9)
        p = self.points[i] + f * (self.points[i + 1] - self.points[i])
        return p, float(self.yaw[i])

    def width_at(self, s: float) -> float:
        return float(np.interp(s, self.s, self.widths))

    def nearest(self, xy) -> TrailPoint:
        """Project a point onto the centreline (exact projection on the nearest segments)."""
        q = np.asarray(xy, dtype=np.float64)[:2]
        _, idx = self._tree.query(q, k=min(4, len(self.points)))
        best = None
        for i in np.atleast_1d(idx):
            for j in (i - 1, i):
                if j < 0 or j >= len(self.points) - 1:
                    continue
                a, b = self.points[j, :2], self.points[j + 1, :2]
                ab = b - a
                t = float(np.clip(np.dot(q - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
                p = a + t * ab
                dist2 = float(np.sum((q - p) ** 2))
                if best is None or dist2 < best[0]:
                    best = (dist2, j, t)
        _, j, t = best
        s = self.s[j] + t * (self.s[j + 1] - self.s[j])
        point = self.points[j] + t * (self.points[j + 1] - self.points[j])
        yaw = float(self.yaw[j])
        dx, dy = q[0] - point[0], q[1] - point[1]
        lateral = math.cos(yaw) * dy - math.sin(yaw) * dx  # z of tangent x (q - p): > 0 = left
        return TrailPoint(float(s), point, yaw, float(lateral), self.width_at(s))

    def distance_field(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Approximate (distance to centreline, arc length s) for many points (nearest sample, 0.25 m spacing)."""
        d, i = self._tree.query(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        return d, self.s[i]


def _smooth_noise(rng: np.random.Generator, n: int, corr: int) -> np.ndarray:
    """Zero-mean, unit-variance noise correlated over about ``corr`` samples (Gaussian-filtered white noise).

    It is scaled by the filter's own gain (the root of its squared weights), not by the sample's spread. A slice
    a few ``corr`` long is mostly a slow offset with little spread, and dividing by that spread once blew the
    offset up ~10x. Short "gentle"/"mixed" trails then became tight spirals (radius ~3 m for 40 m).
    """
    from scipy.ndimage import gaussian_filter1d

    w = rng.standard_normal(n + 6 * corr)
    f = gaussian_filter1d(w, corr, mode="wrap")[3 * corr:3 * corr + n]
    impulse = np.zeros(8 * corr + 1)
    impulse[4 * corr] = 1.0
    gain = float(np.sqrt(np.sum(gaussian_filter1d(impulse, corr, mode="constant") ** 2)))
    return f / gain


def curvature_profile(kind: str, length: float, rng: np.random.Generator, turns: int | None = None) -> np.ndarray:
    """kappa(s) in 1/m at SAMPLE_M spacing for a trail of the given kind."""
    if kind not in TRAIL_KINDS:
        raise BadInputError(f"trail kind {kind!r} is not one of {', '.join(TRAIL_KINDS)}")
    n = int(length / SAMPLE_M) + 1
    # A little wander on every trail: real paths are never ruler-straight.
    kappa = 0.004 * _smooth_noise(rng, n, int(6 / SAMPLE_M))
    if kind == "straight":
        return kappa * 0.5
    if kind in ("gentle", "mixed"):
        kappa += 0.025 * _smooth_noise(rng, n, int(18 / SAMPLE_M))
    if kind in ("zigzag", "mixed"):
        nturns = turns if turns is not None else max(1, int(length / (35 if kind == "zigzag" else 60)))
        # Turns evenly spread with jitter, alternating direction (zigzag), angle 45-110 deg, radius 3-8 m.
        centres = (np.arange(nturns) + 0.5) / nturns * length
        centres += rng.uniform(-0.25, 0.25, nturns) * length / max(nturns, 1)
        sign = rng.choice([-1.0, 1.0])
        for c in centres:
            ang = math.radians(rng.uniform(45, 110))
            radius = rng.uniform(3.0, 8.0)
            arc = ang * radius
            i0, i1 = int((c - arc / 2) / SAMPLE_M), int((c + arc / 2) / SAMPLE_M)
            i0, i1 = max(i0, 0), min(max(i1, i0 + 1), n)
            kappa[i0:i1] += sign / radius
            if kind == "zigzag" or rng.random() < 0.5:
                sign = -sign
    return kappa


def centreline_xy(kappa: np.ndarray, start_yaw: float = 0.0) -> np.ndarray:
    yaw = start_yaw + np.concatenate([[0.0], np.cumsum(kappa[:-1]) * SAMPLE_M])
    step = np.stack([np.cos(yaw), np.sin(yaw)], axis=1) * SAMPLE_M
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(step[:-1], axis=0)])
    return xy


def widths_profile(length: float, lo: float, hi: float, rng: np.random.Generator) -> np.ndarray:
    n = int(length / SAMPLE_M) + 1
    mid, amp = (lo + hi) / 2, (hi - lo) / 2
    base = rng.uniform(lo, hi)
    w = base + 0.5 * amp * _smooth_noise(rng, n, int(15 / SAMPLE_M))
    return np.clip(w, lo, hi)
