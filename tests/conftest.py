"""Test-wide setup: tests/shared_data.py importable from every test folder (``from shared_data import ...``), and
one local Ray instance for the tests that need one (``ray_local``)."""

import os
import sys
from pathlib import Path

import pytest

# pytest's default (prepend) import mode puts this folder on sys.path already; inserting it here keeps the helper
# importable under --import-mode=importlib too, which adds no test folder to sys.path.
_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)


def pytest_runtest_teardown(item, nextitem):
    """Lightning restores every signal's Python-level handler when a fit ends, and SIG_DFL for SIGSEGV switches
    off the faulthandler pytest installed: a native crash later in the session would then print no stack.
    Switched back on after each test (to the file pytest gave it), a crash names its test and its line."""
    import faulthandler

    from _pytest.faulthandler import fault_handler_stderr_fd_key

    fd = item.config.stash.get(fault_handler_stderr_fd_key, None)
    if fd is not None:
        faulthandler.disable()
        faulthandler.enable(file=fd, all_threads=True)


@pytest.fixture(scope="session")
def ray_local(tmp_path_factory):
    """One real local Ray instance of 2 CPUs for every test that runs tasks on Ray (starting one takes seconds).
    Its workers kill themselves (os._exit, as a native crash) the first time they start a dataset's trail 2 and an
    experiment's flight 1: the markers returned exist once that happened. The crash setting reaches the workers
    only, through Ray's runtime environment, never this process's local pools."""
    ray = pytest.importorskip("ray")
    from trailnav import cluster

    root = tmp_path_factory.mktemp("ray")
    markers = {"trail-2": root / "trail-2", "flight-1": root / "flight-1"}
    env = {"TRAILNAV_TEST_CRASH_ONCE": ",".join(f"{k}:{v}" for k, v in markers.items())}
    old = os.environ.get("TRAILNAV_TEST_CRASH_ONCE")
    os.environ.update(env)
    try:
        ray.init(num_cpus=2, **cluster.init_kwargs())
    finally:
        if old is None:
            os.environ.pop("TRAILNAV_TEST_CRASH_ONCE")
        else:
            os.environ["TRAILNAV_TEST_CRASH_ONCE"] = old
    yield markers
    ray.shutdown()
