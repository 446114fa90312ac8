"""Compute latency in simulated time: a module's output arrives after the time it took to compute, as on a drone.

In a lockstep flight nothing waits on the wall clock, so without this a network's estimate would reach the pilot
at the very instant its frame was taken, however long the network took. On a drone the module works on one frame
at a time: when it is free it takes the newest frame (older ones are dropped, a ROS queue of one), and its output
is published a compute time later, stamped with the frame's capture time. ``DelayedCompute`` plays that module in
simulated time, with either

- the **measured** wall-clock compute time of each call on this machine (``latency_ms`` None: the flight flies as
  fast as this CPU thinks; not repeatable to the bit, since wall times vary), or
- a **fixed** latency (``latency_ms`` set, e.g. 11 ms for a TX1-class TrailNet or 150 ms for a slow CPU): the
  same flight every time, whatever this machine's speed.

An optional one-thread executor runs the computation while the rest of the simulation (physics, the next render)
goes on; the result is waited for only when its delivery time has to be known.
"""

from __future__ import annotations

import math
from collections import deque
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..errors import BadInputError


# the experiments' fixed latency: the shipped model's two-pass f32 time on the AVX2 machine
# (56 ms) with a margin for a loaded companion computer
DEFAULT_LATENCY_MS = 80.0
# the object detector's, fixed too (its measured time inside a flight, p50 9.3 ms on a loaded Zen 5): where a
# detection lands then depends on the flight alone, not on the machine that flies it
DETECTOR_LATENCY_MS = 10.0
# the odometry's in the obstacle experiment, fixed too: the 25 Hz (40 ms a frame) the live stack gives it beside
# every other module on a 2-vCPU Zen 5 (docs/pilot.md); measured, it follows how loaded the flying machine is
ODOMETRY_LATENCY_MS = 40.0


@dataclass
class LatencyConfig:
    """Per-module compute latency of a simulated flight (``--set latency.trailnet_ms=80``)."""

    trailnet_ms: float | None = None  # None: each estimate's measured compute time on this machine
    detector_ms: float | None = None  # the same for the object detector's detections
    odometry_ms: float | None = None  # the same for the visual odometry's obstacles

    def validate(self) -> None:
        for name in ("trailnet_ms", "detector_ms", "odometry_ms"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and 0.0 <= v <= 2000.0):
                raise BadInputError(f"latency.{name} must be between 0 and 2000 ms (or null: measured), got {v}")

    def describe(self, name: str = "trailnet") -> str:
        v = getattr(self, f"{name}_ms")
        return "measured" if v is None else f"fixed {v:g} ms"


class DelayedCompute:
    """One compute-bound module in simulated time.

    ``compute(item)`` returns ``(output, seconds)``: the result and its measured compute time. Items have a
    capture time ``item.t``. ``offer(item)`` hands in a new input; ``poll(t)`` returns the outputs due by time
    ``t`` as ``(delivery_t, item, output)``, oldest first, and starts work on the newest waiting input whenever
    the module is free.
    """

    def __init__(self, compute: Callable[[Any], tuple[Any, float]], latency_s: float | None = None,
                 executor: Executor | None = None, keep: int = 4) -> None:
        self.compute = compute
        self.latency_s = latency_s
        self.executor = executor
        self._waiting: deque = deque(maxlen=keep)  # inputs not yet started (the newest ones)
        self._busy: tuple[float, Any, Future | tuple] | None = None  # (start_t, item, future or (out, seconds))
        self._free_at = -math.inf
        self._last_started_t = -math.inf
        self.dropped = 0  # inputs never computed because a newer one was taken
        self.delays_s: list[float] = []  # delivery minus capture, per output
        self.compute_s: list[float] = []

    def offer(self, item) -> None:
        if item.t > self._last_started_t:
            if len(self._waiting) == self._waiting.maxlen:
                self.dropped += 1
            self._waiting.append(item)

    def _result(self) -> tuple[Any, float]:
        start, item, job = self._busy
        if isinstance(job, Future):
            job = job.result()
            self._busy = (start, item, job)
        return job

    def _start(self, t: float) -> bool:
        if not self._waiting:
            return False
        start = max(self._free_at, self._waiting[0].t)
        if start > t + 1e-12:
            return False
        # the newest input there at ``start``: on a drone the module takes the latest frame when it gets free
        item = None
        while self._waiting and self._waiting[0].t <= start + 1e-12:
            if item is not None:
                self.dropped += 1
            item = self._waiting.popleft()
        self._last_started_t = item.t
        job = self.executor.submit(self.compute, item) if self.executor is not None else self.compute(item)
        self._busy = (start, item, job)
        return True

    def poll(self, t: float) -> list[tuple[float, Any, Any]]:
        out = []
        while True:
            if self._busy is None:
                if not self._start(t):
                    return out
                continue
            start, item, _ = self._busy
            if self.latency_s is not None and start + self.latency_s > t + 1e-12:
                return out  # a fixed latency is known without the result: keep computing in the background
            result, seconds = self._result()
            done = start + (self.latency_s if self.latency_s is not None else float(seconds))
            if done > t + 1e-12:
                return out
            self.compute_s.append(float(seconds))
            out.append((done, item, result))
            self.delays_s.append(done - item.t)
            self._free_at, self._busy = done, None

    def stats(self) -> dict:
        d = np.asarray(self.delays_s) * 1e3
        pct = (lambda q: round(float(np.percentile(d, q)), 3)) if d.size else (lambda q: None)
        return {"outputs": int(d.size), "dropped_inputs": self.dropped,
                "capture_to_delivery_ms": {"p50": pct(50), "p95": pct(95), "max": pct(100)}}
