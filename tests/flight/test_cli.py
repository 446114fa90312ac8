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


@pytest.mark.slow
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


@pytest.mark.slow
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
    # never calibrated: on the frames shipped with trailnav
    _, shipped = make_estimator(FlightConfig(backend="openvino-int8", model=str(weights)))
    assert set(shipped["int8_temperatures"]) == {"vo"}
    with pytest.raises(BadInputError, match="does not exist"):
        FlightConfig(backend="openvino-int8", calib=str(tmp_path / "nope")).validate()
    estimate, info = make_estimator(FlightConfig(backend="openvino-int8", model=str(weights), calib=str(calib)))
    assert set(info["int8_temperatures"]) == {"vo"}
    est = estimate(CameraFrame(t=0.0, image=rng.integers(0, 255, (180, 320, 3), np.uint8), encoding="rgb8"), 0.0)
    assert abs(sum(est.raw[:3]) - 1) < 1e-3
    # the next flight of these weights reuses the quantized model without the folder
    assert make_estimator(FlightConfig(backend="openvino-int8", model=str(weights)))[1]["int8_temperatures"]


@pytest.mark.slow
@pytest.mark.parametrize("sig,code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_stopped_flight_ends_between_ticks_with_its_files_whole(tmp_path, sig, code):
    """Ctrl-C or SIGTERM mid-flight: the flight ends as any flight does (summary, trace, a readable MCAP, the
    video closed), says it was interrupted, and exits 128 + the signal."""
    import signal
    import time

    from trailnav.flight.mcaplog import read_log

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "trailnav", "fly", "--backend", "oracle", "--trail", "straight",
                             "--distance", "200", "--sim-camera", "160x90", "--out", str(out)],
                            env={**os.environ, "MUJOCO_GL": "egl"}, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True,
                            # as from a terminal: a background job (CI under nohup, `cmd &`) inherits an ignored
                            # SIGINT, which the flight rightly leaves ignored
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while not (out / "onboard.mp4").exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        time.sleep(3.0)  # flying
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == code, err[-1500:]
    assert err.strip().splitlines()[-1].startswith(f"interrupted: {sig}: the flight stopped at t = "), err[-500:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == f"interrupted ({sig})" and not summary["completed"]
    assert (out / "trace.csv").is_file() and (out / "topdown.png").is_file()
    log = read_log(out / "flight.mcap")  # closed properly: a reader finds its summary section
    assert log and all(len(msgs) > 0 for msgs in log.values())


def test_a_run_folder_holds_one_flight_and_no_leftovers(tmp_path, monkeypatch, capsys):
    from trailnav.flight.command import FLIGHT_OUTPUTS, prepare_flight_folder
    from trailnav.errors import TrailnavError

    out = tmp_path / "run"
    out.mkdir()
    (out / "onboard.mp4").write_bytes(b"a killed flight's video")  # no summary: what a killed flight leaves
    (out / "notes.txt").write_text("the user's own file")
    with pytest.warns(UserWarning, match="held a killed flight's files \\(onboard.mp4\\): moved to .*killed-"):
        prepare_flight_folder(out)
    kept = [p for p in out.iterdir() if p.name.startswith("killed-")]
    assert sorted(p.name for p in out.iterdir() if p not in kept) == ["notes.txt"]  # nothing beside a new flight
    assert len(kept) == 1 and (kept[0] / "onboard.mp4").read_bytes() == b"a killed flight's video"  # nor lost
    (out / "summary.json").write_text("{}")
    with pytest.raises(TrailnavError, match="already holds a flight"):
        prepare_flight_folder(out)
    with pytest.raises(TrailnavError, match="already holds a flight"):  # `demo -o` never replaces a `fly` flight
        prepare_flight_folder(out, replace=True)
    (out / "summary.json").write_text('{"made_by": "demo"}')
    prepare_flight_folder(out, replace=True)  # a demo's folder, on every `make demo`
    assert not any((out / n).exists() for n in FLIGHT_OUTPUTS) and (out / "notes.txt").is_file()
    # a flight still running there (run.json, no summary yet, its process alive) is not taken for a killed one
    import subprocess
    from trailnav.runs import process_identity

    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / "run.json").write_text(json.dumps({"process": {**process_identity(), "pid": live.pid,
                                                              "pid_start": None}}))
        with pytest.raises(TrailnavError, match=f"a flight is running there now \\(process {live.pid}\\)"):
            prepare_flight_folder(out)
    finally:
        live.kill()
        live.wait()
    (out / "flight.mcap").write_bytes(b"a killed flight's log")
    with pytest.warns(UserWarning, match="killed flight's files \\(run.json, flight.mcap\\)"):
        prepare_flight_folder(out)  # its process gone: a killed flight's leftovers, moved aside
    assert not (out / "run.json").exists() and len(list(out.glob("killed-*/run.json"))) == 1
    # a run.json alone (a flight that failed before it flew) is not worth a folder: removed without a word
    (out / "run.json").write_text("{}")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        prepare_flight_folder(out)
    assert not (out / "run.json").exists() and len(list(out.glob("killed-*"))) == 2
    (tmp_path / "afile").write_text("x")
    with pytest.raises(TrailnavError, match="afile: is a file; --out names a folder"):
        prepare_flight_folder(tmp_path / "afile")
    # experiment long refuses a finished flight too (it used to overwrite its summary and keep its video)
    (out / "summary.json").write_text("{}")
    code, err = main_in_process(monkeypatch, capsys, "experiment", "long", "--backend", "oracle", "--distance", "5",
                                "--out", str(out))
    assert code == 1 and "already holds a flight" in err


def test_options_of_the_other_kind_of_flight_are_refused_not_ignored(tmp_path, monkeypatch, capsys):
    code, err = main_in_process(monkeypatch, capsys, "fly", "--backend", "oracle", "--duration", "-5",
                                "--joystick", "/dev/nonexistent", "--out", str(tmp_path / "a"))
    assert code == 1 and "--duration, --joystick: only for a real vehicle (--connect)" in err
    code, err = main_in_process(monkeypatch, capsys, "fly", "--connect", "udp:127.0.0.1:14599", "--trail", "straight",
                                "--distance", "30", "--out", str(tmp_path / "b"))
    assert code == 1 and "--trail, --distance: only for a simulated flight (no --connect)" in err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    code, err = main_in_process(monkeypatch, capsys, "fly", "--backend", "oracle", "--distance", "inf",
                                "--out", str(tmp_path / "c"))
    assert code == 1 and "--distance must be > 0 and at most" in err and "Traceback" not in err


def test_auto_start_is_for_a_connected_flight_only(tmp_path, monkeypatch, capsys):
    """A simulated flight always starts with the network on; --auto-start there would be a no-op: refused."""
    code, err = main_in_process(monkeypatch, capsys, "fly", "--backend", "oracle", "--auto-start",
                                "--out", str(tmp_path / "a"))
    assert code == 1 and "--auto-start: only for a real vehicle (--connect)" in err
    assert not (tmp_path / "a").exists()
