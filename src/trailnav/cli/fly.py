"""`trailnav fly`: fly TrailNet on a real PX4 over MAVLink (`--connect`), from a camera or a video file.

The simulated flight (no --connect) belongs to the flight area; `fly_connected` is the --connect path and
can be called from there.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Optional

import typer

from ._app import app


def fly_connected(connect: str, camera: str, backend: str = "openvino-bf16", model: Optional[Path] = None,
                  altitude: float = 1.5, duration: float = 60.0, joystick: Optional[str] = None,
                  joy_type: str = "shield", settings: Optional[list[str]] = None, baud: int = 921600,
                  out: Optional[Path] = None, land: bool = True, vehicle_type: str = "drone",
                  rover_preset: str = "nomad", calib: Optional[Path] = None, auto_start: bool = False,
                  keyboard=None, detector: str = "auto", odometry: bool = False,
                  camera_hfov: float = 60.0, live: bool = False, live_port: int = 8765,
                  isolation: str = "thread") -> dict:
    """Connect to PX4, take off to ``altitude``, follow the trail for ``duration`` s, land. Returns a summary.

    The network starts off, as in redtail: the operator switches it on with the gamepad's A button or a line
    ``a`` on ``keyboard`` (default: stdin; B / ``b`` switches it off). ``auto_start`` (or ``--set
    dnn_enabled_at_start=true``) has it on from the start: the vehicle then flies on the network's word the
    moment the climb ends. ``detector``: as in a simulated flight (``flight.detection``): the shipped detector
    when there is one, ``none``, or a file; it runs in its own thread at up to 10 Hz for the object stop.
    ``live``: serve the flight to Foxglove on ws://0.0.0.0:``live_port`` while it flies (``flight.liveview``).
    ``isolation``: "thread" (each perception module a thread of this process) or "process" (each in a process of
    its own, killed and restarted when it hangs: ``control.isolated``)."""
    from .. import config as cfgmod
    from ..control.live import CameraSource, fly_live, make_awareness_modules, make_backend
    from ..control.teleop import JoystickTeleop, KeyboardTeleop, MergedTeleop
    from ..deploy.calib_option import check_calib
    from ..errors import TrailnavError
    from ..flight.detection import detector_path
    from ..runs import write_json
    from ..vehicles.px4 import parse_connection

    parse_connection(connect, baud)  # a bad link string fails before anything heavy is loaded
    from ..control.isolated import ISOLATIONS

    if isolation not in ISOLATIONS:
        raise TrailnavError(f"--isolation must be one of {', '.join(ISOLATIONS)}, got {isolation!r}")
    detector_file = detector_path(detector)
    check_calib(backend, calib)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise TrailnavError(f"--duration must be > 0 s, got {duration}")
    pilot_cfg = _pilot_config(vehicle_type, altitude, auto_start, rover_preset, settings or [])
    from ..flight.detection import with_detector_thresholds

    # the detector's own stop thresholds unless --set object_stop_min_prob=P / object_stop_class_min_prob=...
    pilot_cfg = with_detector_thresholds(pilot_cfg, detector_file)
    auto_start = pilot_cfg.dnn_enabled_at_start
    if keyboard is None:
        keyboard = _stdin_for_keys()
    out = Path(out) if out else Path("runs") / time.strftime("fly-%Y%m%d-%H%M%S")
    fresh = not out.exists()
    _start_run_folder(out, {"connect": connect, "camera": camera, "backend": backend,
                            "model": str(model) if model else None, "calib": str(calib) if calib else None,
                            "vehicle_type": vehicle_type, "rover_preset": rover_preset if vehicle_type != "drone"
                            else None, "joystick": joystick, "joy_type": joy_type if joystick else None,
                            "land": land, "auto_start": auto_start, "pilot": cfgmod.to_dict(pilot_cfg),
                            "duration_s": duration,
                            "detector": str(detector_file) if detector_file else f"none ({detector})"})
    frames = net = teleop = vehicle = view = None
    flying = False
    try:
        if live:  # first: a taken port is one line before any link or camera opens
            from ..flight.liveview import LiveView

            view = LiveView(host="0.0.0.0", port=live_port)
            print(f"live view: connect Foxglove to ws://<this computer>:{view.port} "
                  "(layout: docs/foxglove-layout.json)", flush=True)
        frames = CameraSource(camera)
        processes = detect = awareness = None
        if isolation == "process":  # each module builds itself in its own process
            from ..control.isolated import ModuleProcesses

            processes = ModuleProcesses(backend, str(model) if model else None, str(calib) if calib else None,
                                        str(detector_file) if detector_file else None, odometry=odometry,
                                        camera_hfov=camera_hfov)
        else:
            net = make_backend(backend, model, calib=calib)
            detect, awareness = make_awareness_modules(detector_file, odometry, camera_hfov)
        keys = KeyboardTeleop(keyboard) if keyboard else None
        teleop = MergedTeleop([JoystickTeleop(joystick, joy_type) if joystick else None, keys])
        vehicle = _make_vehicle(connect, baud, vehicle_type, rover_preset)
        _wait_for_autopilot(vehicle, connect, vehicle_type)
        stop = threading.Event()
        notice = network_notice(auto_start, joystick is not None, keys is not None)
        print(notice, file=sys.stderr if notice.startswith("warning:") else sys.stdout, flush=True)
        status = _status_printer(auto_start, keys, joystick)
        flying = True  # from here on the run folder holds the flight's log
        try:
            result = fly_live(vehicle, frames, net, pilot_config=pilot_cfg, duration_s=duration, teleop=teleop,
                              land_at_end=land, log_path=out / "flight.jsonl", on_status=status, stop=stop,
                              mcap_path=out / "flight.mcap", detector=detect, awareness=awareness, live=view,
                              processes=processes)
        except KeyboardInterrupt:
            raise TrailnavError("aborted: the vehicle was left to PX4's offboard-loss failsafe") from None
        if result.final_mode == "idle" and result.fault:
            raise TrailnavError(f"{result.fault} (PX4 said: "
                                f"{'; '.join(t for _, _, t in list(vehicle.statustext)[-3:]) or 'nothing'})")
        summary = _flight_summary(result, vehicle, auto_start)
        summary["detector"] = str(detector_file) if detector_file else f"none ({detector})"
        summary["isolation"] = isolation
        if view is not None:
            summary["live"] = view.summary()
        write_json(out / "summary.json", summary)
        # a drone that was to land and did not (the link lost, or not down within the landing wait) is no success
        if land and vehicle_type == "drone" and result.final_mode != "landed":
            why = result.fault or "not landed within the landing wait"
            raise TrailnavError(f"the flight ended in {result.final_mode!r}, not landed: {why} "
                                f"(summary: {out / 'summary.json'})")
        return summary
    except BaseException:
        if fresh and not flying:  # nothing flew: no half-made run folder (only its run.json) is left behind
            import shutil
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        for part in (vehicle, frames, teleop, view):
            if part is not None:
                part.close()


def _pilot_config(vehicle_type: str, altitude: float, auto_start: bool, rover_preset: str, settings: list[str]):
    """The pilot's settings for ``vehicle_type`` with the ``--set`` overrides, checked before anything connects."""
    from .. import config as cfgmod
    from ..control.pilot import PilotConfig, check_flight_altitude
    from ..errors import TrailnavError

    if vehicle_type == "drone":
        check_flight_altitude(altitude, "above the take-off point")
        base = PilotConfig(takeoff_altitude_m=altitude, dnn_enabled_at_start=auto_start)
    elif vehicle_type == "apmroverrc":  # redtail's rover launches: MANUAL, no climb, beta1 = beta2 = 15
        from ..control.rover import PRESETS
        from ..control.steering import SteeringConfig
        if rover_preset not in PRESETS:
            raise TrailnavError(f"--rover-preset must be one of {sorted(PRESETS)}")
        base = PilotConfig(control_mode="MANUAL", takeoff_altitude_m=0.0, dnn_enabled_at_start=auto_start,
                           steering=SteeringConfig(beta1_deg=15.0, beta2_deg=15.0))
    else:
        raise TrailnavError("--vehicle-type must be drone or apmroverrc")
    pilot_cfg = cfgmod.override(base, settings)
    check_vehicle_settings(pilot_cfg, vehicle_type)
    return pilot_cfg


