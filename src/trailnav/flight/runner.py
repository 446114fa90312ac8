"""Modules at their own rates on one clock: a small scheduler of periodic tasks with explicit timestamps.

Every task ticks at ``t_k = phase + k / rate`` on the run's clock (computed from k, so rates never drift);
ticks due at the same instant run in ``priority`` order (camera before TrailNet before the pilot), so one
frame can flow through the whole chain within one instant.

- Simulated time (``realtime=False``): lockstep. Before each tick the ``advance(t)`` callback moves the world
  (physics) to exactly ``t``, then the task runs; nothing waits on the wall clock, so a run is deterministic and
  as fast as the machine allows.
- Real time (``realtime=True``): the clock is the wall clock (``time.monotonic`` since start). The runner sleeps
  until a tick is due; a task that falls more than one period behind skips the ticks it missed (like ROS's
  ``Rate``), so its achieved rate shows the overload.

The runner measures, per task, the wall-clock latency of every call and the achieved rate on the run's clock.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import BadInputError


@dataclass
class Task:
    """A module called periodically with the tick's timestamp: ``fn(t)``."""

    name: str
    rate_hz: float
    fn: Callable[[float], object]
    priority: int = 0  # lower runs first when ticks coincide
    phase_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise BadInputError(f"task {self.name!r}: rate must be a positive number of Hz, got {self.rate_hz}")

    def tick_time(self, k: int) -> float:
        return self.phase_s + k / self.rate_hz


@dataclass
class TaskStats:
    name: str
    rate_hz: float
    ticks: int = 0
    skipped: int = 0  # ticks dropped because the task fell behind (real time only)
    over_budget: int = 0  # calls that took longer than one period of wall time
    first_t: float | None = None
    last_t: float | None = None
    latencies_s: list[float] = field(default_factory=list)

    @property
    def achieved_rate_hz(self) -> float:
        if self.ticks < 2 or self.last_t is None or self.first_t is None or self.last_t <= self.first_t:
            return 0.0
        return (self.ticks - 1) / (self.last_t - self.first_t)

    def summary(self) -> dict:
        lat = np.asarray(self.latencies_s, dtype=np.float64) * 1e3
        pct = (lambda q: float(np.percentile(lat, q))) if lat.size else (lambda q: 0.0)
        return {
            "rate_hz": self.rate_hz,
            "achieved_rate_hz": round(self.achieved_rate_hz, 3),
            "ticks": self.ticks,
            "skipped": self.skipped,
            "over_budget": self.over_budget,
            "latency_ms": {"mean": round(float(lat.mean()) if lat.size else 0.0, 3), "p50": round(pct(50), 3),
                           "p95": round(pct(95), 3), "max": round(float(lat.max()) if lat.size else 0.0, 3)},
        }


@dataclass
class RunStats:
    tasks: dict[str, TaskStats]
    t_start: float
    t_end: float
    wall_s: float
    stopped_by: str  # "until" | "stop" | "exhausted"

    @property
    def sim_s(self) -> float:
        return self.t_end - self.t_start

    @property
    def realtime_factor(self) -> float:
        """Run-clock seconds per wall second (> 1: faster than real time)."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else float("inf")

    def summary(self) -> dict:
        return {"duration_s": round(self.sim_s, 4), "wall_s": round(self.wall_s, 3),
                "realtime_factor": round(self.realtime_factor, 3), "stopped_by": self.stopped_by,
                "modules": {name: s.summary() for name, s in self.tasks.items()}}


class Runner:
    """Runs ``tasks`` on one clock, in simulated time (lockstep) or real time."""

    def __init__(self, tasks: list[Task], *, realtime: bool = False,
                 advance: Callable[[float], None] | None = None, start_t: float = 0.0,
                 keep_latencies: bool = True) -> None:
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise BadInputError(f"task names must be unique, got {names}")
        if not tasks:
            raise BadInputError("the runner needs at least one task")
        self.tasks = list(tasks)
        self.realtime = realtime
        self.advance = advance
        self.keep_latencies = keep_latencies
        self.t = start_t  # the run clock: the time of the tick being run
        self._start_t = start_t
        self.stats = {t.name: TaskStats(t.name, t.rate_hz) for t in tasks}
        self._heap: list[tuple[float, int, int, int]] = []
        for i, task in enumerate(self.tasks):
            k = max(0, math.ceil((start_t - task.phase_s) * task.rate_hz - 1e-9))
            heapq.heappush(self._heap, (task.tick_time(k), task.priority, i, k))
        self._wall0: float | None = None
        self._wall_total = 0.0

    def now(self) -> float:
        """The run clock: the current tick's time in simulation, wall seconds since start in real time."""
        if self.realtime and self._wall0 is not None:
            return self._start_t + time.monotonic() - self._wall0
        return self.t

    def run(self, until: float | None = None, stop: Callable[[], bool] | None = None,
            max_ticks: int | None = None) -> RunStats:
        """Run until the clock passes ``until``, ``stop()`` returns True (checked after every tick) or
        ``max_ticks`` ticks have run in total. Can be called again to continue."""
        wall_start = time.perf_counter()
        if self._wall0 is None:
            self._wall0 = time.monotonic()
        stopped_by = "exhausted"
        n = 0
        while self._heap:
            t, prio, i, k = self._heap[0]
            if until is not None and t > until + 1e-12:
                stopped_by = "until"
                self.t = max(self.t, until)
                if self.advance is not None and not self.realtime:
                    self.advance(self.t)
                break
            heapq.heappop(self._heap)
            task, st = self.tasks[i], self.stats[self.tasks[i].name]
            if self.realtime:
                late = self._wait_until(t)
                missed = int(late * task.rate_hz)  # whole periods behind: skip them
                if missed > 0:
                    st.skipped += missed
                    k += missed
                    t = task.tick_time(k)
                self.t = self.now()
            else:
                self.t = t
            if self.advance is not None:
                self.advance(self.t)
            c0 = time.perf_counter()
            task.fn(self.t)
            dt = time.perf_counter() - c0
            st.ticks += 1
            if st.first_t is None:
                st.first_t = self.t
            st.last_t = self.t
            if self.keep_latencies:
                st.latencies_s.append(dt)
            if dt > 1.0 / task.rate_hz:
                st.over_budget += 1
            heapq.heappush(self._heap, (task.tick_time(k + 1), prio, i, k + 1))
            n += 1
            if stop is not None and stop():
                stopped_by = "stop"
                break
            if max_ticks is not None and n >= max_ticks:
                stopped_by = "max_ticks"
                break
        self._wall_total += time.perf_counter() - wall_start
        return RunStats(self.stats, self._start_t, self.t, self._wall_total, stopped_by)

    def _wait_until(self, t: float) -> float:
        """Sleep until the run clock reaches ``t``; return how late we are (s, >= 0)."""
        while True:
            remaining = t - self.now()
            if remaining <= 0:
                return -remaining
            time.sleep(min(remaining, 0.05))
