"""Wall-clock flight: a video file as the camera, TrailNet (torch-fp32, random weights) in a worker thread,
the pilot at 20 Hz, PX4Vehicle against sim serve's MAVLink server on loopback, and `trailnav fly --connect`."""

import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from trailnav.control.live import CameraSource, fly_live, make_backend
from trailnav.control.pilot import LANDED, PilotConfig
from trailnav.errors import BadInputError

# These tests run the MAVLink link on the wall clock against PX4's real timing rules (0.5 s failsafe,
# 1 s link-loss detection); a starved CPU can miss a deadline, so a failure is retried twice.
pytestmark = pytest.mark.flaky(reruns=2, reruns_delay=1)


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("cam") / "trail.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 180))
    assert w.isOpened()
    rng = np.random.default_rng(0)
    for i in range(15):
        img = np.full((180, 320, 3), 60, np.uint8)
        img[:, 140 + i:180 + i] = (120, 160, 170)  # a light trail band
        img += rng.integers(0, 20, img.shape, dtype=np.uint8)
        w.write(img)
    w.release()
    return path


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    from trailnav.deploy.weights import save_weights
    from trailnav.nets import build

    path = tmp_path_factory.mktemp("model") / "trailnet.safetensors"
    save_weights(path, build("trailnet", seed=0), "trailnet", provenance={"note": "random init for tests"})
    return path


def test_camera_source_plays_a_video_at_its_rate_and_loops(video):
    cam = CameraSource(str(video))
    try:
        f = cam.wait_newer(0, timeout=2.0)
        assert f is not None and f.image.shape == (180, 320, 3) and f.encoding == "bgr8"
        time.sleep(1.0)
        assert 20 <= cam.frames <= 40  # 30 fps, and 15 frames only: it looped
        assert cam.error is None
    finally:
        cam.close()


def test_camera_source_errors(tmp_path):
    with pytest.raises(BadInputError, match="no such video file"):
        CameraSource(str(tmp_path / "missing.mp4"))
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(BadInputError):
        CameraSource(str(bad))


@pytest.mark.slow
@contextlib.contextmanager
def sim_serve_rig(video):
    """(vehicle, camera): a PX4Vehicle connected over loopback to an in-process sim serve MAVLink server, and the
    test video as the camera; all closed after."""
    from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig
    from trailnav.sim.quadrotor import QuadrotorSim
    from trailnav.vehicles.px4 import PX4Vehicle

    port = free_port()
    server = MavlinkServer(QuadrotorSim(seed=0), ServerConfig(target=f"udp:127.0.0.1:{port}",
                                                              bind_host="127.0.0.1")).start()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    cam = CameraSource(str(video))
    try:
        assert vehicle.wait_connected(5.0)
        yield vehicle, cam
    finally:
        cam.close()
        vehicle.close()
        server.stop()


def test_fly_live_against_sim_serve(video, model_file, tmp_path):
    with sim_serve_rig(video) as (vehicle, cam):
        net = make_backend("torch-fp32", model_file)
        res = fly_live(vehicle, cam, net, pilot_config=PilotConfig(takeoff_altitude_m=1.0), duration_s=6.0,
                       log_path=tmp_path / "flight.jsonl")
    assert res.final_mode == LANDED
    assert res.estimates > 20 and res.inference_ms_p50 is not None
    rows = [json.loads(line) for line in (tmp_path / "flight.jsonl").read_text().splitlines()]
    modes = [r["mode"] for r in rows]
    assert "takeoff" in modes and "navigate" in modes and modes[-1] == "landed"
    # the 6 s are trail following: arming and the climb come on top (a short --duration used to end mid-climb)
    following = next(r["t"] for r in rows if r["mode"] in ("navigate", "hover"))
    landing = next(r["t"] for r in rows if r["mode"] == "land")
    assert landing - following >= 6.0 - 0.06
    nav = [r for r in rows if r["source"] == "trail"]
    assert nav and all(len(r["trail"]) == 6 for r in nav)
    assert max(r["pos"][2] for r in rows) > 0.7  # it flew
    assert [r for _, r, _ in res.requests][:2] == ["offboard", "arm"] and "land" in [r for _, r, _ in res.requests]
    assert res.loop["jitter_p50_ms"] < 10.0