def _start_run_folder(out: Path, settings: dict) -> None:
    """Make ``out`` this flight's run folder and write its run.json."""
    from ..flight.folder import prepare_flight_folder
    from ..runs import start_run

    prepare_flight_folder(out)  # a finished flight refused, one running refused, a killed one's files moved aside
    start_run(out, "fly", settings)


def _make_vehicle(connect: str, baud: int, vehicle_type: str, rover_preset: str):
    """The MAVLink link to the vehicle: ArduPilot Rover by RC override, or PX4."""
    from ..vehicles.px4 import PX4Vehicle

    if vehicle_type == "apmroverrc":
        from ..control.rover import PRESETS
        from ..vehicles.apm_rover import APMRoverRC
        return APMRoverRC(connect, rc=PRESETS[rover_preset], baud=baud)
    return PX4Vehicle(connect, baud=baud)


def _wait_for_autopilot(vehicle, connect: str, vehicle_type: str) -> None:
    """Wait up to 10 s for telemetry, check the autopilot is the kind ``vehicle_type`` drives, say what is there."""
    from ..errors import TrailnavError

    print(f"waiting for PX4 on {connect} ...", flush=True)
    if not vehicle.wait_connected(10.0):
        raise TrailnavError(f"no PX4 telemetry on {connect} within 10 s (check the link and the port)")
    check_autopilot(vehicle, vehicle_type)
    st = vehicle.state()
    print(f"connected to system {vehicle.target_system}: {st.mode}, {'armed' if st.armed else 'disarmed'}",
          flush=True)


