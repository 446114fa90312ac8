"""Perception modules in processes of their own: a hung or crashed module is killed and restarted.

``live.FrameWorker`` runs a module in a thread: cheap, but a thread stuck in a native call cannot be stopped, so
a hung module can only be declared stale. ``ProcessWorker`` has the same interface (``latest``, ``latencies_ms``,
``skipped``, ``cpu_s``, ``error``, ``restarts``, ``status``, ``inject_fault``, ``close``) and runs the module's
computation in a spawned child process:

- frames go through shared memory: the parent copies the newest camera frame into a buffer the child maps, and
  the child computes on a view of it (no pickling of images); one request at a time, so the buffer is never
  written while the child reads it;
- a request not answered within ``hang_s`` (``startup_s`` for the first after a start: imports and model
  compilation) means the module hung: the child is killed; a child that dies (a segfault, an exit) crashed.
  Either way it is restarted after the same back-off as a thread (0.5, 1, 2, 4, 8 s) and declared crashed when
  it fails once more; meanwhile its result grows stale and the pilot's stale-input rules hold the vehicle;
- ``cpu_s`` is the child's whole CPU time (its inference runtime's threads included), reported with each result.

The child builds its module from ``factory`` (a picklable callable: a module-level function, possibly in a
``functools.partial``) returning ``compute(frame, state) -> result``; ``state`` is what ``state_of()`` gave in the
parent when the frame was taken up (the vehicle's pose, for the odometry), or None.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import threading
import time
from dataclasses import dataclass
from functools import partial
from multiprocessing import shared_memory

import numpy as np

from ..messages import CameraFrame, Detections, TrailEstimate
from .live import ModuleRunner

log = logging.getLogger("trailnav.live")
ISOLATIONS = ("thread", "process")  # how a live stack runs its perception modules (bench stack, fly --connect)


def _child_main(factory, conn, shm_name: str) -> None:
    """The child process: build the module, then answer one frame request at a time."""
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        compute = factory()
        while True:
            msg = conn.recv()
            if msg is None:
                return
            seq, t, shape, dtype, encoding, state, fault = msg
            if fault == "crash":
                import os

                os._exit(3)  # dies as a native crash would: no reply, no clean-up
            if fault == "hang":
                while True:
                    time.sleep(3600)
            image = np.ndarray(shape, dtype=dtype, buffer=shm.buf)  # a view: no copy
            frame = CameraFrame(t=t, image=image, encoding=encoding, seq=seq)
            c0, w0 = time.process_time(), time.monotonic()
            try:
                result = compute(frame, state)
                conn.send(("ok", result, time.monotonic() - w0, time.process_time() - c0))
            except Exception as e:  # one bad frame: say so and wait for the next
                conn.send(("error", f"{type(e).__name__}: {e}", time.monotonic() - w0, time.process_time() - c0))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        return
    finally:
        shm.close()


class ProcessWorker(ModuleRunner):
    """A perception module in a child process (module docstring), fed the newest frame of ``frames``."""

    def __init__(self, name: str, factory, frames, on_result=None, max_hz: float | None = None, state_of=None,
                 hang_s: float = 2.0, startup_s: float = 90.0):
        self.name, self.factory, self.frames, self.on_result = name, factory, frames, on_result
        self.state_of = state_of
        self.period = 1.0 / max_hz if max_hz else 0.0
        self.hang_s, self.startup_s = hang_s, startup_s
        self.latest = None
        self.output = None  # the module's whole last result (the odometry's AwarenessOutput)
        self.latencies_ms: list[float] = []
        self.skipped = 0
        self.cpu_s = 0.0
        self.error: str | None = None
        self.restarts = 0
        self.last_result_at: float | None = None
        self.pid: int | None = None
        self._fault: str | None = None
        self._restarting = False
        self._crashed = False
        self._starting = True  # a child is building its module (imports, model compilation)
        self.startup_times_s: list[float] = []  # each start's time to its first result
        self._stop = threading.Event()
        self._ctx = mp.get_context("spawn")
        self._proc = self._conn = self._shm = None
        self._thread = threading.Thread(target=self._supervise, name=f"{name}-supervisor", daemon=True)
        self._thread.start()

    def _dead(self) -> bool:
        return self._crashed

    def wait_ready(self, timeout: float) -> bool:
        """Block until the first result after the start (or ``timeout``): the benchmark's clock starts then."""
        end = time.monotonic() + timeout
        while self.last_result_at is None and time.monotonic() < end and not self._stop.is_set():
            time.sleep(0.05)
        return self.last_result_at is not None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._end_child()

    # ------------------------------------------------------------------ the child's lifecycle
    def _start_child(self, nbytes: int) -> None:
        self._shm = shared_memory.SharedMemory(create=True, size=max(nbytes, 1))
        self._conn, child_conn = self._ctx.Pipe()
        self._proc = self._ctx.Process(target=_child_main, args=(self.factory, child_conn, self._shm.name),
                                       name=f"trailnav-{self.name}", daemon=True)
        self._proc.start()
        child_conn.close()
        self._starting = True
        self.pid = self._proc.pid

    def _end_child(self) -> None:
        proc, conn, shm = self._proc, self._conn, self._shm
        self._proc = self._conn = self._shm = None
        if conn is not None:
            try:
                conn.send(None)
            except (OSError, BrokenPipeError):
                pass
            conn.close()
        if proc is not None:
            proc.join(timeout=0.5)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=2.0)
        if shm is not None:
            shm.close()
            try:
                shm.unlink()
            except FileNotFoundError:
                pass

    def _supervise(self) -> None:
        while not self._stop.is_set():
            why = self._serve()
            self._end_child()
            if why is None or self._stop.is_set():
                return
            if not self._back_off(why):
                self._crashed = True
                return
            if self._fault in ("crash", "hang"):  # one-off: the restarted module works (crash-loop stays)
                self._fault = None

    def _serve(self) -> str | None:
        """Feed the child frames until it fails (returns why: crashed / hung) or the worker closes (None)."""
        seq, next_t, first = 0, 0.0, True
        while not self._stop.is_set():
            f = self._take_newest(seq, next_t)
            if f is None:
                continue
            seq = f.seq
            image = np.ascontiguousarray(f.image)
            if self._shm is None or self._shm.size < image.nbytes:
                self._end_child()
                self._start_child(image.nbytes)
                first = True
            np.ndarray(image.shape, image.dtype, buffer=self._shm.buf)[...] = image
            state = None
            if self.state_of is not None:
                try:
                    state = self.state_of()
                except Exception:  # a link hiccup: this frame goes without the vehicle's pose
                    state = None
            fault = self._fault if self._fault in ("crash", "crash-loop", "hang") else None
            t0 = time.monotonic()
            next_t = t0 + self.period
            try:
                self._conn.send((f.seq, f.t, image.shape, image.dtype.str, f.encoding, state,
                                 "crash" if fault == "crash-loop" else fault))
                if not self._conn.poll(self.startup_s if first else self.hang_s):
                    if self._proc is not None and not self._proc.is_alive():
                        return f"crashed (exit code {self._exit_code()})"
                    return f"hung (no result in {self.startup_s if first else self.hang_s:g} s): killed"
                kind, result, _, cpu = self._conn.recv()
            except (EOFError, OSError, BrokenPipeError):
                return f"crashed (exit code {self._exit_code()})"
            was_first, first = first, False
            if was_first:  # the start's time (imports, compilation) is not a frame's latency
                self.startup_times_s.append(round(time.monotonic() - t0, 2))
                self._starting = False
            self.cpu_s += cpu
            if kind == "error":
                self.error = f"{self.name} failed: {result}"
                log.warning(self.error)
                continue
            if not was_first:
                self.latencies_ms.append((time.monotonic() - t0) * 1000.0)
            self.last_result_at = time.monotonic()
            self._deliver(f, result)
        return None

    def _exit_code(self):
        """The dead child's exit code (its pipe closes a moment before the process is reaped)."""
        if self._proc is None:
            return None
        self._proc.join(timeout=1.0)
        return self._proc.exitcode

    def _deliver(self, frame: CameraFrame, result) -> None:
        self.latest = result
        if self.on_result is not None:
            self.on_result(frame, result)


