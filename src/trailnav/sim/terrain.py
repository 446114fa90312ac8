"""Terrain height as a smooth random function of (x, y): a few long hills plus small bumps."""

from __future__ import annotations

import numpy as np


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

    def height(self, x, y) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = np.zeros(np.broadcast(x, y).shape)
        for direction, k, phase, amp in self._waves:
            z += amp * np.sin(k * (np.cos(direction) * x + np.sin(direction) * y) + phase)
        return z

    def height_at(self, x: float, y: float) -> float:
        return float(self.height(x, y))
