"""`trailnav bench stack`: the whole live stack of ``fly --connect`` at once, measured per module and end to end.

What runs is ``fly --connect``'s stack: a camera (a video file or device, or a synthetic 30 Hz camera), TrailNet,
the object detector and the visual odometry + obstacles each in a thread of its own on the newest frame, the
20 Hz pilot loop on an absolute schedule, and the vehicle (PX4Vehicle against a ``sim serve`` subprocess over
loopback UDP, or none). For a fixed time it reports, per module, the rate achieved, its latency p50 / p99, the
camera frames it never took (busy, or its rate limit) and the CPU its own thread used; end to end, the time from a
frame's capture to the setpoint sent with the estimate made from it (p50 / p99), the pilot loop's jitter, and the
process's whole CPU use as a share of the machine's cores (a runtime's own worker threads, OpenVINO's or torch's,
count there, not in a module's thread).

Faults (``faults``: "MODULE:KIND@S"): S seconds in, the module's loop dies once (``crash``: restarted after its
back-off, ``live.FrameWorker``), dies at every restart (``crash-loop``: declared crashed when its restarts are
used up) or blocks for good (``hang``: declared stale). Reported per fault: the module's status at the end (ok
after a restart, restarting, crashed, stale), its restarts, whether every other module kept
producing, the pilot's mode a second later, and for TrailNet how long after its estimate went stale (older than
the pilot's ``trail_timeout_s``) the pilot was hovering for that reason.
"""

from __future__ import annotations

import os
import platform
import resource
import time

import numpy as np

from ..errors import BadInputError
from .bench import close_vehicle, open_vehicle
from .live import (STARTUP_WAIT_S, CameraSource, DetectorWorker, OdometryWorker, SyntheticFrames, TrailWorker,
                   make_awareness_modules, make_timing_backend)
from .loop import PilotLoop, RateTimer
from .pilot import Pilot, PilotConfig


def _percentiles(values, digits: int = 2) -> dict:
    if not values:
        return {"p50": None, "p99": None}
    return {"p50": round(float(np.percentile(values, 50)), digits), "p99": round(float(np.percentile(values, 99)),
                                                                                  digits)}


def _module(worker, seconds: float, base: tuple) -> dict:
    """One module's figures over the measured time (``base``: its counters when the clock started)."""
    n0, skipped0, cpu0 = base
    lat = worker.latencies_ms[n0:]
    out = {"rate_hz": round(len(lat) / seconds, 2), "latency_ms": _percentiles(lat), "frames_not_taken":
           worker.skipped - skipped0, "cpu_share": round((worker.cpu_s - cpu0) / seconds, 3),
           "error": worker.error, "restarts": worker.restarts, "status_at_end": worker.status()}
    if hasattr(worker, "pid"):  # a process of its own
        out["startup_s"] = worker.startup_times_s
    return out


def trail_frame_t(workers: dict) -> float | None:
    est = workers["trailnet"].latest
    return None if est is None else est.frame_t


def _fault_report(f: dict, workers: dict, pilot) -> dict:
    """What became of one injected fault: the module's status, the others' progress, the pilot's answer."""
    module = workers[f["module"]]
    others = {n: len(w.latencies_ms) - f["results_of_others"][n] for n, w in workers.items() if n != f["module"]}
    out = {"module": f["module"], "kind": f["kind"], "at_s": f["at_s"], "status_at_end": module.status(),
           "error": module.error, "restarts": module.restarts,
           "own_results_after": len(module.latencies_ms) - f["results_of_module"], "others_kept_producing": all(v > 0 for v in others.values()),
           "results_of_others_after": others, "pilot_mode_1s_after": f["mode_1s_after"]}
    if f["module"] == "trailnet":
        last = f["last_estimate_before_hover"]  # (one may have finished after the fault was set)
        stale_at = None if last is None else last + pilot.config.trail_timeout_s
        out["hover_after_stale_s"] = None if stale_at is None or f["hover_at"] is None else \
            round(f["hover_at"] - stale_at, 3)
    return out


