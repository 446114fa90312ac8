"""`trailnav sim bench` options: bad values end in one error line before any work."""

import os
import subprocess
import sys

import pytest

from trailnav.errors import BadInputError
from trailnav.sim.bench import run_bench


@pytest.mark.slow
def test_negative_threads_are_refused():
    # --threads -1 was accepted and set LP_NUM_THREADS=-1 for llvmpipe.
    with pytest.raises(BadInputError, match="--threads must be at least 1"):
        run_bench(frames=5, threads=-1)
    assert os.environ.get("LP_NUM_THREADS") != "-1"
    r = subprocess.run([sys.executable, "-m", "trailnav", "sim", "bench", "--threads", "-1", "--frames", "5"],
                       env=dict(os.environ, MUJOCO_GL="egl"), capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.strip().splitlines() == ["error: --threads must be at least 1 (or 0 = all cores), got -1"]
