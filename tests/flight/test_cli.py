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


def main_in_process(monkeypatch, capsys, *args):
    from trailnav.cli import main

    monkeypatch.setattr(sys, "argv", ["trailnav", *args])
    with pytest.raises(SystemExit) as e:
        main()
    return e.value.code, capsys.readouterr().err


def test_fly_errors_are_one_line(tmp_path, monkeypatch, capsys):
    code, err = main_in_process(monkeypatch, capsys, "fly", "--trail", "spiral", "--backend", "oracle",
                                "--out", str(tmp_path / "x"))
    assert code == 1 and err.strip().count("\n") == 0 and "--trail" in err
    monkeypatch.setenv("TRAILNAV_MODEL", str(tmp_path / "missing.safetensors"))
    code, err = main_in_process(monkeypatch, capsys, "fly", "--out", str(tmp_path / "y"))
    assert code == 1 and "--backend oracle" in err and err.strip().count("\n") == 0
    code, err = main_in_process(monkeypatch, capsys, "fly", "--backend", "oracle", "--set", "nonsense=1",
                                "--out", str(tmp_path / "z"))
    assert code == 1 and "nonsense" in err
    # checked before the progress bar is drawn: the error is the only line, and no run folder is started
    for args, word in ((("--distance", "0"), "--distance"), (("--seed", "-1"), "--seed")):
        code, err = main_in_process(monkeypatch, capsys, "fly", "--backend", "oracle", *args,
                                    "--out", str(tmp_path / "w"))
        assert code == 1 and word in err and err.strip().count("\n") == 0, err
        assert not (tmp_path / "w").exists()
    code, err = main_in_process(monkeypatch, capsys, "experiment", "long", "--backend", "oracle", "--distance", "0",
                                "--out", str(tmp_path / "v"))
    assert code == 1 and "--distance" in err and err.strip().count("\n") == 0, err
    for cmd in (("fly",), ("experiment", "heldout", "--seeds", "1"), ("experiment", "long")):
        code, err = main_in_process(monkeypatch, capsys, *cmd, "--backend", "oracle", "--calib", str(tmp_path),
                                    "--out", str(tmp_path / "u"))
        assert code == 1 and "--calib goes with --backend openvino-int8" in err, (cmd, err)
        assert not (tmp_path / "u").exists()


def test_an_int8_flight_quantizes_on_its_calib_folder_and_records_the_temperatures(tmp_path, monkeypatch):
    import cv2
    import numpy as np

    from trailnav import nets
    from trailnav.deploy.weights import save_weights
    from trailnav.errors import BadInputError
    from trailnav.flight.simflight import FlightConfig, make_estimator
    from trailnav.messages import CameraFrame

    monkeypatch.setenv("TRAILNAV_CACHE", str(tmp_path / "cache"))
    weights = save_weights(tmp_path / "g.safetensors", nets.build("giusti", seed=0), "giusti", provenance={})
    calib = tmp_path / "frames"
    calib.mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        cv2.imwrite(str(calib / f"f{i}.png"), rng.integers(0, 255, (180, 320, 3), np.uint8))
    with pytest.raises(BadInputError, match="needs calibration frames"):  # never calibrated: says how
        make_estimator(FlightConfig(backend="openvino-int8", model=str(weights)))
    with pytest.raises(BadInputError, match="does not exist"):
        FlightConfig(backend="openvino-int8", calib=str(tmp_path / "nope")).validate()
    estimate, info = make_estimator(FlightConfig(backend="openvino-int8", model=str(weights), calib=str(calib)))
    assert set(info["int8_temperatures"]) == {"vo"}
    est = estimate(CameraFrame(t=0.0, image=rng.integers(0, 255, (180, 320, 3), np.uint8), encoding="rgb8"), 0.0)
    assert abs(sum(est.raw[:3]) - 1) < 1e-3
    # the next flight of these weights reuses the quantized model without the folder
    assert make_estimator(FlightConfig(backend="openvino-int8", model=str(weights)))[1]["int8_temperatures"]
