"""Running trailnav's embarrassingly parallel work on Ray (``--ray ADDRESS``): one task per trail or flight.

``ADDRESS``: ``local`` starts a Ray instance on this machine for the run (its cores; ``TRAILNAV_RAY_CPUS`` caps
them), ``auto`` joins the cluster this machine is part of (``ray start``), anything else is a cluster address
(``ray://HEAD:10001`` or ``HEAD:6379``). Every task writes its results where a local run would (the output folder
must be on a filesystem the workers share) and marks them done, so a rerun after a killed driver skips what was
finished; a task whose worker dies is retried by Ray (``MAX_RETRIES``), and a retried task rewrites its own
output from the start, so nothing is written twice. Results are the same bytes as a local run's: each task is
the same deterministic function of the settings and its index.

Ray is an optional dependency: ``pip install 'trailnav[cluster]'``.
"""

from __future__ import annotations

import contextlib
import os
from typing import Callable, Iterable

from .errors import BadInputError

MAX_RETRIES = 3  # a worker lost (killed, a node gone) is retried this often before its task fails
# what every worker process needs, as the local pool's initializer gives it
WORKER_ENV = {"MUJOCO_GL": "egl", "LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MAVLINK20": "1"}


def check_address(address: str | None) -> str | None:
    if address is None:
        return None
    a = address.strip()
    if not a:
        raise BadInputError("--ray needs local, auto or a cluster address (ray://HEAD:10001 or HEAD:6379)")
    return a


_started = False  # whether connect() started or joined Ray in this process (shutdown() ends only that one)


def init_kwargs() -> dict:
    """``ray.init``'s settings for trailnav's tasks: the workers' environment (``WORKER_ENV``, and the tests'
    crash hook when set), no dashboard, the workers' logs kept off the terminal."""
    crash = os.environ.get("TRAILNAV_TEST_CRASH_ONCE")
    env = {"env_vars": {**WORKER_ENV, **({"TRAILNAV_TEST_CRASH_ONCE": crash} if crash else {})}}
    return {"runtime_env": env, "log_to_driver": False, "include_dashboard": False}


def connect(address: str):
    """Start or join Ray for this run; a one-line error when Ray is missing or the cluster does not answer. A Ray
    already initialised in this process (by the caller's own code) is used as it is."""
    try:
        import ray
    except ImportError:
        raise BadInputError("--ray needs Ray: pip install 'trailnav[cluster]' (or pip install ray)") from None
    if ray.is_initialized():
        return ray
    kw = init_kwargs()
    try:
        if address == "local":
            cpus = os.environ.get("TRAILNAV_RAY_CPUS")
            ray.init(num_cpus=int(cpus) if cpus else None, **kw)
        else:
            ray.init(address=address, **kw)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise BadInputError(f"--ray {address}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    global _started
    _started = True
    return ray


def run_tasks(address: str, fn: Callable, args: Iterable[tuple], on_done: Callable | None = None,
              num_cpus: float = 1.0) -> list:
    """``fn(*a)`` for each ``a`` of ``args`` as Ray tasks (retried when a worker is lost); ``on_done(result)`` as
    each finishes, in the order they finish. Returns the results in the order of ``args``. A task that raises
    raises here, after the others have finished."""
    ray = connect(address)
    remote = ray.remote(num_cpus=num_cpus, max_retries=MAX_RETRIES, retry_exceptions=False)(fn)
    refs = [remote.remote(*a) for a in args]
    index = {r: k for k, r in enumerate(refs)}
    results: list = [None] * len(refs)
    errors = []
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for r in done:
            try:
                results[index[r]] = ray.get(r)
            except Exception as e:  # noqa: BLE001 - one task's failure is reported with the others'
                errors.append(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
                continue
            if on_done is not None:
                on_done(results[index[r]])
    if errors:
        raise BadInputError(f"{len(errors)} Ray task(s) failed ({errors[0]}); the others are done; rerun to retry")
    return results


def maybe_crash_for_test(task: str) -> None:
    """Test hook: TRAILNAV_TEST_CRASH_ONCE="<task>:<marker file>[,<task>:<marker>...]" kills the worker (like a
    native segfault) the first time it starts that task ("trail-2": a dataset's trail 2, "flight-1": the second
    flight of an experiment); the marker file makes it happen once across processes. An empty marker
    ("<task>:") crashes every time."""
    spec = os.environ.get("TRAILNAV_TEST_CRASH_ONCE")
    if not spec:
        return
    for item in spec.split(","):
        name, marker = item.split(":", 1)
        if name != task:
            continue
        if not marker:
            os._exit(139)
        if not os.path.exists(marker):
            with open(marker, "w") as f:
                f.write("crashed\n")
            os._exit(139)


def maybe_hang_for_test(task: str) -> None:
    """Test hook: TRAILNAV_TEST_HANG="<task>[,<task>...]" blocks the worker forever when it starts that task (as
    a worker that deadlocks at start-up does)."""
    spec = os.environ.get("TRAILNAV_TEST_HANG")
    if spec and task in spec.split(","):
        import time

        while True:
            time.sleep(3600)


@contextlib.contextmanager
def session():
    """Around a command that may run on Ray: whatever Ray it starts or joins ends with it, even on an error."""
    try:
        yield
    finally:
        shutdown()


def shutdown() -> None:
    """End the Ray instance ``connect`` started or joined for this run (one the caller's code started is left)."""
    global _started
    if not _started:
        return
    _started = False
    import ray

    if ray.is_initialized():
        ray.shutdown()