def _status_printer(auto_start: bool, keys, joystick: Optional[str]):
    """``fly_live``'s ``on_status``: one line per status tick, and a line when the network is switched on or off
    or the keyboard stops working."""
    shown = {"network": auto_start, "keys_ended": False}

    def status(pilot, s, worker):
        if pilot.dnn_enabled != shown["network"]:
            shown["network"] = pilot.dnn_enabled
            print(f"network {'on' if pilot.dnn_enabled else 'off'}", flush=True)
        if keys is not None and keys.error and not shown["keys_ended"]:
            shown["keys_ended"] = True
            if not joystick and not pilot.dnn_enabled:
                print(f"warning: {keys.error}: the network can no longer be switched on; the vehicle "
                      "hovers until the flight ends", file=sys.stderr, flush=True)
        est = worker.latest
        turn = f"{pilot.turn_angle * 57.2958:+5.1f} deg" if est is not None else "  -  "
        pos = "-" if s is None else f"({s.position[0]:.1f}, {s.position[1]:.1f}, {s.position[2]:.1f})"
        print(f"{pilot.mode:<9} {'' if s is None else s.mode:<12} turn {turn} pos {pos} "
              f"{pilot.fault or pilot.reason}", flush=True)

    return status


def _flight_summary(result, vehicle, auto_start: bool) -> dict:
    """summary.json of a flight: ``fly_live``'s result and the link's counters."""
    return {"seconds": round(result.seconds, 1), "final_mode": result.final_mode, "fault": result.fault,
            "loop": result.loop,
            "inference_ms_p50": result.inference_ms_p50, "estimates": result.estimates,
            "auto_start": auto_start, "network": result.network, "ai_score": result.ai_score,
            "requests": result.requests, "link_events": result.events, "counters": vehicle.counters,
            "log": result.log_path, "mcap": result.mcap_path, "mcap_messages": result.mcap_messages,
            "mcap_dropped": result.mcap_dropped, "detections": result.detections,
            "detector_ms_p50": result.detector_ms_p50, "odometry": result.odometry or "off",
            "modules": result.modules}