@pytest.mark.slow
def test_fly_live_serves_the_flight_live_while_it_logs_it(video, model_file, tmp_path):
    """fly --connect --live: the flight log's channels on a Foxglove WebSocket server, fed from the log's writer
    thread; a viewer that joins mid-flight gets the camera, TrailNet's estimates, setpoints and states."""
    from trailnav.flight.liveview import LiveView, Viewer
    from trailnav.flight.mcaplog import read_log

    view = LiveView(port=0)
    got = {}

    def watch():  # a viewer joining once the flight is under way
        time.sleep(2.0)
        viewer = Viewer(view.url)
        time.sleep(4.0)
        viewer.close()
        got.update(viewer.counts)

    watcher = threading.Thread(target=watch, daemon=True)
    try:
        with sim_serve_rig(video) as (vehicle, cam):
            watcher.start()
            net = make_backend("torch-fp32", model_file)
            res = fly_live(vehicle, cam, net, pilot_config=PilotConfig(takeoff_altitude_m=1.0, dnn_enabled_at_start=True),
                           duration_s=5.0, mcap_path=tmp_path / "flight.mcap", live=view)
        watcher.join(10)
        summary = view.summary()
    finally:
        view.close()
    assert res.final_mode == LANDED and res.loop["overruns"] == 0
    for topic in ("/camera/image", "/trail/estimate", "/pilot/setpoint", "/vehicle/state/pose"):
        assert got.get(topic, 0) > 0, (topic, got)
    assert summary["viewers"] == 1 and set(got) <= set(read_log(tmp_path / "flight.mcap"))


@pytest.mark.slow
def test_fly_live_keeps_the_network_off_until_a_is_pressed(video, model_file, tmp_path):
    """redtail's start on a real vehicle: it climbs and hovers until the operator's A (here a line 'a' on the
    terminal), then follows the trail. (A loose staleness limit: a CPU shared with other work can take over
    0.5 s per frame, and this test is about the switch, not about staleness.)"""
    from trailnav.control.teleop import KeyboardTeleop
    from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig
    from trailnav.sim.quadrotor import QuadrotorSim
    from trailnav.vehicles.px4 import PX4Vehicle

    port = free_port()
    server = MavlinkServer(QuadrotorSim(seed=0), ServerConfig(target=f"udp:127.0.0.1:{port}",
                                                              bind_host="127.0.0.1")).start()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    cam = CameraSource(str(video))
    r, w = os.pipe()
    keys = KeyboardTeleop(os.fdopen(r, "r"))
    typer = os.fdopen(w, "w", buffering=1)
    hovered = []
    stop = threading.Event()

    def on_status(pilot, state, worker):
        if pilot.mode == "hover" and pilot.reason == "network off":
            hovered.append(pilot.counters["dnn_commands"])
            if len(hovered) == 2:  # two seconds of hovering with the network off
                typer.write("a\n")
        if pilot.counters["dnn_commands"] >= 5:  # it follows the network: land (a slow CPU infers slowly)
            stop.set()

    try:
        assert vehicle.wait_connected(5.0)
        net = make_backend("torch-fp32", model_file)
        res = fly_live(vehicle, cam, net, pilot_config=PilotConfig(takeoff_altitude_m=1.0,
                                                                   dnn_enabled_at_start=False,
                                                                   trail_timeout_s=5.0),
                       duration_s=30.0, teleop=keys, log_path=tmp_path / "flight.jsonl", on_status=on_status,
                       stop=stop)
    finally:
        typer.close()
        cam.close()
        vehicle.close()
        server.stop()
    assert res.final_mode == LANDED and hovered[:2] == [0, 0] and stop.is_set()
    rows = [json.loads(line) for line in (tmp_path / "flight.jsonl").read_text().splitlines()]
    on = next(i for i, row in enumerate(rows) if row["dnn"])
    assert all(row["source"] != "trail" for row in rows[:on])
    assert any(row["mode"] == "hover" and row["reason"] == "network off" for row in rows[:on])
    assert rows[on]["t"] > 1.5 and any(row["source"] == "trail" for row in rows[on:])
    assert res.network == [[0.0, "off"], [pytest.approx(rows[on]["t"], abs=0.06), "on"]]
    assert res.ai_score == 1.0  # network commands only, no stick