class OdometryProcessWorker(ProcessWorker):
    """The odometry in a process: the child returns the whole AwarenessOutput and the module's counters;
    ``latest`` is its Obstacles (None while unknown), ``output`` the whole, as ``live.OdometryWorker``, and
    ``stats()`` the counters ``Awareness.stats`` gives."""

    _stats: dict = {}

    def _deliver(self, frame: CameraFrame, result) -> None:
        self.output, self._stats = result
        self.latest = self.output.obstacles
        if self.on_result is not None:
            self.on_result(frame, self.output)

    def stats(self) -> dict:
        return dict(self._stats)


# ---------------------------------------------------------------------- the modules' factories (run in the child)
def _trailnet_module(backend: str, model_path, calib=None, timing: bool = False):
    from .live import make_backend, make_timing_backend

    net = make_timing_backend(backend, model_path)[0] if timing else make_backend(backend, model_path, calib=calib)

    def compute(f: CameraFrame, state) -> TrailEstimate:
        c0 = time.monotonic()
        est = net.predict(f.image, encoding=f.encoding, t=f.t)
        return TrailEstimate(t=f.t, vo=est.vo, lo=est.lo, has_lateral=est.has_lateral, frame_t=f.t,
                             latency_s=time.monotonic() - c0)
    return compute


