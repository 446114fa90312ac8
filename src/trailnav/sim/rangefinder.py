"""A downward laser range finder like the paper's Lidar Lite V3, and the terrain estimate an autopilot makes from it.

The sensor measures along the body's down axis, so a tilted vehicle reads the slant range to where the tilted beam
meets the ground. It samples at its own rate and holds the last sample in between (what a driver polling it
reports). A sample has no return when the ground is out of range, when the beam meets the ground at a grazing
angle (little light comes back from steep ground), and now and then at random. Noise is Gaussian, the reading is
whole centimetres (the Lidar Lite's resolution and DISTANCE_SENSOR's unit). Randomness comes from its own stream of
the flight seed, so a flight stays reproducible and the quadrotor's own noise is unchanged by the sensor.

Where the beam meets the ground comes from a *ground cast*: ``cast(origin, unit_direction) -> (distance, unit
normal)`` or None. ``mujoco_ground_cast`` casts against the physics model's ground (the height field the vehicle
lands on, a few microseconds per cast); ``height_function_cast`` marches along any vectorised ``height(x, y)``
(a world's terrain function, an analytic slope in tests). Objects on the ground (rocks, undergrowth) are not seen.

``TerrainEstimate`` is the autopilot's side (PX4's terrain estimator with range-aided height, MPC_ALT_MODE 1):
ground height = own height estimate - range along the tilted beam, held through readings with no return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import BadInputError
from .controller import quat_to_rot

GroundCast = Callable[[np.ndarray, np.ndarray], "tuple[float, np.ndarray] | None"]

_STREAM = 0x4C4C3356  # "LL3V": the sensor's random stream, apart from the quadrotor's own (seeded with the seed alone)
NO_RETURN = ("out_of_range", "grazing", "dropout")


@dataclass(frozen=True)
class RangeFinderConfig:
    """Lidar Lite V3-like defaults (datasheet: 5 cm to 40 m, +-2.5 cm accuracy beyond 1 m, 1 cm resolution)."""

    min_range_m: float = 0.05
    max_range_m: float = 40.0
    noise_m: float = 0.015  # 1 sigma: +-2.5 cm is about 1.7 sigma
    resolution_m: float = 0.01
    rate_hz: float = 100.0  # samples per second; the last one is held in between
    dropout_rate: float = 0.01  # fraction of in-range samples with no return for no visible reason
    grazing_start_deg: float = 55.0  # incidence angle (beam vs ground normal) where returns begin to fail
    grazing_limit_deg: float = 70.0  # and beyond which none come back
    mount_m: tuple[float, float, float] = (0.0, 0.0, -0.05)  # sensor position in the body frame (FLU): underneath

    def validate(self) -> "RangeFinderConfig":
        if not (0.0 <= self.min_range_m < self.max_range_m and math.isfinite(self.max_range_m)):
            raise BadInputError(f"range finder: need 0 <= min_range_m < max_range_m, got {self.min_range_m}, "
                                f"{self.max_range_m}")
        if not (self.noise_m >= 0 and self.resolution_m >= 0 and math.isfinite(self.noise_m + self.resolution_m)):
            raise BadInputError("range finder: noise_m and resolution_m must be finite and >= 0")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise BadInputError(f"range finder: rate_hz must be > 0, got {self.rate_hz}")
        if not 0.0 <= self.dropout_rate <= 1.0:
            raise BadInputError(f"range finder: dropout_rate must be in [0, 1], got {self.dropout_rate}")
        if not 0.0 <= self.grazing_start_deg <= self.grazing_limit_deg <= 90.0:
            raise BadInputError("range finder: need 0 <= grazing_start_deg <= grazing_limit_deg <= 90")
        if len(self.mount_m) != 3 or not all(math.isfinite(float(v)) for v in self.mount_m):
            raise BadInputError("range finder: mount_m must be three finite numbers")
        return self


@dataclass(frozen=True)
class RangeReading:
    """One sample: ``range_m`` along the beam (metres), None when nothing came back (``status`` says why)."""

    t: float
    range_m: float | None
    status: str  # "ok" or one of NO_RETURN


class RangeFinder:
    """The sensor. ``update`` once per physics step (or more often): it measures when a sample is due and returns
    the sample held until the next one. Counters cover the samples taken with ``in_flight`` true."""

    def __init__(self, config: RangeFinderConfig | None = None, seed: int = 0):
        self.cfg = (config or RangeFinderConfig()).validate()
        self.rng = np.random.default_rng([int(seed) & 0xFFFFFFFFFFFFFFFF, _STREAM])
        self.reading: RangeReading | None = None
        self.next_t = -math.inf
        self.counts = {"samples": 0, "readings": 0, **{k: 0 for k in NO_RETURN}}
        self.longest_gap_s = 0.0
        self._gap_since: float | None = None  # in flight: time of the last return (or of the flight's first sample)

    def due(self, t: float) -> bool:
        return t >= self.next_t - 1e-6

    def update(self, t: float, position, attitude, cast: GroundCast, in_flight: bool = True) -> RangeReading:
        if self.due(t):
            self.measure(t, position, attitude, cast, in_flight)
        return self.reading

    def measure(self, t: float, position, attitude, cast: GroundCast, in_flight: bool = True) -> RangeReading:
        """Take a sample now (pose: ENU position of the body, wxyz quaternion body FLU -> world ENU)."""
        cfg = self.cfg
        R = quat_to_rot(np.asarray(attitude, dtype=np.float64))
        origin = np.asarray(position, dtype=np.float64) + R @ np.asarray(cfg.mount_m, dtype=np.float64)
        beam = -R[:, 2]
        # the same draws every sample, whatever happens to it: the stream never depends on the terrain
        noise, u_graze, u_drop = self.rng.standard_normal(), self.rng.random(), self.rng.random()
        hit = cast(origin, beam)
        status, value = "out_of_range", None
        if hit is not None:
            d, normal = hit
            r = d + cfg.noise_m * noise
            if cfg.resolution_m > 0:
                r = round(r / cfg.resolution_m) * cfg.resolution_m
            incidence = math.degrees(math.acos(min(1.0, abs(float(np.dot(beam, normal))))))
            span = cfg.grazing_limit_deg - cfg.grazing_start_deg
            p_graze = float(incidence > cfg.grazing_start_deg) if span <= 0 else \
                min(1.0, max(0.0, (incidence - cfg.grazing_start_deg) / span))
            if not cfg.min_range_m <= r <= cfg.max_range_m:
                status = "out_of_range"
            elif u_graze < p_graze:
                status = "grazing"
            elif u_drop < cfg.dropout_rate:
                status = "dropout"
            else:
                status, value = "ok", float(r)
        self.reading = RangeReading(float(t), value, status)
        self.next_t = (math.floor(t * cfg.rate_hz + 1e-6) + 1) / cfg.rate_hz
        if in_flight:
            self._count(float(t), status)
        else:
            self._gap_since = None
        return self.reading

    def _count(self, t: float, status: str) -> None:
        self.counts["samples"] += 1
        self.counts["readings" if status == "ok" else status] += 1
        if self._gap_since is None:
            self._gap_since = t
        self.longest_gap_s = max(self.longest_gap_s, self._current_gap(t))
        if status == "ok":
            self._gap_since = t

    def _current_gap(self, t: float) -> float:
        """Time since the last return in flight, less one sample period (back-to-back returns: no gap)."""
        return 0.0 if self._gap_since is None else max(0.0, t - self._gap_since - 1.0 / self.cfg.rate_hz)

    def stats(self) -> dict:
        """In-flight counters: samples, readings (returns), dropouts (in range, nothing came back: grazing or
        random), out_of_range, and the longest time without a return (seconds; a gap still open counts)."""
        c = self.counts
        gap = self.longest_gap_s
        if self.reading is not None and self._gap_since is not None:
            gap = max(gap, self._current_gap(self.reading.t))
        return {"rate_hz": self.cfg.rate_hz, "samples": c["samples"], "readings": c["readings"],
                "dropouts": c["grazing"] + c["dropout"], "grazing": c["grazing"], "random_dropouts": c["dropout"],
                "out_of_range": c["out_of_range"], "longest_gap_s": round(gap, 3)}


class TerrainEstimate:
    """Ground height under the vehicle as an autopilot holding height above ground estimates it: its own height
    estimate (odometry) minus the range along the tilted beam, both taken with its own attitude estimate. A
    sample with no return keeps the last estimate (PX4 holds its terrain state when the range finder has none)."""

    def __init__(self, ground_z: float, mount_m=RangeFinderConfig.mount_m):
        self.ground_z = float(ground_z)
        self.mount = np.asarray(mount_m, dtype=np.float64)
        self.updates = 0
        self.held = 0

    def update(self, position, attitude, range_m: float | None) -> float:
        self.updates += 1
        if range_m is None or not math.isfinite(range_m):
            self.held += 1
            return self.ground_z
        R = quat_to_rot(np.asarray(attitude, dtype=np.float64))
        sensor_z = float(position[2]) + float(R[2] @ self.mount)
        self.ground_z = sensor_z - float(range_m) * float(R[2, 2])
        return self.ground_z


# ---------------------------------------------------------------------- ground casts
def mujoco_ground_cast(model, data, geom_id: int) -> GroundCast:
    """Cast against one MuJoCo geom (the physics model's ground: a height field, or a plane on flat worlds)."""
    import mujoco

    hfield = int(model.geom_type[geom_id]) == int(mujoco.mjtGeom.mjGEOM_HFIELD)
    gtype = int(model.geom_type[geom_id])
    normal = np.zeros(3)

    def cast(origin, direction):
        o = np.asarray(origin, dtype=np.float64)
        v = np.asarray(direction, dtype=np.float64)
        if hfield:
            d = mujoco.mj_rayHfield(model, data, geom_id, o, v, normal)
        else:
            d = mujoco.mju_rayGeom(data.geom_xpos[geom_id], data.geom_xmat[geom_id], model.geom_size[geom_id], o, v,
                                   gtype, normal)
        return (float(d), normal.copy()) if d >= 0 else None

    return cast


def quadrotor_ground_cast(sim) -> GroundCast:
    """The ground cast of a ``trailnav.sim.quadrotor.QuadrotorSim``'s physics model."""
    return mujoco_ground_cast(sim.model, sim.data, sim._ground_geom)


def height_function_cast(height: Callable, max_m: float = 40.0, samples: int = 64) -> GroundCast:
    """Cast by marching along the beam over a vectorised ``height(x, y)``: samples denser near the sensor, the
    first crossing refined between its two samples, the normal from the height's gradient there."""
    frac = (np.arange(samples + 1) / samples) ** 2

    def cast(origin, direction):
        o = np.asarray(origin, dtype=np.float64)
        v = np.asarray(direction, dtype=np.float64)

        def above(ts):
            p = o[:, None] + v[:, None] * ts[None, :]
            return p[2] - np.asarray(height(p[0], p[1]), dtype=np.float64)

        ts = max_m * frac
        f = above(ts)
        if f[0] <= 0:
            return 0.0, np.array([0.0, 0.0, 1.0])  # the sensor is at or under the ground
        below = np.flatnonzero(f <= 0)
        if not len(below):
            return None
        i = int(below[0])
        ts = np.linspace(ts[i - 1], ts[i], 33)
        f = above(ts)
        j = int(np.flatnonzero(f <= 0)[0])
        t = ts[j - 1] + (ts[j] - ts[j - 1]) * f[j - 1] / (f[j - 1] - f[j])
        p = o + v * t
        e = 0.05
        hx = np.asarray(height(np.array([p[0] + e, p[0] - e, p[0], p[0]]),
                               np.array([p[1], p[1], p[1] + e, p[1] - e])), dtype=np.float64)
        n = np.array([-(hx[0] - hx[1]) / (2 * e), -(hx[2] - hx[3]) / (2 * e), 1.0])
        return float(t), n / np.linalg.norm(n)

    return cast