def _stdin_for_keys():
    """stdin if a KeyboardTeleop can read lines from it, else False."""
    from ..control.teleop import terminal_input_usable

    try:
        return sys.stdin if sys.stdin is not None and terminal_input_usable(sys.stdin.fileno()) else False
    except (OSError, ValueError, AttributeError):  # replaced by an object without a file descriptor
        return False


def network_notice(auto_start: bool, joystick: bool, keyboard: bool) -> str:
    """What the operator must know at the start: who switches the network on, and how."""
    if auto_start:
        return ("network ON from the start (--auto-start): the vehicle follows the network the moment the climb "
                "ends" + ("; B on the gamepad" if joystick else "") + ("; b + Enter here" if keyboard else "")
                + (" switches it off" if joystick or keyboard else ""))
    ways = [w for w, ok in (("press A on the gamepad", joystick), ("type a + Enter here", keyboard)) if ok]
    if not ways:
        return ("warning: network off, and no --joystick and no terminal to switch it on: the vehicle will take "
                "off and hover until the flight ends (use --joystick, or --auto-start)")
    return f"network off: {' or '.join(ways)} to start it (B / b switches it off again)"


def check_vehicle_settings(cfg, vehicle_type: str) -> None:
    """What --set may change but a vehicle cannot fly: checked before anything connects (one line each)."""
    from ..control.pilot import check_flight_altitude
    from ..errors import TrailnavError

    if vehicle_type == "drone":
        check_flight_altitude(cfg.takeoff_altitude_m, "above the take-off point", "takeoff_altitude_m")
        if cfg.control_mode != "OFFBOARD":
            raise TrailnavError(f"control_mode={cfg.control_mode!r}: a PX4 drone flies the pilot's setpoints in "
                                "OFFBOARD only (MANUAL is --vehicle-type apmroverrc's)")
    elif cfg.control_mode != "MANUAL":
        raise TrailnavError(f"control_mode={cfg.control_mode!r}: the APM rover is driven by RC override in MANUAL "
                            "only (redtail's rover)")


def check_autopilot(vehicle, vehicle_type: str) -> None:
    """A PX4 driven as an ArduPilot rover (or the other way round) fails late and in the wrong words: say it."""
    from pymavlink.dialects.v20 import common as mavlink

    from ..errors import TrailnavError

    found = getattr(vehicle, "autopilot_type", None)
    if vehicle_type == "apmroverrc" and found == mavlink.MAV_AUTOPILOT_PX4:
        raise TrailnavError("the autopilot is a PX4, not ArduPilot: --vehicle-type apmroverrc drives ArduPilot "
                            "Rover by RC override; use --vehicle-type drone for PX4")
    if vehicle_type == "drone" and found == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        raise TrailnavError("the autopilot is ArduPilot, not PX4: --vehicle-type drone flies PX4's OFFBOARD "
                            "mode; ArduPilot Rover is --vehicle-type apmroverrc")


