"""Glue between the pilot and a vehicle, and a 20 Hz real-time clock that measures its own jitter.

``PilotLoop.tick`` is one iteration: read the vehicle state, step the pilot, send the setpoint, and forward
what the pilot asks of the autopilot (OFFBOARD, arming, landing), at most once per ``request_interval_s``
so a slow link is not flooded. It works the same on simulated and wall-clock time.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from ..messages import Setpoint
from .pilot import Pilot


class PilotLoop:
    def __init__(self, pilot: Pilot, vehicle, request_interval_s: float = 1.0):
        self.pilot, self.vehicle = pilot, vehicle
        self.request_interval_s = request_interval_s
        self._last_request: dict[str, float] = {}
        self.requests: list[tuple[float, str, object]] = []  # (t, request, result) for logs and tests

    def tick(self, t: float, trail=None, detections=None, obstacles=None, teleop=None) -> Setpoint | None:
        state = self.vehicle.state()
        sp = self.pilot.step(t, state, trail, detections, obstacles, teleop)
        self.vehicle.send(sp)
        if hasattr(self.vehicle, "send_command") and self.pilot.mode in ("navigate", "hover"):
            self.vehicle.send_command(self.pilot.command, self.pilot.has_command)  # RC-override vehicles
        req = self.pilot.request
        if req is not None and t - self._last_request.get(req, -1e9) >= self.request_interval_s:
            self._last_request[req] = t
            result = {"offboard": self.vehicle.set_offboard, "arm": self.vehicle.arm,
                      "land": self.vehicle.land}[req]()
            self.requests.append((t, req, result))
        return sp


class RateTimer:
    """Absolute-deadline scheduler (no drift): ``wait()`` sleeps until the next tick and returns its time.

    If an iteration overran by more than a period the schedule restarts from now rather than bursting.
    ``periods`` keeps the measured tick-to-tick intervals.
    """

    def __init__(self, rate_hz: float, keep: int = 100_000):
        self.period = 1.0 / rate_hz
        self._next = None
        self._last = None
        self.periods: deque[float] = deque(maxlen=keep)
        self.overruns = 0

    def wait(self) -> float:
        now = time.monotonic()
        if self._next is None:
            self._next = now
        delay = self._next - now
        if delay > 0:
            time.sleep(delay)
        elif -delay > self.period:
            self.overruns += 1
            self._next = now
        tick = time.monotonic()
        if self._last is not None:
            self.periods.append(tick - self._last)
        self._last = tick
        self._next += self.period
        return tick

    def stats(self) -> dict:
        """Period statistics in milliseconds; jitter = |period - nominal|."""
        p = np.asarray(self.periods, dtype=np.float64) * 1000.0
        if p.size == 0:
            return {"ticks": 0}
        j = np.abs(p - self.period * 1000.0)
        return {"ticks": int(p.size) + 1, "nominal_ms": self.period * 1000.0,
                "period_p50_ms": float(np.percentile(p, 50)), "period_p99_ms": float(np.percentile(p, 99)),
                "period_max_ms": float(p.max()), "jitter_p50_ms": float(np.percentile(j, 50)),
                "jitter_p99_ms": float(np.percentile(j, 99)), "jitter_max_ms": float(j.max()),
                "overruns": self.overruns}
