"""The pilot-loop benchmark: 20 Hz period jitter with TrailNet inference in the same process.

The loop is what ``trailnav fly --connect`` runs: PX4Vehicle over loopback UDP to a ``trailnav sim serve``
subprocess (so the simulator's physics do not share our interpreter), a 30 Hz synthetic camera, TrailNet in
a worker thread, and the pilot on an absolute 20 Hz schedule.
"""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import TrailnavError
from ..messages import TrailEstimate, VehicleState
from .live import FlightLog, SyntheticFrames, TrailWorker, make_timing_backend
from .loop import PilotLoop, RateTimer
from .pilot import Pilot, PilotConfig


class NullVehicle:
    """Always airborne in OFFBOARD; ignores setpoints (measures the pilot and the scheduler alone)."""

    def state(self):
        return VehicleState(t=time.monotonic(), position=np.array([0.0, 0.0, 1.5]), velocity=np.zeros(3),
                            attitude=np.array([1.0, 0.0, 0.0, 0.0]), armed=True, mode="OFFBOARD", landed=False)

    def send(self, sp):
        pass

    def set_offboard(self):
        return True

    def arm(self):
        return True

    def land(self):
        return True

    def close(self):
        pass


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_pilot(backend: str | None = "openvino-bf16", seconds: float = 20.0, vehicle: str = "serve",
                seed: int = 0, mcap: bool = False, live: bool = False) -> dict:
    """``mcap``: also write the flight log as ``fly --connect`` does (frames, estimates, setpoints, states) to a
    temporary file, to measure what it costs the loop; ``live``: and serve it live (``fly --live``) to a viewer
    that subscribes to every channel (``flight.liveview.Viewer``, in this process)."""
    import tempfile

    worker = None
    log = view = viewer = None
    mcap = mcap or live
    tmpdir = tempfile.TemporaryDirectory(prefix="trailnav-bench-") if mcap else None
    load_before = os.getloadavg()  # the tail of every number here is other processes' doing: record how busy
    veh, proc = open_vehicle(vehicle, seconds)
    try:
        label = None
        if live:
            from ..flight.liveview import LiveView, Viewer

            view = LiveView(port=0)
            viewer = Viewer(view.url)
        if mcap:
            log = FlightLog(Path(tmpdir.name) / "flight.mcap", live=view)
        if backend is not None:
            worker, label = _start_inference(backend, seed, log)
        pilot = Pilot(PilotConfig(takeoff_altitude_m=1.0, trail_timeout_s=0.5))
        pilot.start()
        stats, step_ms, modes = _run_loop(pilot, veh, worker, log, seconds)
        lat = worker.latencies_ms if worker is not None else []
        if log is not None:
            log.close()  # its counts and size complete (closing twice is harmless)
        live_stats = None
        if view is not None:
            viewer.close()
            live_stats = {**view.summary(), "viewer_messages": sum(viewer.counts.values()),
                          "viewer_bytes": viewer.bytes, "viewer_error": viewer.error}
        return {
            "bench": "pilot", "seconds": seconds, "vehicle": vehicle, "backend": backend, "model": label,
            **_loop_timings(stats, step_ms, lat, seconds),
            "modes": modes, "pilot_fault_at_end": pilot.fault,
            "mcap": None if log is None else {"messages": log.log.messages, "dropped": log.log.dropped,
                                              "bytes": (Path(tmpdir.name) / "flight.mcap").stat().st_size,
                                              "error": log.log.error},
            "live": live_stats,
            "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                        "python": platform.python_version()},
            "load_avg_before": [round(v, 2) for v in load_before],
            "load_avg_after": [round(v, 2) for v in os.getloadavg()],
        }
    finally:
        if worker is not None:
            worker.close()
        if log is not None:
            log.close()
        if viewer is not None:
            viewer.close()
        if view is not None:
            view.close()
        if tmpdir is not None:
            tmpdir.cleanup()
        close_vehicle(veh, proc)


def close_vehicle(veh, proc) -> None:
    """Close ``open_vehicle``'s vehicle and stop its simulator (killed if it will not stop)."""
    veh.close()
    if proc is not None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


def open_vehicle(vehicle: str, seconds: float):
    """(the vehicle, the ``sim serve`` subprocess behind it or None): PX4Vehicle over loopback UDP to a
    simulator that outlives the benchmark by a minute, or a NullVehicle."""
    if vehicle == "serve":
        from ..vehicles.px4 import PX4Vehicle

        port = _free_port()
        proc = subprocess.Popen([sys.executable, "-m", "trailnav", "sim", "serve", "--mavlink",
                                 f"udp:127.0.0.1:{port}", "--bind-host", "127.0.0.1", "--quiet",
                                 "--duration", str(seconds + 60)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE)
        veh = PX4Vehicle(f"udp:127.0.0.1:{port}")
        if not veh.wait_connected(30.0):
            proc.kill()
            raise TrailnavError("sim serve did not come up: " + proc.stderr.read().decode()[-500:])
        return veh, proc
    if vehicle == "null":
        return NullVehicle(), None
    raise TrailnavError("--vehicle must be serve or null")


def _start_inference(backend: str, seed: int, log: FlightLog | None):
    """(TrailNet in a worker thread on a 30 Hz synthetic camera, the model's label), warmed up first."""
    net, label = make_timing_backend(backend)
    image = np.random.default_rng(seed).integers(0, 256, (360, 640, 3), dtype=np.uint8)
    net.predict(image)  # warm-up (first-call compilation) outside the measurement
    worker = TrailWorker(net, SyntheticFrames(image, 30.0),
                         on_estimate=log.on_estimate if log is not None else None)
    return worker, label


def _run_loop(pilot: Pilot, veh, worker: TrailWorker | None, log: FlightLog | None, seconds: float):
    """The pilot on an absolute 20 Hz schedule for ``seconds``: (the timer's stats, each tick's work in ms, ticks
    per pilot mode). Without a worker a straight-ahead estimate stands in for the network's."""
    loop = PilotLoop(pilot, veh)
    timer = RateTimer(pilot.config.rate_hz)
    step_ms = []
    end = time.monotonic() + seconds
    modes = {}
    while time.monotonic() < end:
        t = timer.wait()
        t0 = time.perf_counter()
        trail = worker.latest if worker is not None else None
        if trail is None and worker is None:
            trail = TrailEstimate.from_raw(t, [0, 1, 0, 0, 1, 0])
        sp = loop.tick(t, trail=trail)
        if log is not None:
            log.on_tick(t, pilot, None, sp, veh.state())
        step_ms.append((time.perf_counter() - t0) * 1000.0)
        modes[pilot.mode] = modes.get(pilot.mode, 0) + 1
    return timer.stats(), step_ms, modes


def _loop_timings(stats: dict, step_ms: list, lat: list, seconds: float) -> dict:
    """The timer's stats, the tick work and the inference latency percentiles, the estimate rate."""
    return {
        **{k: (round(v, 3) if isinstance(v, float) else v) for k, v in stats.items()},
        "tick_work_p50_ms": round(float(np.percentile(step_ms, 50)), 3),
        "tick_work_p99_ms": round(float(np.percentile(step_ms, 99)), 3),
        "inference_p50_ms": round(float(np.percentile(lat, 50)), 2) if lat else None,
        "inference_p99_ms": round(float(np.percentile(lat, 99)), 2) if lat else None,
        "estimates_per_s": round(len(lat) / seconds, 1) if lat else None,
    }
