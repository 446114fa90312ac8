"""The ``trailnav`` command sets its process environment before any heavy library starts."""

import os
import subprocess
import sys

import pytest

# Records OMP_WAIT_POLICY at the moment torch is first imported: OpenMP reads it once, when it starts.
PROBE = """
import os, sys
seen = []
class Probe:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" and not seen:
            seen.append(os.environ.get("OMP_WAIT_POLICY"))
        return None
sys.meta_path.insert(0, Probe())
import trailnav.cli
import torch
print(seen[0])
"""


def _policy_seen_by_torch(**env_overrides):
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    env.update(env_overrides)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.slow
def test_openmp_threads_sleep_by_default_before_torch_starts():
    assert _policy_seen_by_torch() == "PASSIVE"


@pytest.mark.slow
def test_an_explicit_wait_policy_wins():
    assert _policy_seen_by_torch(OMP_WAIT_POLICY="ACTIVE") == "ACTIVE"


def test_our_warnings_print_as_one_line_and_other_libraries_keep_pythons_format(monkeypatch):
    import warnings

    import trailnav.cpu
    from trailnav.cli import _one_line_warnings

    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)  # restored after the test
    _one_line_warnings()
    assert warnings.formatwarning("no native bf16", RuntimeWarning, trailnav.cpu.__file__, 23,
                                  "warnings.warn(...)") == "warning: no native bf16\n"
    other = warnings.formatwarning("deprecated", DeprecationWarning, "/usr/lib/python3/x.py", 7, "x()")
    assert other.startswith("/usr/lib/python3/x.py:7: DeprecationWarning: deprecated")