def parse_fault(spec: str) -> tuple[str, str, float]:
    """"MODULE:KIND@SECONDS" -> (module, kind, seconds); a one-line error otherwise."""
    from .live import FrameWorker

    try:
        module, rest = spec.split(":", 1)
        kind, at = rest.split("@", 1)
        at_s = float(at)
    except ValueError:
        raise BadInputError(f"--fault {spec!r}: expected MODULE:KIND@SECONDS (KIND crash, crash-loop or hang), "
                            "e.g. trailnet:crash@10") from None
    if module not in ("trailnet", "detector", "odometry") or kind not in FrameWorker.FAULTS or not at_s >= 0:
        raise BadInputError(f"--fault {spec!r}: MODULE is trailnet, detector or odometry, KIND crash, crash-loop or "
                            "hang, SECONDS >= 0")
    return module, kind, at_s


def bench_stack(seconds: float = 60.0, camera: str | None = None, backend: str = "openvino-bf16",
                detector: str = "auto", detector_hz: float = 10.0, odometry: bool = True, vehicle: str = "serve",
                camera_hfov: float = 60.0, seed: int = 0, faults: tuple[str, ...] = (),
                isolation: str = "thread") -> dict:
    """Run the stack for ``seconds`` and return the measurements (``module docstring``). ``camera``: a video file
    or device (None: a synthetic 640x360 frame at 30 Hz, the odometry then sees no motion); ``detector``: auto
    (the shipped one), none or a file; ``vehicle``: serve or null; ``isolation``: each perception module in a
    thread of this process, or in a process of its own (``control.isolated``: killed and restarted when hung)."""
    from ..flight.detection import detector_path

    if not (np.isfinite(seconds) and seconds >= 2.0):
        raise BadInputError(f"--seconds must be at least 2, got {seconds}")
    planned = sorted((parse_fault(f) for f in faults), key=lambda f: f[2])
    if len({m for m, _, _ in planned}) < len(planned):
        raise BadInputError("--fault: one fault per module")
    from .isolated import ISOLATIONS

    if isolation not in ISOLATIONS:
        raise BadInputError(f"--isolation must be one of {', '.join(ISOLATIONS)}, got {isolation!r}")
    det_file = detector_path(detector)
    if camera is None:
        frames = SyntheticFrames(np.random.default_rng(seed).integers(0, 256, (360, 640, 3), dtype=np.uint8))
        source = "synthetic 640x360 at 30 Hz"
    else:
        frames = CameraSource(camera)
        source = camera
    veh, proc = open_vehicle(vehicle, seconds)
    workers = {}
    try:
        if isolation == "thread":
            net, label = make_timing_backend(backend)
            net.predict(np.zeros((180, 320, 3), np.uint8))  # warm-up (first-call compilation) outside the run
            detect, awareness = make_awareness_modules(det_file, odometry, camera_hfov)
            workers["trailnet"] = TrailWorker(net, frames)
            if detect is not None:
                workers["detector"] = DetectorWorker(detect, frames, max_hz=detector_hz)
            if awareness is not None:
                workers["odometry"] = OdometryWorker(awareness, veh, frames)
        else:
            from .isolated import detector_process, odometry_process, trailnet_process

            label = "shipped model (or a random-init one: make_timing_backend)"
            workers["trailnet"] = trailnet_process(backend, None, frames, timing=True)
            if det_file is not None:
                workers["detector"] = detector_process(det_file, frames, max_hz=detector_hz)
            if odometry:
                workers["odometry"] = odometry_process(veh, frames, camera_hfov)
            for name, w in workers.items():  # the clock starts once every module has built itself
                if not w.wait_ready(STARTUP_WAIT_S):
                    raise BadInputError(f"bench stack: the {name} process gave no result in {STARTUP_WAIT_S:g} s "
                                        f"({w.error})")
        usage0, wall0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        base = {n: (len(w.latencies_ms), w.skipped, w.cpu_s) for n, w in workers.items()}
        from ..flight.detection import with_detector_thresholds

        # the detector's stop thresholds, as fly --connect's pilot has them (redtail's 0.2 would stop on noise)
        pilot = Pilot(with_detector_thresholds(PilotConfig(takeoff_altitude_m=1.0, trail_timeout_s=0.5,
                                                           dnn_enabled_at_start=True), det_file))
        pilot.start()
        loop = PilotLoop(pilot, veh)
        timer = RateTimer(pilot.config.rate_hz)
        for module, _, _ in planned:
            if module not in workers:
                raise BadInputError(f"--fault {module}: that module is not running (--detector / --odometry)")
        capture_to_setpoint, tick_ms, used = [], [], None
        fault_log = []
        start = time.monotonic()
        end = start + seconds
        while time.monotonic() < end:
            t = timer.wait()
            while planned and t - start >= planned[0][2]:
                module, kind, at_s = planned.pop(0)
                workers[module].inject_fault(kind)
                fault_log.append({"module": module, "kind": kind, "at_s": at_s, "injected_at": t,
                                  "results_of_others": {n: len(w.latencies_ms) for n, w in workers.items()},
                                  "results_of_module": len(workers[module].latencies_ms),
                                  "hover_at": None, "last_estimate_before_hover": None,
                                  "mode_1s_after": None})
            for f in fault_log:  # the pilot hovering because the estimate is stale (its own reason, not another)
                if f["hover_at"] is None and pilot.mode == "hover" and "no trail estimate" in (pilot.reason or ""):
                    f["hover_at"], f["last_estimate_before_hover"] = t, trail_frame_t(workers)
                if f["mode_1s_after"] is None and t - f["injected_at"] >= 1.0:
                    f["mode_1s_after"] = pilot.mode
            c0 = time.perf_counter()
            trail = workers["trailnet"].latest
            det = workers["detector"].latest if "detector" in workers else None
            obs = workers["odometry"].latest if "odometry" in workers else None
            loop.tick(t, trail=trail, detections=det, obstacles=obs)
            sent = time.monotonic()
            tick_ms.append((time.perf_counter() - c0) * 1000.0)
            if trail is not None and trail.frame_t != used:  # the first setpoint made with this frame's estimate
                used = trail.frame_t
                capture_to_setpoint.append((sent - trail.frame_t) * 1000.0)
        faults_out = [_fault_report(f, workers, pilot) for f in fault_log]
        wall = time.monotonic() - wall0
        usage1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu = (usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)
        if isolation == "process":  # the modules' own processes count too
            cpu += sum(w.cpu_s - base[n][2] for n, w in workers.items())
        stats = timer.stats()
        return {
            "bench": "stack", "seconds": seconds, "camera": source, "vehicle": vehicle,
            "trailnet": {"backend": backend, "model": label}, "detector": str(det_file) if det_file else None,
            "odometry": odometry,
            "isolation": isolation,
            "modules": {name: _module(w, seconds, base[name]) for name, w in workers.items()},
            "pilot": {"rate_hz": round(stats.get("ticks", 0) / seconds, 2),
                      "jitter_ms": {"p50": round(stats.get("jitter_p50_ms", 0.0), 3),
                                    "p99": round(stats.get("jitter_p99_ms", 0.0), 3)},
                      "overruns": stats.get("overruns"), "tick_work_ms": _percentiles(tick_ms, 3),
                      "mode_at_end": pilot.mode, "reason_at_end": pilot.reason, "fault_at_end": pilot.fault},
            "capture_to_setpoint_ms": _percentiles(capture_to_setpoint, 1),
            **({"faults": faults_out} if faults_out else {}),
            "cpu": {"process_share_of_machine": round(cpu / wall / (os.cpu_count() or 1), 3),
                    "counts": "this process" if isolation == "thread" else "this process and the modules'",
                    "cores": os.cpu_count()},
            "machine": {"processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                        "python": platform.python_version()},
            "load_avg": [round(v, 2) for v in os.getloadavg()],
        }
    finally:
        for w in workers.values():
            w.close()
        if hasattr(frames, "close"):
            frames.close()
        close_vehicle(veh, proc)
