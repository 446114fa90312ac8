"""Terrain height as a smooth random function of (x, y): a few long hills plus small bumps.

On hills the trail is benched: the tread (and a shoulder) is cut level across its width, blending back into the
hillside over a few metres, as real hillside trails are built; without it a trail on a side slope leans with the hill.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

BENCH_SHOULDER_M = 0.5  # level ground beyond the tread's edge
BENCH_BLEND_M = 2.5  # then back to the natural slope over this distance (cut bank uphill, fill downhill)


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


class Terrain:
    """z = height(x, y) in metres; a sum of random plane waves (hills) and short bumps, reproducible from rng."""

    def __init__(self, rng: np.random.Generator, hill_amplitude_m: float = 0.0, bump_amplitude_m: float = 0.06):
        self.hill_amplitude_m = float(hill_amplitude_m)
        waves = []
        if hill_amplitude_m > 0:
            for _ in range(5):
                wl = rng.uniform(50.0, 180.0)
                waves.append((rng.uniform(0, 2 * np.pi), 2 * np.pi / wl, rng.uniform(0, 2 * np.pi),
                              hill_amplitude_m * rng.uniform(0.3, 1.0) / 2.5))
        for _ in range(4):
            wl = rng.uniform(2.5, 9.0)
            waves.append((rng.uniform(0, 2 * np.pi), 2 * np.pi / wl, rng.uniform(0, 2 * np.pi),
                          bump_amplitude_m * rng.uniform(0.3, 1.0) / 2.0))
        self._waves = np.array(waves, dtype=np.float64).reshape(-1, 4)
        self._bench: tuple[cKDTree, np.ndarray, np.ndarray] | None = None

    def natural_height(self, x, y) -> np.ndarray:
        """The hillside before any trail was cut into it."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = np.zeros(np.broadcast(x, y).shape)
        for direction, k, phase, amp in self._waves:
            z += amp * np.sin(k * (np.cos(direction) * x + np.sin(direction) * y) + phase)
        return z

    def bench(self, centreline_xy: np.ndarray, widths: np.ndarray) -> None:
        """Cut the trail level across its width: near the trail the height becomes the centreline's natural height,
        averaged over nearby centreline samples (so where two legs of a switchback meet the ground stays
        continuous), blending back to the hillside past the tread's half-width + ``BENCH_SHOULDER_M``."""
        xy = np.asarray(centreline_xy, dtype=np.float64).reshape(-1, 2)
        z = self.natural_height(xy[:, 0], xy[:, 1])
        self._bench = (cKDTree(xy), z, np.asarray(widths, dtype=np.float64)[:len(xy)] / 2 + BENCH_SHOULDER_M)

    def height(self, x, y) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = self.natural_height(x, y)
        if self._bench is None:
            return z
        tree, zc, level = self._bench
        shape = z.shape
        q = np.column_stack([np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()])
        z = z.ravel().copy()
        reach = float(level.max()) + BENCH_BLEND_M
        d0, _ = tree.query(q, distance_upper_bound=reach)
        near = np.flatnonzero(np.isfinite(d0))
        for lo in range(0, len(near), 4096):  # bounded memory on large grids
            idx = near[lo:lo + 4096]
            # 96 samples = 24 m of centreline, more than the legs of a tight corner put within reach (~4 m)
            d, j = tree.query(q[idx], k=96, distance_upper_bound=reach)
            ok = np.isfinite(d)
            j = np.where(ok, j, 0)
            w = np.where(ok, 1.0 - _smoothstep((d - level[j]) / BENCH_BLEND_M), 0.0)
            total = w.sum(axis=1)
            target = (w * zc[j]).sum(axis=1) / np.maximum(total, 1e-12)
            strength = w.max(axis=1)
            z[idx] += strength * (target - z[idx])
        return z.reshape(shape)

    def height_at(self, x: float, y: float) -> float:
        return float(self.height(x, y))