def _detector_module(detector_file: str):
    from ..deploy.backends import create_backend
    from ..flight.detection import DEFAULT_DETECTOR_BACKEND, DEFAULT_DETECTOR_THREADS

    detect = create_backend(DEFAULT_DETECTOR_BACKEND, detector_file, task="detect",
                            threads=DEFAULT_DETECTOR_THREADS).detector()

    def compute(f: CameraFrame, state) -> Detections:
        c0 = time.monotonic()
        det = detect(f)
        return Detections(t=f.t, boxes=det.boxes, image_width=det.image_width, image_height=det.image_height,
                          frame_t=f.t, latency_s=time.monotonic() - c0)
    return compute


def _odometry_module(camera_hfov: float):
    from ..perception.awareness import Awareness, AwarenessConfig, AwarenessInput

    awareness = Awareness(AwarenessConfig(hfov_deg=camera_hfov))

    def compute(f: CameraFrame, state):
        return awareness.step(AwarenessInput(f.t, f, state)), awareness.stats()
    return compute


def trailnet_process(backend: str, model_path, frames, on_estimate=None, calib=None, timing: bool = False, **kw
                     ) -> ProcessWorker:
    """TrailNet (``backend`` on ``model_path``; ``timing``: the benchmark's model, ``live.make_timing_backend``)."""
    return ProcessWorker("trailnet", partial(_trailnet_module, backend, None if model_path is None else
                                             str(model_path), None if calib is None else str(calib), timing),
                         frames, on_estimate, **kw)


def detector_process(detector_file, frames, on_detections=None, max_hz: float | None = 10.0, **kw
                     ) -> ProcessWorker:
    return ProcessWorker("detector", partial(_detector_module, str(detector_file)), frames, on_detections,
                         max_hz=max_hz, **kw)


def odometry_process(vehicle, frames, camera_hfov: float = 60.0, on_output=None, **kw) -> OdometryProcessWorker:
    return OdometryProcessWorker("odometry", partial(_odometry_module, camera_hfov), frames, on_output,
                                 state_of=vehicle.state if vehicle is not None else None, **kw)


@dataclass(frozen=True)
class ModuleProcesses:
    """What ``fly_live`` needs to start TrailNet, the detector and the odometry each in a process of its own
    (``fly --connect --isolation process``): the backends are built in the children, from these."""

    backend: str
    model: str | None = None
    calib: str | None = None
    detector_file: str | None = None
    detector_hz: float = 10.0
    odometry: bool = False
    camera_hfov: float = 60.0

    def start(self, frames, vehicle, on_estimate=None, on_detections=None, on_odometry=None):
        """(TrailNet, detector or None, odometry or None) workers, started."""
        trail = trailnet_process(self.backend, self.model, frames, on_estimate, calib=self.calib)
        det = detector_process(self.detector_file, frames, on_detections, max_hz=self.detector_hz) \
            if self.detector_file is not None else None
        odo = odometry_process(vehicle, frames, self.camera_hfov, on_odometry) if self.odometry else None
        return trail, det, odo