@app.command("fly")
def fly(
    connect: Optional[str] = typer.Option(None, help="PX4 link: udp:HOST:PORT (listen; PX4 SITL sends to 14540), "
                                                     "udpout:HOST:PORT, tcp:HOST:PORT or a serial device "
                                                     "/dev/ttyTHS1[:BAUD]."),
    camera: str = typer.Option("0", help="Camera: an OpenCV device index / /dev/videoN, or a video file."),
    backend: str = typer.Option("openvino-bf16", help="Inference backend for TrailNet."),
    model: Optional[Path] = typer.Option(None, help="TrailNet weights (default: the shipped model)."),
    calib: Optional[Path] = typer.Option(None, help="openvino-int8: a folder of frames to quantize on (the first "
                                                    "time for these weights; later flights reuse the model)."),
    altitude: float = typer.Option(1.5, help="Take-off climb in metres above the start point."),
    duration: float = typer.Option(60.0, help="Seconds of trail following before landing."),
    joystick: Optional[str] = typer.Option(None, help="Gamepad for teleoperation, e.g. /dev/input/js0."),
    joy_type: str = typer.Option("shield", help="shield, xbox_wireless, xbox_wired or shield_2017."),
    auto_start: bool = typer.Option(False, "--auto-start", help="With --connect: switch the network on at the "
                                    "start instead of waiting for the A button (or a + Enter). WARNING: the "
                                    "vehicle then flies on the network's word the moment it is airborne."),
    baud: int = typer.Option(921600, help="Serial baud rate (redtail's TX1 link: 921600)."),
    set_: list[str] = typer.Option([], "--set", help="KEY=VALUE: a pilot setting with --connect "
                                                    "(steering.beta1_deg=15), a flight setting in simulation "
                                                    "(beta1_deg=15)."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default runs/fly-<trail>-<time> in simulation, "
                                                  "runs/fly-<time> with --connect)."),
    no_land: bool = typer.Option(False, help="Do not land at the end (leave the vehicle to PX4's failsafe)."),
    vehicle_type: str = typer.Option("drone", help="drone (PX4 OFFBOARD setpoints) or apmroverrc (ArduPilot "
                                                   "Rover by RC override, redtail's rover)."),
    rover_preset: str = typer.Option("nomad", help="Rover RC scales: nomad or aion (redtail's launch files)."),
    # simulated flight (no --connect): the flight area's options
    seed: Optional[int] = typer.Option(None, help="Simulation: world seed (default: test world #1, 20000000001, "
                                                  "held out from training; trailnav.splits)."),
    trail: str = typer.Option("zigzag", help="Simulation: straight, zigzag (the paper's 250 m with turns) or "
                                             "long (1 km over hills)."),
    distance: Optional[float] = typer.Option(None, help="Simulation: metres to fly (default: straight 100, "
                                                        "zigzag 250, long 1000)."),
    video: bool = typer.Option(True, "--video/--no-video", help="Simulation: write the onboard video."),
    sim_camera: str = typer.Option("320x180", "--sim-camera", help="Simulation: rendered camera size WxH."),
    json_out: bool = typer.Option(False, "--json", help="Simulation: print the summary as one JSON line."),
    detector: str = typer.Option("auto", help="The object detector the pilot stops for people and animals with: "
                                              "auto (the shipped models/detector.safetensors; none in a "
                                              "ground-truth flight that renders no camera), none, or a "
                                              "detector's .safetensors."),
    odometry: bool = typer.Option(False, "--odometry/--no-odometry",
                                  help="Run the visual odometry: its scaled depth feeds the pilot's obstacle stop "
                                       "(off by default: docs/odometry.md)."),
    camera_hfov: float = typer.Option(60.0, "--camera-hfov", help="With --connect --odometry: the camera's "
                                                                  "horizontal field of view in degrees."),
    live: bool = typer.Option(False, "--live", help="Serve the flight live to Foxglove (WebSocket, the flight "
                                                    "log's channels; layout docs/foxglove-layout.json)."),
    live_port: int = typer.Option(8765, "--live-port", help="With --live: the WebSocket port (Foxglove's 8765)."),
    isolation: str = typer.Option("thread", help="With --connect: thread (TrailNet, the detector and the "
                                                 "odometry each a thread of this process) or process (each in a "
                                                 "process of its own, killed and restarted when it hangs)."),
):
    """Fly TrailNet. Without --connect: the simulated quadrotor along a freshly generated held-out forest trail
    (writes summary.json, topdown.png, onboard.mp4 and flight.mcap to the run folder). With --connect: a PX4
    vehicle (stream setpoints, enter OFFBOARD, arm, take off, follow the trail at 20 Hz: teleop > object stop >
    obstacle stop > TrailNet, land; writes run.json, flight.jsonl, flight.mcap and summary.json). With --connect
    the network starts off: the gamepad's A button (or a + Enter in the terminal) switches it on, B (b + Enter)
    off; --auto-start has it on from the start. --set takes pilot settings with --connect (e.g.
    steering.beta1_deg=15), flight settings in simulation (e.g. beta1_deg=15, safety.corridor_margin_m=0.2)."""
    from ..deploy.backends import BACKENDS
    from ..errors import TrailnavError

    if out is not None and (out / "summary.json").is_file():  # a flight's record is not overwritten silently
        raise TrailnavError(f"{out}: already holds a flight (summary.json); choose another --out or remove it")
    # an option of the other kind of flight would be ignored without a word: say so instead
    real_only = {"--camera": camera != "0", "--duration": duration != 60.0, "--joystick": joystick is not None,
                 "--joy-type": joy_type != "shield", "--baud": baud != 921600, "--no-land": no_land,
                 "--vehicle-type": vehicle_type != "drone", "--rover-preset": rover_preset != "nomad",
                 "--auto-start": auto_start, "--camera-hfov": camera_hfov != 60.0,
                 "--isolation": isolation != "thread"}
    sim_only = {"--seed": seed is not None, "--trail": trail != "zigzag", "--distance": distance is not None,
                "--no-video": not video, "--sim-camera": sim_camera != "320x180", "--json": json_out}
    given = [k for k, v in (real_only if connect is None else sim_only).items() if v]
    if given:
        kind = "a real vehicle (--connect)" if connect is None else "a simulated flight (no --connect)"
        raise TrailnavError(f"{', '.join(given)}: only for {kind}; see trailnav fly --help")
    valid = BACKENDS
    if connect is None:  # ground truth is only known in simulation (and the simulator only imported there)
        from ..flight.simflight import ORACLE_BACKENDS

        valid = BACKENDS + ORACLE_BACKENDS
    if backend not in valid:  # before any progress bar, world or link
        raise TrailnavError(f"unknown backend {backend!r}; choose one of {', '.join(valid)}")
    if connect is None:
        from ..flight.command import fly_simulated

        fly_simulated(**({} if seed is None else {"seed": seed}), trail=trail, distance=distance, out=out,
                      model=model, backend=backend, video=video, camera=sim_camera, json_out=json_out, settings=set_, altitude=altitude,
                      calib=calib, detector=detector, odometry=odometry, live=live, live_port=live_port)
        return
    summary = fly_connected(connect, camera, backend, model, altitude, duration, joystick, joy_type, set_, baud,
                            out, land=not no_land, vehicle_type=vehicle_type, rover_preset=rover_preset,
                            calib=calib, auto_start=auto_start, detector=detector, odometry=odometry,
                            camera_hfov=camera_hfov, live=live, live_port=live_port, isolation=isolation)
    print(json.dumps(summary, indent=2, default=str))


