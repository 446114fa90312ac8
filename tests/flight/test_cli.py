"""`trailnav fly` (simulated) from the command line: a flight on ground truth writes its run folder and prints
one JSON line; bad input is one clear error line."""

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("trailnav.sim.quadrotor")


def run(*args, env=None):
    e = {**os.environ, "MUJOCO_GL": "egl", **(env or {})}
    return subprocess.run([sys.executable, "-m", "trailnav", *args], capture_output=True, text=True, env=e,
                          timeout=300)


def test_fly_simulated_json(tmp_path):
    out = tmp_path / "run"
    r = run("fly", "--backend", "oracle", "--trail", "straight", "--distance", "4", "--seed", "900301",
            "--no-video", "--json", "--out", str(out), "--set", "mcap=false")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["trail"] == "straight" and summary["seed"] == 900301 and summary["completed"]
    assert json.loads((out / "summary.json").read_text())["distance_m"] == summary["distance_m"]
    assert (out / "topdown.png").is_file() and not (out / "onboard.mp4").exists()


def test_fly_errors_are_one_line(tmp_path):
    r = run("fly", "--trail", "spiral", "--backend", "oracle", "--out", str(tmp_path / "x"))
    assert r.returncode == 1 and r.stderr.strip().count("\n") == 0 and "--trail" in r.stderr
    r = run("fly", "--out", str(tmp_path / "y"), env={"TRAILNAV_MODEL": str(tmp_path / "missing.safetensors")})
    assert r.returncode == 1 and "--backend oracle" in r.stderr and "Traceback" not in r.stderr
    r = run("fly", "--backend", "oracle", "--set", "nonsense=1", "--out", str(tmp_path / "z"))
    assert r.returncode == 1 and "nonsense" in r.stderr
