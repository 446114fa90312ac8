"""Test-wide setup: tests/shared_data.py importable from every test folder (``from shared_data import ...``)."""

import sys
from pathlib import Path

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