def run_fly_connect(port, video, model_file, out, *extra, on_line=None):
    """`trailnav fly --connect` as a user runs it, stdin a pipe (the terminal); ``on_line(line, stdin)`` sees
    each line it prints. Returns (returncode, stdout lines, stderr). No object detector unless ``extra`` names
    one: these flights test the link and the network switch, and the test video (a light band on grey noise)
    is no forest, so what the shipped detector makes of it would decide them (its own test is below)."""
    env = {**os.environ, "MAVLINK20": "1"}
    if "--detector" not in extra:
        extra = ("--detector", "none", *extra)
    proc = subprocess.Popen([sys.executable, "-m", "trailnav", "fly", "--connect", f"udp:127.0.0.1:{port}",
                             "--camera", str(video), "--backend", "torch-fp32", "--model", str(model_file),
                             "--altitude", "1.0", "--out", str(out), *extra], env=env, text=True, bufsize=1,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines, err = [], []
    errs = threading.Thread(target=lambda: err.append(proc.stderr.read()), daemon=True)
    errs.start()
    try:
        for line in proc.stdout:
            lines.append(line.rstrip("\n"))
            if on_line is not None:
                on_line(line, proc.stdin)
        proc.wait(120)
    finally:
        proc.kill()
        proc.wait()
    errs.join(10)
    return proc.returncode, lines, "".join(err)


def sim_serve(port, *more_ports):
    targets = [a for p in (port, *more_ports) for a in ("--mavlink", f"udp:127.0.0.1:{p}")]
    return subprocess.Popen([sys.executable, "-m", "trailnav", "sim", "serve", *targets,
                             "--bind-host", "127.0.0.1", "--duration", "90", "--quiet"],
                            env={**os.environ, "MAVLINK20": "1"}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.mark.slow
def test_fly_connect_cli_end_to_end(video, model_file, tmp_path):
    port = free_port()
    serve = sim_serve(port)
    pressed = []

    def press_a_once_hovering(line, stdin):  # the operator sees it hover with the network off, types a
        if line.startswith("hover") and line.rstrip().endswith("network off") and not pressed:
            pressed.append(line)
            stdin.write("a\n")
            stdin.flush()

    try:
        code, lines, err = run_fly_connect(port, video, model_file, tmp_path / "run", "--duration", "4",
                                           "--set", "steering.beta1_deg=12", on_line=press_a_once_hovering)
    finally:
        serve.terminate()
        serve.wait(10)
    assert code == 0, err[-2000:]
    r = subprocess.CompletedProcess([], code, "\n".join(lines), err)
    assert "network off: type a + Enter here to start it (B / b switches it off again)" in r.stdout
    assert pressed and "network on" in r.stdout
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["final_mode"] == "landed" and summary["counters"]["setpoints_sent"] > 80
    assert summary["auto_start"] is False and [s for _, s in summary["network"]] == ["off", "on"]
    assert summary["network"][1][0] > 0.0
    # the flight in MCAP for Foxglove, on the wall clock (epoch times, not seconds since boot)
    from trailnav.flight.mcaplog import read_log

    log = read_log(tmp_path / "run" / "flight.mcap")
    assert summary["mcap_messages"] == sum(len(v) for v in log.values()) and summary["mcap_dropped"] == 0
    for topic in ("/camera/image", "/trail/estimate", "/pilot/setpoint", "/pilot/setpoint/pose", "/vehicle/state",
                  "/vehicle/state/pose", "/events"):
        assert log.get(topic), f"{topic} missing: {sorted(log)}"
    assert abs(log["/pilot/setpoint"][0][1] / 1e9 - time.time()) < 300
    modes = [m[2]["detail"]["mode"] for m in log["/events"] if m[2]["kind"] == "pilot_mode"]
    assert modes[0] in ("idle", "arming") and "takeoff" in modes and "navigate" in modes and modes[-1] == "landed"
    img = log["/camera/image"][0]
    assert img[0] == "foxglove.CompressedImage" and img[2]["format"] == "jpeg"
    network = [m[2]["detail"]["on"] for m in log["/events"] if m[2]["kind"] == "network"]
    assert network == [False, True]
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["config"]["pilot"]["steering"]["beta1_deg"] == 12
    assert run["config"]["auto_start"] is False and run["config"]["pilot"]["dnn_enabled_at_start"] is False
    assert "connected to system 1: AUTO.LOITER" in r.stdout


@pytest.mark.slow
def test_fly_connect_auto_start_follows_the_trail_from_the_climb(video, model_file, tmp_path):
    """With every perception module in a process of its own (--isolation process) and the odometry on."""
    port = free_port()
    serve = sim_serve(port)
    try:
        code, lines, err = run_fly_connect(port, video, model_file, tmp_path / "run", "--duration", "3",
                                           "--auto-start", "--set", "trail_timeout_s=5", "--isolation", "process",
                                           "--odometry")
    finally:
        serve.terminate()
        serve.wait(10)
    assert code == 0, err[-2000:]
    assert any(line.startswith("network ON from the start (--auto-start)") for line in lines)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["auto_start"] is True and summary["network"] == [[0.0, "on"]]
    assert summary["modules"]["trailnet"]["restarts"] == 0 and summary["modules"]["trailnet"]["error"] is None
    assert summary["isolation"] == "process" and summary["modules"]["odometry"]["status"] in ("ok", "stale")
    assert summary["odometry"]["frames"] > 0  # the counters came back from the odometry's process
    rows = [json.loads(line) for line in (tmp_path / "run" / "flight.jsonl").read_text().splitlines()]
    following = [row for row in rows if row["mode"] in ("navigate", "hover")]
    assert all(row["dnn"] for row in rows) and any(row["source"] == "trail" for row in following)
    assert json.loads((tmp_path / "run" / "run.json").read_text())["config"]["auto_start"] is True


@pytest.mark.slow
def test_a_mavsdk_ground_station_watches_and_takes_over_a_fly_connect_flight(video, model_file, tmp_path):
    """A ground station and a companion on one simulated PX4, as on a real drone: sim serve sends to both (14550
    and 14540 in PX4 SITL); trailnav flies offboard, the MAVSDK ground station sees it, then holds and lands it;
    trailnav follows the takeover (no fight for OFFBOARD) and ends landed."""
    from mavsdk.plugins.telemetry import FlightMode
    from mavsdk_client import Drone, until

    companion, ground = free_port(), free_port()
    serve = sim_serve(companion, ground)
    gcs = Drone(f"udpin://127.0.0.1:{ground}")
    result = {}
    fly = threading.Thread(target=lambda: result.update(zip(("code", "lines", "err"), run_fly_connect(
        companion, video, model_file, tmp_path / "run", "--duration", "60", "--auto-start",
        "--set", "trail_timeout_s=5", "--live", "--live-port", str(free_port())))), daemon=True)
    try:
        assert gcs.telemetry.flight_mode() is not None and not gcs.telemetry.armed()
        fly.start()
        assert until(lambda: gcs.mode() == FlightMode.OFFBOARD and gcs.telemetry.armed()
                     and gcs.telemetry.in_air() and gcs.ned().down_m < -0.7, 40.0), gcs.ned()
        start = gcs.ned()
        assert until(lambda: math.hypot(gcs.ned().north_m - start.north_m, gcs.ned().east_m - start.east_m) > 0.5,
                     15.0)  # trailnav is flying it along
        assert gcs.param.get_param_float("COM_OF_LOSS_T") == pytest.approx(0.5)
        gcs.action.hold()  # the ground station takes over
        assert until(lambda: gcs.mode() == FlightMode.HOLD, 3.0)
        time.sleep(2.0)
        assert gcs.mode() == FlightMode.HOLD  # trailnav mirrors it: no OFFBOARD request fights the operator
        gcs.action.land()
        assert until(lambda: not gcs.telemetry.in_air() and not gcs.telemetry.armed(), 30.0)
        fly.join(60)
    finally:
        gcs.close()
        serve.terminate()
        serve.wait(10)
    assert result.get("code") == 0, result.get("err", "")[-2000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["final_mode"] == "landed"
    assert summary["live"]["published"] > 100  # --live served it too
    assert any(line.startswith("live view: connect Foxglove to ws://") for line in result["lines"])
    rows = [json.loads(line) for line in (tmp_path / "run" / "flight.jsonl").read_text().splitlines()]
    assert any(r["mode"] == "navigate" for r in rows)
    assert any("AUTO.LOITER" in r.get("reason", "") for r in rows) and any("AUTO.LAND" in r.get("reason", "")
                                                                        for r in rows)


def test_the_operator_is_told_how_the_network_starts():
    from trailnav.cli.fly import network_notice

    assert network_notice(False, True, True) == ("network off: press A on the gamepad or type a + Enter here to "
                                                 "start it (B / b switches it off again)")
    assert network_notice(False, False, False).startswith("warning: network off, and no --joystick and no "
                                                          "terminal to switch it on: the vehicle will take off and "
                                                          "hover")
    assert network_notice(True, False, False).startswith("network ON from the start (--auto-start)")


@pytest.mark.slow
def test_fly_connect_bad_link():
    r = subprocess.run([sys.executable, "-m", "trailnav", "fly", "--connect", "bluetooth:drone"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1].startswith("error: connection 'bluetooth:drone'")


def test_timing_backend_without_weights_costs_what_the_shipped_model_costs(tmp_path):
    from trailnav.control.live import make_timing_backend

    backend, label = make_timing_backend("torch-fp32", tmp_path / "missing.safetensors")
    assert label.startswith("random-init") and backend.mirror  # two passes per frame, as the shipped model runs


@pytest.mark.slow
def test_the_pilot_benchs_int8_needs_no_frames_and_leaves_nothing_a_flight_would_use(tmp_path, monkeypatch):
    from trailnav import nets
    from trailnav.control.live import make_timing_backend
    from trailnav.deploy.weights import save_weights

    monkeypatch.setenv("TRAILNAV_CACHE", str(tmp_path / "cache"))
    weights = save_weights(tmp_path / "tn.safetensors", nets.build("trailnet", seed=0), "trailnet", provenance={})
    backend, label = make_timing_backend("openvino-int8", weights)
    assert label == str(weights) and backend.temperatures
    assert [p.name for p in (tmp_path / "cache").glob("*/openvino-int8-*")][0].count("latency-only") == 1


@pytest.mark.slow
def test_a_link_lost_while_landing_ends_the_flight_soon_and_not_as_a_success(video, model_file, tmp_path,
                                                                              monkeypatch):
    """Nothing sent arrives once the link is gone: the flight is left to PX4's failsafe after LAND_LINK_LOST_S,
    not after the 60 s landing wait, and it ends in 'land' with the fault named."""
    from trailnav.control import live
    from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig
    from trailnav.sim.quadrotor import QuadrotorSim
    from trailnav.vehicles.px4 import PX4Vehicle

    monkeypatch.setattr(live, "LAND_LINK_LOST_S", 2.0)
    port = free_port()
    server = MavlinkServer(QuadrotorSim(seed=0), ServerConfig(target=f"udp:127.0.0.1:{port}",
                                                              bind_host="127.0.0.1")).start()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    cam = CameraSource(str(video))
    cut = []

    def on_status(pilot, state, worker):
        if pilot.mode == "land" and not cut:
            server.set_link(False)  # the radio dies as the landing begins
            cut.append(time.monotonic())

    try:
        assert vehicle.wait_connected(5.0)
        net = make_backend("torch-fp32", model_file)
        res = fly_live(vehicle, cam, net, pilot_config=PilotConfig(takeoff_altitude_m=1.0), duration_s=2.0,
                       on_status=on_status)
        ended = time.monotonic()
    finally:
        cam.close()
        vehicle.close()
        server.stop()
    assert cut, "the flight never began to land"
    assert res.final_mode == "land" and res.fault == "vehicle link lost"
    # link loss is noticed after 1 s, then 2 s without it: well before the 60 s landing wait (margin for a
    # loaded CPU: the server, torch and the pilot share one process)
    assert ended - cut[0] < 2.0 + 1.0 + 10.0


@pytest.mark.slow
def test_fly_connect_refuses_settings_a_drone_cannot_fly_and_leaves_no_run_folder(video, tmp_path):
    base = [sys.executable, "-m", "trailnav", "fly", "--connect", f"udp:127.0.0.1:{free_port()}",
            "--camera", str(video), "--backend", "torch-fp32"]
    for setting, message in (("takeoff_altitude_m=0", "error: takeoff_altitude_m must be between 0.3 and 30 m"),
                             ("control_mode=FOO", "error: control_mode='FOO': a PX4 drone flies")):
        r = subprocess.run(base + ["--out", str(tmp_path / "run"), "--set", setting], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith(message), r.stderr[-500:]
        assert not (tmp_path / "run").exists()
    # a camera that does not open fails after the run folder was made: the folder goes with the failure
    r = subprocess.run(base[:-4] + ["--camera", str(tmp_path / "missing.mp4"), "--out", str(tmp_path / "run2")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "no such video file" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "run2").exists()
    # a killed real flight's folder (run.json of a dead process, its per-tick log, no summary): its files are
    # moved aside, not emptied by the next flight's `open("w")`
    run3 = tmp_path / "run3"
    run3.mkdir()
    (run3 / "run.json").write_text(json.dumps({"kind": "fly", "process": {"host": "elsewhere", "pid": 1}}))
    (run3 / "flight.jsonl").write_text('{"t": 0.0, "mode": "navigate"}\n')
    r = subprocess.run(base[:-4] + ["--camera", str(tmp_path / "missing.mp4"), "--out", str(run3)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "moved to" in r.stderr and "no such video file" in r.stderr
    kept = list(run3.glob("killed-*/flight.jsonl"))
    assert len(kept) == 1 and kept[0].read_text() == '{"t": 0.0, "mode": "navigate"}\n'


def test_a_px4_driven_as_an_ardupilot_rover_is_named_at_once():
    from types import SimpleNamespace

    from pymavlink.dialects.v20 import common as mavlink

    from trailnav.cli.fly import check_autopilot
    from trailnav.errors import TrailnavError

    px4, apm = (SimpleNamespace(autopilot_type=a) for a in (mavlink.MAV_AUTOPILOT_PX4,
                                                             mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA))
    with pytest.raises(TrailnavError, match="the autopilot is a PX4, not ArduPilot"):
        check_autopilot(px4, "apmroverrc")
    with pytest.raises(TrailnavError, match="the autopilot is ArduPilot, not PX4"):
        check_autopilot(apm, "drone")
    check_autopilot(px4, "drone")
    check_autopilot(apm, "apmroverrc")


@pytest.mark.slow
@pytest.mark.parametrize("reclaim", [False, True])
def test_after_a_link_loss_px4s_failsafe_keeps_the_vehicle_unless_reclaim_is_asked(reclaim):
    """The real link against sim serve: the radio dies mid-flight, PX4's offboard-loss failsafe holds position
    (AUTO.LOITER); when the link comes back the pilot leaves it there by default, and takes OFFBOARD back only
    with reclaim_offboard_after_link_loss=True."""
    from trailnav.control.loop import PilotLoop, RateTimer
    from trailnav.control.pilot import NAVIGATE, Pilot
    from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig
    from trailnav.sim.quadrotor import QuadrotorSim
    from trailnav.messages import TrailEstimate
    from trailnav.vehicles.px4 import PX4Vehicle

    port = free_port()
    server = MavlinkServer(QuadrotorSim(world=None, seed=0), ServerConfig(target=f"udp:127.0.0.1:{port}",
                                                                         bind_host="127.0.0.1")).start()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    asked = {"reclaim_offboard_after_link_loss": True} if reclaim else {}  # False: the default
    pilot = Pilot(PilotConfig(takeoff_altitude_m=1.0, **asked))
    loop = PilotLoop(pilot, vehicle)
    timer = RateTimer(20)

    def run(seconds, until=lambda: False):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t = timer.wait()
            loop.tick(t, trail=TrailEstimate.from_raw(t, [0, 1, 0, 0, 1, 0]))
            if until():
                return True
        return False

    try:
        assert vehicle.wait_connected(5.0)
        pilot.start()
        assert run(15.0, lambda: pilot.mode == NAVIGATE), (pilot.mode, pilot.reason)
        server.set_link(False)
        assert run(3.0, lambda: not vehicle.connected)
        time.sleep(0.8)  # no setpoints arrive: PX4's failsafe takes over
        server.set_link(True)
        assert run(3.0, lambda: vehicle.connected)
        back = run(5.0, lambda: vehicle.state().mode == "OFFBOARD")
        requests = [r for _, r, _ in loop.requests]
        if reclaim:
            assert back and requests.count("offboard") >= 2
            assert run(3.0, lambda: pilot.mode == NAVIGATE and pilot.fault is None)
        else:
            assert not back and requests.count("offboard") == 1  # the take-off's only
            state = vehicle.state()
            assert state.mode == "AUTO.LOITER" and state.armed and pilot.reason == "vehicle in AUTO.LOITER"
    finally:
        vehicle.close()
        server.stop()


@pytest.mark.slow
def test_fly_live_runs_the_detector_and_its_object_stop_switches_the_network_off(video, model_file, tmp_path):
    """fly --connect's detector: in its own thread, its detections reach the pilot (a person taller than 1/4 of
    the frame latches the object stop, which switches the network off, as in redtail) and the MCAP log."""
    from stand_ins import fixed_detector

    from trailnav.deploy.backends import create_backend
    from trailnav.flight.mcaplog import read_log

    detect = create_backend("torch-fp32", fixed_detector(tmp_path / "person.safetensors", True),
                            task="detect").detector()
    with sim_serve_rig(video) as (vehicle, cam):
        res = fly_live(vehicle, cam, make_backend("torch-fp32", model_file),
                       pilot_config=PilotConfig(takeoff_altitude_m=1.0, dnn_enabled_at_start=True), duration_s=3.0,
                       mcap_path=tmp_path / "flight.mcap", detector=detect, detector_hz=5.0)
    assert res.detections and res.detector_ms_p50 is not None
    assert res.network[0][1] == "on" and res.network[-1][1] == "off"  # the object stop's latch
    dets = read_log(tmp_path / "flight.mcap")["/detections"]
    assert dets and dets[0][2]["boxes"][0]["name"] == "person"


@pytest.mark.slow
def test_fly_live_runs_the_odometry_in_its_own_thread(video, model_file, tmp_path):
    """fly --connect --odometry: the odometry worker takes frames and the vehicle's state over MAVLink, the flight
    summary carries its counters, and nothing it does (here: a looping video with no metric motion) stops the
    flight."""
    from trailnav.perception.awareness import Awareness

    aw = Awareness()
    with sim_serve_rig(video) as (vehicle, cam):
        res = fly_live(vehicle, cam, make_backend("torch-fp32", model_file),
                       pilot_config=PilotConfig(takeoff_altitude_m=1.0, dnn_enabled_at_start=True), duration_s=3.0,
                       mcap_path=tmp_path / "flight.mcap", awareness=aw)
    assert res.odometry is not None and res.odometry["frames"] > 10 and res.odometry["error"] is None
    assert res.odometry["ms_p50"] is not None and res.final_mode == "landed"