@app.command("joystick")
def joystick_check(
    device: str = typer.Option("/dev/input/js0", help="Joystick device (Linux joystick API)."),
    joy_type: str = typer.Option("shield", help="shield, xbox_wireless, xbox_wired or shield_2017."),
    seconds: float = typer.Option(0.0, help="Stop after this many seconds (0 = until Ctrl-C)."),
):
    """Print what the pilot would get from a gamepad (redtail's mapping, dead zone 0.3), to check it before
    a flight."""
    from ..control.teleop import JoystickTeleop
    from ..errors import TrailnavError

    js = JoystickTeleop(device, joy_type)
    start = time.monotonic()
    error = None
    try:
        while not seconds or time.monotonic() - start < seconds:
            t = time.monotonic() - start
            cmd = js.poll(t)
            if cmd is not None:
                flags = [n for n in ("enable_dnn", "disable_dnn", "debug_left", "debug_right") if getattr(cmd, n)]
                print(f"t={t:6.2f} linear {cmd.linear:+.2f} angular {cmd.angular:+.2f} altitude {cmd.altitude:+.2f} "
                      f"yaw {cmd.yaw:+.2f} {' '.join(flags)}", flush=True)
            if js.error:  # unplugged, or not a joystick: the check failed (a script must see it)
                error = f"{device}: {js.error}"
                break
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        js.close()
    if error:
        raise TrailnavError(error)
