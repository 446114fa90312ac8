"""Many simulated flights: one after another in this process (a progress bar each), in local processes
(``workers``) or as Ray tasks (``ray``: a cluster address, ``trailnav.cluster``), one flight per task.

A flight is a ``FlightJob`` (its settings as a dict, its run folder) and a top-level function ``fn(job, progress)``
that flies it, or takes it from its folder when a killed or earlier run already flew it under the same settings,
and returns what the experiment keeps of it (a row). Every way of running calls the same function on the same job,
so the rows do not depend on where a flight ran; with a fixed compute latency (``LatencyConfig``) and a fixed
thread count a flight is a deterministic function of its settings, and its files are the same bytes anywhere
(the timing fields of its summary aside: ``TIMING_KEYS``).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .. import cluster
from .. import config as config_io
from ..errors import BadInputError, TrailnavError
from ..runs import read_json, write_json
from .simflight import FlightConfig, SimFlight

# summary fields that measure this machine's speed, not the flight: the only ones two runs may differ in
TIMING_KEYS = ("realtime_factor", "wall_s", "modules")
# A local pool in which no flight lands for this long has a blocked worker (a flight flies at 0.2x real time or
# better, 1 m/s at most): its workers are killed and what is missing is reported, rather than waiting forever.
STALL_MIN_S = 1800.0
STALL_S_PER_M = 20.0


@dataclass(frozen=True)
class FlightJob:
    label: str  # how progress bars and errors name it ("zigzag test #3")
    folder: str  # its run folder (absolute: a Ray worker's working directory is not the driver's)
    config: dict  # its FlightConfig, as ``trailnav.config.to_dict`` writes it
    index: int = 0  # its place in the run (the order of the rows)
    extra: dict = field(default_factory=dict)  # what the experiment's flight function needs besides

    @property
    def goal_m(self) -> float:
        return float(flight_config(self).resolved_distance())


def flight_config(job: FlightJob) -> FlightConfig:
    return config_io.from_dict(FlightConfig, job.config)


def cached_summary(job: FlightJob) -> dict | None:
    """The summary of the job's flight when its folder holds one flown under the same settings and today's
    simulator, recording what the tables read (``experiments.reusable``); None when it has to be flown (again)."""
    from .experiments import reusable

    folder = Path(job.folder)
    try:
        flown = read_json(folder / "flown.json", {}) if (folder / "flown.json").is_file() else {}
        summary = read_json(folder / "summary.json", {}) if flown else {}
    except BadInputError:  # torn by a power cut: flown again
        return None
    if flown.get("config") == job.config and summary and reusable(summary):
        return summary
    return None


def fly(job: FlightJob, progress=None):
    """Fly the job (its run folder as ``trailnav fly`` writes it, plus flown.json: the settings it was flown
    under), or reuse its folder's flight; returns ``(summary, flight)``, flight None when reused."""
    summary = cached_summary(job)
    if summary is not None:
        return summary, None
    flight = SimFlight(flight_config(job), job.folder, progress=progress)
    summary = flight.run()
    write_json(Path(job.folder) / "flown.json", {"config": job.config})  # last: the mark that it is whole
    return summary, flight


def fly_summary(job: FlightJob, progress=None) -> dict:
    """The plain flight function: the flight's summary."""
    return fly(job, progress)[0]


def check_workers(workers: int, ray: str | None) -> None:
    """``--workers`` and ``--ray`` checked (one line each), before any run folder or flight."""
    ray = cluster.check_address(ray)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise BadInputError(f"--workers must be a whole number of at least 1, got {workers!r}")
    if ray is not None and workers != 1:
        raise BadInputError("--workers and --ray exclude each other: Ray gives each flight its own CPU")


