"""The flown trajectory, sampled at the pilot's rate, and the flight summary computed from it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..runs import write_bytes_atomic
from .safety import Override, autonomy_pct, overridden_time

COLUMNS = ("t", "x", "y", "z", "yaw", "s", "lateral", "yaw_error", "overriding", "turn_deg")


@dataclass
class FlightTrace:
    """Ground-truth samples of one flight (true pose, trail progress, lateral offset, who was flying)."""

    rows: list[tuple] = field(default_factory=list)
    _stream: Any = field(default=None, repr=False)

    def stream(self, path) -> None:
        """Also write each sample to ``path`` as it comes (a line at a time), so a flight killed outright keeps
        its trace up to the kill; ``save_csv`` at the end writes the same file whole."""
        self._stream = open(path, "w", buffering=1)
        self._stream.write(",".join(COLUMNS) + "\n")
        for row in self.rows:
            self._stream.write(_csv_line(row))

    def close_stream(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None

    def add(self, t: float, position, yaw: float, s: float, lateral: float, yaw_error: float,
            overriding: bool, turn_deg: float = math.nan) -> None:
        p = np.asarray(position, dtype=np.float64)
        row = (float(t), float(p[0]), float(p[1]), float(p[2]), float(yaw), float(s), float(lateral),
               float(yaw_error), 1.0 if overriding else 0.0, float(turn_deg))
        self.rows.append(row)
        if self._stream is not None:
            self._stream.write(_csv_line(row))

    def __len__(self) -> int:
        return len(self.rows)

    def arrays(self) -> dict[str, np.ndarray]:
        a = np.asarray(self.rows, dtype=np.float64).reshape(-1, len(COLUMNS))
        return {name: a[:, i] for i, name in enumerate(COLUMNS)}

    def save_csv(self, path) -> None:
        self.close_stream()
        write_bytes_atomic(path, ("".join([",".join(COLUMNS) + "\n", *map(_csv_line, self.rows)])).encode())


def _csv_line(row) -> str:
    return ",".join(f"{v:.6g}" for v in row) + "\n"


def path_length(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.sum(np.hypot(np.diff(x), np.diff(y)))) if len(x) > 1 else 0.0


def summarize(trace: FlightTrace, overrides: list[Override], t0: float, t1: float, *, collisions: int,
              realtime_factor: float, s_start: float | None = None) -> dict:
    """The flight summary (``summary.json``'s headline numbers) over the autonomous phase [t0, t1]."""
    a = trace.arrays()
    m = (a["t"] >= t0 - 1e-9) & (a["t"] <= t1 + 1e-9)
    t, x, y, s, lat = a["t"][m], a["x"][m], a["y"][m], a["s"][m], a["lateral"][m]
    flight_s = max(0.0, t1 - t0)
    length = path_length(x, y)
    s0 = s_start if s_start is not None else (float(s[0]) if len(s) else 0.0)
    return {
        "distance_m": round(float(s.max() - s0) if len(s) else 0.0, 3),  # progress along the trail
        "path_length_m": round(length, 3),  # horizontal path actually flown
        "flight_time_s": round(flight_s, 3),
        "mean_speed_mps": round(length / flight_s, 4) if flight_s > 0 else 0.0,
        "autonomy_pct": round(autonomy_pct(overrides, t0, t1), 3),
        "overrides": len(overrides),
        "override_time_s": round(overridden_time(overrides, t0, t1), 3),
        "mean_abs_lateral_m": round(float(np.mean(np.abs(lat))) if len(lat) else 0.0, 4),
        "max_abs_lateral_m": round(float(np.max(np.abs(lat))) if len(lat) else 0.0, 4),
        "collisions": int(collisions),
        "realtime_factor": round(float(realtime_factor), 3),
    }
