"""Bad command lines end in one `error:` line and exit 1, before the work."""

import os
import subprocess
import sys

import pytest


def _trailnav(*args, cwd):
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "trailnav", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
@pytest.mark.parametrize("args,msg", [
    (["sim", "serve", "--bind-port", "70000"], "--bind-port must be 0-65535"),
    (["bench", "pilot", "--seconds", "0"], "--seconds must be at least 1"),
    (["bench", "infer", "--rounds", "0"], "--rounds"),
    (["bench", "infer", "--iters", "3", "--rounds", "5"], "--iters (3) must be at least --rounds (5)"),
    (["bench", "infer", "--out", "afolder"], "afolder: is a folder"),
    (["bench", "infer", "--omp-wait-policy", "FOO"], "--omp-wait-policy must be PASSIVE or ACTIVE, got 'FOO'"),
    (["bench", "infer", "--backends", ""], "--backends '' names no backend"),
    (["eval", "--data", "nowhere", "--plot", "afolder"], "afolder: is a folder"),
    (["eval", "--data", "nowhere", "--precision", "nonsense"], "--precision must be 32 or bf16"),
    (["demo", "--photos", "--photos-dir", "badphotos", "--out", "d"], "none of the 1 photos could be read"),
    (["sim", "world", "--set", "people=abc"], "people='abc': expected a whole number"),
    (["fly", "--connect", "udp:127.0.0.1:14599", "--camera", "0", "--altitude", "-5"], "--altitude must be"),
    (["export", "--to", "onnx", "--out", "afile/e.onnx"], "afile"),  # a file where a folder goes
    (["export", "--to", "openvino", "--out", "e.onnx"], "--to openvino writes a .xml file"),
    (["export", "--to", "openvino", "--int8", "--calib", "afolder", "--calib-limit", "0", "--out", "e.xml"],
     "--calib-limit must be >= 1"),
    (["export", "--to", "openvino", "--calib", "afolder", "--out", "e.xml"], "--calib goes with --int8"),
    (["export", "--to", "openvino", "--int8", "--calib", "nowhere", "--out", "e.xml"],
     "nowhere: calibration folder does not exist"),
    (["bench", "infer", "--backends", "torch-fp32", "--calib", "afolder"],
     "--calib goes with a --backends list that holds openvino-int8"),
    (["bench", "infer", "--backends", "openvino-int8", "--calib", "nowhere"], "nowhere: calibration folder does not"),
    (["train", "--data", "afolder", "--out", "r", "--log-every", "0"], "--checkpoint-every and --log-every must be"),
    (["train", "--data", "afolder", "--out", "r", "--limit-val-batches", "inf"],
     "--limit-val-batches must be a fraction in (0, 1] or a batch count, got inf"),
    (["experiment", "disturbance", "--length", "-5"], "--length must be > 0 m"),
    (["experiment", "sweep", "--backend", "oracle", "--vary", "beta2_deg"], "--vary 'beta2_deg': expected FIELD=V1"),
    (["experiment", "heldout", "--backend", "oracle", "--workers", "2", "--ray", "local"],
     "--workers and --ray exclude each other"),
    (["fly", "--sim-camera", "abc"], "--sim-camera 'abc'"),
    (["fly", "--out", "flown"], "flown: already holds a flight"),
    (["sim", "preview", "--frames", "0", "--out", "p.png"], "--frames must be 1-48"),
    (["sim", "bench", "--frames", "2"], "--frames must be at least 5"),
    (["fly", "--backend", "bogus"], "unknown backend 'bogus'; choose one of torch-fp32"),
    (["fly", "--connect", "udp:127.0.0.1:14599", "--backend", "oracle"], "unknown backend 'oracle'"),
    (["predict", "x.jpg", "--calib", "afolder"], "--calib goes with --backend openvino-int8"),
    (["sim", "preview", "--out", "afolder"], "afolder: is a folder; give a file name"),
    (["experiment", "disturbance", "--out", "afile"], "afile: File exists (a file where a folder goes)"),
    (["sim", "preview", "--out", "p.txt"], "p.txt: expected a .png or .jpg or .jpeg file"),
    (["data", "augment-preview", "nowhere", "--out", "afolder"], "afolder: is a folder; give a file name"),
    (["predict", "x.jpg", "--backend", "openvino-int8", "--calib", "nowhere"], "nowhere: calibration folder does not"),
    (["eval", "--data", "afolder", "--calib", "afolder"], "--calib goes with --backend openvino-int8"),
    (["fly", "--connect", "udp:127.0.0.1:14599", "--camera", "0", "--backend", "openvino-int8", "--calib", "nowhere"],
     "nowhere: calibration folder does not exist"),
])
def test_one_error_line_and_exit_1(tmp_path, args, msg):
    (tmp_path / "afolder").mkdir()
    (tmp_path / "afile").write_text("x")
    (tmp_path / "badphotos").mkdir()
    (tmp_path / "badphotos" / "a.jpg").write_text("not a jpeg")
    (tmp_path / "flown").mkdir()
    (tmp_path / "flown" / "summary.json").write_text("{}")
    r = _trailnav(*args, cwd=tmp_path)
    assert r.returncode == 1, (r.stdout, r.stderr)
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and msg in last, r.stderr
    assert "Traceback" not in r.stderr