def run_flights(fn: Callable, jobs: list[FlightJob], *, workers: int = 1, ray: str | None = None,
                progress_ctx: Callable | None = None, on_done: Callable | None = None,
                progress: bool = True, stall_s: float | None = None) -> list:
    """``fn(job, progress)`` for every job; returns the results in the order of ``jobs``. ``on_done(job,
    result)`` as each lands (in the order they finish when parallel). One process: ``progress_ctx(label, goal_m)``
    gives each flight its bar (``flight.progress``); parallel: one bar of flights. A flight that raises is
    reported after the others finish (one line; a rerun flies only what is missing). Local processes: when no
    flight lands for ``stall_s`` (default: ``STALL_MIN_S`` or ``STALL_S_PER_M`` per metre of the longest
    flight), the workers are killed and the flights not landed are reported the same way."""
    check_workers(workers, ray)
    if not jobs:
        return []
    results: list = [None] * len(jobs)
    errors: list[str] = []
    if ray is None and workers == 1:
        for k, job in enumerate(jobs):
            ctx = progress_ctx(job.label, job.goal_m) if progress_ctx else contextlib.nullcontext(None)
            with ctx as cb:
                results[k] = fn(job, cb)
            if on_done is not None:
                on_done(job, results[k])
        return results
    bar = _bar(len(jobs), progress)
    try:
        def landed(k: int, result) -> None:
            results[k] = result
            bar.update(1)
            if on_done is not None:
                on_done(jobs[k], result)

        if ray is not None:
            cluster.run_tasks(ray, _ray_flight, [(fn, job, k) for k, job in enumerate(jobs)],
                              on_done=lambda r: landed(r[0], r[1]))
        else:
            if stall_s is None:
                stall_s = max(STALL_MIN_S, STALL_S_PER_M * max(job.goal_m for job in jobs))
            errors = _pool(fn, jobs, workers, landed, stall_s)
    finally:
        bar.close()
    if errors:
        raise TrailnavError(f"{len(errors)} of {len(jobs)} flight(s) failed ({errors[0]}); the others are kept: "
                            f"rerun the same command to fly what is missing")
    return results


def _bar(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="flight", desc="flights", disable=not enabled, dynamic_ncols=True)


def _ray_flight(fn: Callable, job: FlightJob, k: int):
    """One flight as a Ray task (a lost worker's flight is retried by Ray and flies its folder again; its
    environment is ``cluster.WORKER_ENV``, set by ``cluster.connect``)."""
    cluster.maybe_crash_for_test(f"flight-{k}")
    return k, fn(job, None)


def _setup_worker() -> None:
    """A local pool's process gets what a Ray worker gets."""
    for key, value in cluster.WORKER_ENV.items():
        os.environ.setdefault(key, value)


def _pool_flight(fn: Callable, job: FlightJob, k: int):
    cluster.maybe_crash_for_test(f"flight-{k}")
    cluster.maybe_hang_for_test(f"flight-{k}")
    try:
        return k, fn(job, None), None
    except Exception as e:  # reported by the parent after the other flights finish
        return k, None, f"{job.label}: {type(e).__name__}: {e}".splitlines()[0]


def _pool(fn: Callable, jobs: list[FlightJob], workers: int, landed: Callable, stall_s: float) -> list[str]:
    """The jobs in ``workers`` local processes (spawned: a forked MuJoCo / OpenVINO state is not safe)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    errors: list[str] = []
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx, initializer=_setup_worker) as pool:
        pending = {pool.submit(_pool_flight, fn, job, k) for k, job in enumerate(jobs)}
        while pending:
            done, pending = wait(pending, timeout=stall_s, return_when=FIRST_COMPLETED)
            if not done:
                # the executor has no public way to stop a blocked worker: end its processes, which breaks
                # the pool, so every flight still pending fails at once and the pool shuts down
                for proc in list(getattr(pool, "_processes", {}).values()):
                    proc.terminate()
                errors.append(f"{len(pending)} flight(s) never landed: no flight finished in {stall_s:.0f} s "
                              f"(a blocked worker); its processes were stopped")
                break
            for f in done:
                try:
                    k, result, err = f.result()
                except BrokenProcessPool:
                    errors.append("a worker process died")
                    continue
                if err:
                    errors.append(err)
                else:
                    landed(k, result)
    return errors
