"""Flying on the wall clock: a camera, TrailNet in a worker thread, the 20 Hz pilot loop and a real vehicle.

This is what ``trailnav fly --connect`` runs (and ``trailnav bench pilot`` measures). Threads:
- camera: OpenCV ``VideoCapture`` on a device index or a video file (played at its own frame rate, looping,
  like redtail's image_pub); keeps only the newest frame;
- trail: runs the inference backend on each new frame and publishes the newest TrailEstimate (stamped with the
  frame's capture time, so the pilot's 0.5 s staleness check covers capture plus inference);
- detector (when one is given): the object detector on the newest frame, at most ``detector_hz`` times a second,
  publishing the newest Detections (stamped the same way) for the pilot's object stop;
- main: the pilot loop at 20 Hz on an absolute schedule (``RateTimer``).
"""

from __future__ import annotations

import json
import logging
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BadInputError, TrailnavError
from ..messages import CameraFrame, Detections, TrailEstimate
from .loop import PilotLoop, RateTimer
from .pilot import HOVER, IDLE, LANDED, NAVIGATE, Pilot, PilotConfig

log = logging.getLogger("trailnav.live")
STARTUP_WAIT_S = 120.0  # a module's process building itself (imports, model compilation) before the flight


class CameraSource:
    """The newest frame from a camera device (``"0"``, ``0``, ``/dev/video0``) or a video file."""

    def __init__(self, source: str | int, loop_video: bool = True):
        import cv2

        self._cv2 = cv2
        src = int(source) if isinstance(source, str) and source.isdigit() else source
        self.is_file = isinstance(src, str) and Path(src).is_file()
        if isinstance(src, str) and not self.is_file and not src.startswith("/dev/"):
            raise BadInputError(f"camera {source!r}: no such video file or device")
        self.cap = cv2.VideoCapture(src)
        if not self.cap.isOpened():
            raise BadInputError(f"camera {source!r}: OpenCV cannot open it")
        fps = self.cap.get(cv2.CAP_PROP_FPS) if self.is_file else 0.0
        self.period = 1.0 / fps if fps and 1.0 <= fps <= 240.0 else (1.0 / 30.0 if self.is_file else 0.0)
        self.loop_video = loop_video
        self._frame: CameraFrame | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self.frames = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        cv2 = self._cv2
        next_t = time.monotonic()
        while not self._stop.is_set():
            ok, bgr = self.cap.read()
            if not ok:
                if self.is_file and self.loop_video:
                    self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    ok, bgr = self.cap.read()
                if not ok:
                    self.error = "camera stream ended"
                    return
            t = time.monotonic()
            self.frames += 1
            with self._cond:
                self._frame = CameraFrame(t=t, image=bgr, encoding="bgr8", seq=self.frames)
                self._cond.notify_all()
            if self.period:
                next_t += self.period
                delay = next_t - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                else:
                    next_t = time.monotonic()

    def wait_newer(self, seq: int, timeout: float = 0.5) -> CameraFrame | None:
        with self._cond:
            self._cond.wait_for(lambda: self._frame is not None and self._frame.seq > seq or self._stop.is_set(),
                                timeout)
            f = self._frame
        return f if f is not None and f.seq > seq else None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.cap.release()


class ModuleRunner:
    """What a perception module's runner (a thread here, a process in ``control.isolated``) shares: taking the
    newest frame under its rate limit, injected faults for tests, and its status from its flags."""

    FAULTS = ("crash", "crash-loop", "hang")
    RESTART_BACKOFF_S = (0.5, 1.0, 2.0, 4.0, 8.0)
    _fault: str | None = None
    _restarting = False
    _starting = False
    last_result_at: float | None = None

    def inject_fault(self, kind: str) -> None:
        if kind not in self.FAULTS:
            raise ValueError(f"fault must be one of {self.FAULTS}")
        self._fault = kind

    def _dead(self) -> bool:
        raise NotImplementedError

    def _back_off(self, why: str) -> bool:
        """After the module died (``why``): wait out the next back-off and return True to restart it; False when
        its restarts are used up (it is declared crashed) or it is closed meanwhile."""
        if self.restarts >= len(self.RESTART_BACKOFF_S):
            self.error = f"{self.name} {why} (after {self.restarts} restarts)"
            log.error(self.error)
            return False
        wait = self.RESTART_BACKOFF_S[self.restarts]
        self.error = f"{self.name} {why}; restarting in {wait:g} s"
        log.error(self.error)
        self._restarting = True
        if self._stop.wait(wait):
            return False
        self.restarts += 1
        self._restarting = False
        return True

    def _take_newest(self, seq: int, next_t: float):
        """The newest frame after ``seq`` once the rate limit allows (None: not yet, or none), counting the frames
        the camera took meanwhile that this module never sees."""
        if self.period and time.monotonic() < next_t:
            self._stop.wait(next_t - time.monotonic())
            return None
        f = self.frames.wait_newer(seq)
        if f is not None and seq and f.seq > seq + 1:
            self.skipped += f.seq - seq - 1
        return f

    def status(self, stale_s: float = 1.0) -> str:
        """ok | stale (alive, but no result for ``stale_s``) | starting | restarting | crashed (restarts used up) |
        stopped."""
        if self._stop.is_set():
            return "stopped"
        if self._dead():
            return "crashed"
        if self._restarting:
            return "restarting"
        if self._starting:
            return "starting"
        last = self.last_result_at
        return "stale" if last is not None and time.monotonic() - last > stale_s else "ok"


class FrameWorker(ModuleRunner):
    """A perception module in a thread of its own: ``compute`` on the newest frame of ``frames`` (anything with
    ``wait_newer``), at most ``max_hz`` times a second (None: every new frame); ``latest`` is the newest result,
    stamped with its frame's capture time; ``on_result`` (frame, result), if given, sees each one (the flight
    log). A frame that fails is a warning and skipped: the pilot sees the result grow stale. A module whose loop
    dies (an error outside one frame's computation) is restarted after ``RESTART_BACKOFF_S`` (0.5, 1, 2, 4, 8 s;
    ``restarts`` counts them), and declared crashed when it dies once more; meanwhile its result grows stale and
    the pilot's stale-input rules hold the vehicle. ``status`` says whether the module is ok, stale (no result for
    a while though frames come: hung; a thread cannot be killed, so a hung one is only declared), restarting or
    crashed; ``inject_fault`` makes it crash once, crash at every start, or hang, for fault tests
    (``bench stack --fault``)."""

    name = "module"

    def __init__(self, frames, on_result=None, max_hz: float | None = None):
        self.frames, self.on_result = frames, on_result
        self.period = 1.0 / max_hz if max_hz else 0.0
        self.latest = None
        self.latencies_ms: list[float] = []
        self.skipped = 0  # frames the camera took while this module was busy, never seen by it
        self.cpu_s = 0.0  # CPU time of its own thread in compute (a runtime's worker pool is not in it)
        self.error: str | None = None
        self.restarts = 0
        self.last_result_at: float | None = None  # time.monotonic() of the newest result
        self._fault: str | None = None
        self._restarting = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._guarded_run, name=self.name, daemon=True)
        self._thread.start()

    def _dead(self) -> bool:
        return not self._thread.is_alive()

    def _guarded_run(self) -> None:
        while True:
            try:
                self._run()
                return  # closed
            except BaseException as e:  # the module died: say so; the pilot's stale-input rules take over
                if not self._back_off(f"crashed: {type(e).__name__}: {e}"):
                    return

    def compute(self, frame: CameraFrame, seconds_of) -> object:
        raise NotImplementedError

    def _run(self) -> None:
        seq = 0
        next_t = 0.0
        while not self._stop.is_set():
            f = self._take_newest(seq, next_t)
            if f is None:
                continue
            seq = f.seq
            if self._fault in ("crash", "crash-loop"):
                if self._fault == "crash":
                    self._fault = None  # once: the restarted module works
                raise RuntimeError("injected crash")
            if self._fault == "hang":
                self._stop.wait()  # stuck until the module is closed, as a hung native call
                return
            t0 = time.monotonic()
            c0 = time.thread_time()
            next_t = t0 + self.period
            try:
                result = self.compute(f, lambda: time.monotonic() - t0)
            except Exception as e:  # a broken frame must not end the flight; the pilot sees the staleness
                self.error = f"{self.name} failed: {e}"
                log.warning(self.error)
                continue
            finally:
                self.cpu_s += time.thread_time() - c0
            self.latencies_ms.append((time.monotonic() - t0) * 1000.0)
            self.last_result_at = time.monotonic()
            self.latest = result
            if self.on_result is not None:
                self.on_result(f, result)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


class TrailWorker(FrameWorker):
    """TrailNet: ``backend.predict`` on every new frame -> the newest TrailEstimate."""

    name = "trailnet"

    def __init__(self, backend, frames, on_estimate=None):
        self.backend = backend
        super().__init__(frames, on_estimate)

    def compute(self, f: CameraFrame, seconds_of) -> TrailEstimate:
        est = self.backend.predict(f.image, encoding=f.encoding, t=f.t)
        # stamped with the capture time: the pilot's staleness check covers capture + inference
        return TrailEstimate(t=f.t, vo=est.vo, lo=est.lo, has_lateral=est.has_lateral, frame_t=f.t,
                             latency_s=seconds_of())


class DetectorWorker(FrameWorker):
    """The object detector (a ``DetectorPerception``: frame -> Detections) -> the newest Detections."""

    name = "detector"

    def __init__(self, detect, frames, on_detections=None, max_hz: float | None = 10.0):
        self.detect = detect
        super().__init__(frames, on_detections, max_hz)

    def compute(self, f: CameraFrame, seconds_of) -> Detections:
        det = self.detect(f)
        return Detections(t=f.t, boxes=det.boxes, image_width=det.image_width, image_height=det.image_height,
                          frame_t=f.t, latency_s=seconds_of())


class OdometryWorker(FrameWorker):
    """Visual odometry, metric scale and obstacles (``perception.awareness.Awareness``) on every new frame, with
    the vehicle's pose estimate read when the frame is taken up -> the newest Obstacles, or None while they are
    unknown (the pilot keeps the last ones until they are stale). ``output`` is the module's whole last result."""

    name = "odometry"

    def __init__(self, awareness, vehicle, frames, on_output=None):
        self.awareness, self.vehicle = awareness, vehicle
        self.output = None
        self._on_output = on_output
        super().__init__(frames, None)

    def compute(self, f: CameraFrame, seconds_of):
        from ..perception.awareness import AwarenessInput

        try:
            state = self.vehicle.state()
        except Exception:  # a link hiccup: this frame gets no scale, never a crash
            state = None
        out = self.awareness.step(AwarenessInput(f.t, f, state))
        self.output = out
        if self._on_output is not None:
            self._on_output(f, out)
        return out.obstacles


class SyntheticFrames:
    """A fixed image as a 30 Hz camera (for the benchmark and for tests without a camera)."""

    def __init__(self, image: np.ndarray, rate_hz: float = 30.0):
        self.image, self.period = image, 1.0 / rate_hz
        self._t0 = time.monotonic()

    def wait_newer(self, seq: int, timeout: float = 0.5) -> CameraFrame | None:
        due = self._t0 + (seq + 1) * self.period
        now = time.monotonic()
        if due > now:
            time.sleep(min(due - now, timeout))
        now = time.monotonic()
        seq_now = int((now - self._t0) / self.period)
        if seq_now <= seq:
            return None
        return CameraFrame(t=now, image=self.image, encoding="rgb8", seq=seq_now)


def make_awareness_modules(detector_file, odometry: bool, camera_hfov: float = 60.0):
    """(detector: frame -> Detections or None, visual odometry + obstacles or None) as a live flight runs them:
    the detector on flight.detection's default backend and threads, the odometry with the camera's field of view."""
    detect = awareness = None
    if detector_file is not None:
        from ..deploy.backends import create_backend
        from ..flight.detection import DEFAULT_DETECTOR_BACKEND, DEFAULT_DETECTOR_THREADS

        detect = create_backend(DEFAULT_DETECTOR_BACKEND, detector_file, task="detect",
                                threads=DEFAULT_DETECTOR_THREADS).detector()
    if odometry:
        from ..perception.awareness import Awareness, AwarenessConfig

        awareness = Awareness(AwarenessConfig(hfov_deg=camera_hfov))
    return detect, awareness


def make_backend(name: str, model_path: str | Path | None = None, **kw):
    """``trailnav.deploy.backends.create_backend`` with a clear error if the inference layer is missing."""
    try:
        from ..deploy.backends import create_backend
    except ImportError as e:
        raise TrailnavError(f"the inference backends are not available ({e})") from None
    return create_backend(name, model_path=model_path, **kw)


def make_timing_backend(name: str, model_path: str | Path | None = None):
    """For benchmarks: the shipped model if present, else a randomly initialised TrailNet run as the shipped
    model is (mirror-averaged: two passes per frame), so the timing is the same. int8 is quantized on synthetic
    frames (the timing does not depend on them), cached apart so no flight ever uses that model."""
    kw = {}
    if name == "openvino-int8":
        from ..deploy.bench import latency_only_int8

        kw = latency_only_int8()
    try:
        return make_backend(name, model_path, **kw), "shipped model" if model_path is None else str(model_path)
    except TrailnavError as e:
        if "backends are not available" in str(e):
            raise
        from ..deploy.weights import save_weights
        from ..nets import build

        tmp = Path(tempfile.mkdtemp(prefix="trailnav-bench-")) / "trailnet-random.safetensors"
        save_weights(tmp, build("trailnet", seed=0), "trailnet", provenance={"note": "random init, timing only"},
                     inference={"mirror_average": True})
        return make_backend(name, tmp, **kw), "random-init trailnet (no shipped model)"


@dataclass
class FlightResult:
    seconds: float
    final_mode: str
    fault: str | None
    loop: dict
    inference_ms_p50: float | None
    estimates: int
    requests: list
    events: list
    log_path: str | None
    mcap_path: str | None = None
    mcap_messages: int = 0
    mcap_dropped: int = 0
    network: list = field(default_factory=list)  # [seconds since the start, "on" / "off"] at each switch
    ai_score: float = 0.0  # redtail's dnn / (dnn + joystick) commands
    detections: int | None = None  # the detector's outputs (None: no detector ran)
    detector_ms_p50: float | None = None
    odometry: dict | None = None  # the visual odometry's counters (None: it did not run)
    modules: dict = field(default_factory=dict)  # per perception module: its status at the end, restarts, error


TAKEOFF_TIMEOUT_S = 60.0  # arming and the climb take seconds; past this (beyond --duration) the flight ends
LAND_TIMEOUT_S = 60.0  # a landing from trail height takes seconds; past this the flight ends unconfirmed
LAND_LINK_LOST_S = 10.0  # no link this long while landing: nothing we send arrives; PX4's own failsafe lands it


class FlightLog:
    """What a wall-clock flight writes to MCAP (``fly --connect``, and ``bench pilot --mcap`` to time it): frames
    and estimates from the TrailNet worker (``on_estimate``), the tick's teleop, setpoint, state and pilot mode
    changes (``on_tick``), on the epoch clock, through a ``BackgroundMcapLog`` (the loop only queues)."""

    def __init__(self, path, live=None):
        from ..flight.mcaplog import BackgroundMcapLog

        # ``live``: a flight.liveview.LiveView, fed from the log's writer thread (the loop never waits on it)
        self.log = BackgroundMcapLog(path, time_offset_s=time.time() - time.monotonic(), max_image_width=640,
                                     live=live)
        self._mode = None
        self._network = None

    def on_estimate(self, frame, est) -> None:
        self.log.log("/camera/image", frame)
        self.log.log("/trail/estimate", est)

    def on_detections(self, frame, det) -> None:
        self.log.log("/detections", det)

    def on_odometry(self, frame, out) -> None:
        if out.obstacles is not None:
            self.log.log("/obstacles", out.obstacles)
        odometry_map = out.map_message(frame.t)
        if odometry_map is not None:
            self.log.log("/odometry", odometry_map)

    def on_tick(self, t: float, pilot, teleop, setpoint, state) -> None:
        if pilot.mode != self._mode:
            self.log.log("/events", {"t": t, "kind": "pilot_mode", "mode": pilot.mode, "fault": pilot.fault,
                                     "reason": pilot.reason})
            self._mode = pilot.mode
        if pilot.dnn_enabled != self._network:
            self.log.log("/events", {"t": t, "kind": "network", "on": pilot.dnn_enabled})
            self._network = pilot.dnn_enabled
        for topic, msg in (("/teleop", teleop), ("/pilot/setpoint", setpoint), ("/vehicle/state", state)):
            if msg is not None:
                self.log.log(topic, msg)

    def close(self) -> None:
        self.log.close()
        if self.log.error:
            log.warning(self.log.error)


def _write_line(logf, path, record: dict):
    """One JSON line of the per-tick log; a failing disk (full, gone) stops that log with a warning, never the
    flight. Returns the file, or None once it has failed."""
    try:
        logf.write(json.dumps(record) + "\n")
        return logf
    except (OSError, ValueError) as e:
        log.warning("%s: per-tick log stopped (%s); the flight goes on", path, e)
        try:
            logf.close()
        except OSError:
            pass
        return None


def fly_live(vehicle, frames, backend, *, pilot_config: PilotConfig | None = None, duration_s: float = 60.0,
             teleop=None, land_at_end: bool = True, log_path: str | Path | None = None, on_status=None,
             stop: threading.Event | None = None, mcap_path: str | Path | None = None, detector=None,
             detector_hz: float = 10.0, awareness=None, live=None, processes=None) -> FlightResult:
    """Take off, follow the trail for ``duration_s`` seconds counted from the end of the climb (or until ``stop``
    is set), then land. ``log_path``: a JSON line per tick; ``mcap_path``: the flight in MCAP for Foxglove (frames,
    TrailNet's estimates, detections, setpoints, the vehicle's state, teleop, pilot mode changes), on the wall
    clock. ``detector``: frame -> Detections (a detector backend's ``detector()``) for the object stop;
    ``awareness``: a ``perception.awareness.Awareness`` (visual odometry -> obstacles) for the obstacle stop;
    ``live``: a ``flight.liveview.LiveView`` that serves what goes to the MCAP file as it is written;
    ``processes``: a ``control.isolated.ModuleProcesses`` to run TrailNet, the detector and the odometry each in a
    process of its own (killed and restarted when hung) instead of threads (``backend``, ``detector`` and
    ``awareness`` are then None)."""
    pilot = Pilot(pilot_config or PilotConfig())
    loop = PilotLoop(pilot, vehicle)
    mcap = FlightLog(mcap_path, live=live) if mcap_path is not None else None
    on = (mcap.on_estimate, mcap.on_detections, mcap.on_odometry) if mcap is not None else (None, None, None)
    if processes is not None:
        worker, detections, odometry = processes.start(frames, vehicle, *on)
    else:
        worker = TrailWorker(backend, frames, on_estimate=on[0])
        detections = DetectorWorker(detector, frames, on[1], max_hz=detector_hz) if detector is not None else None
        odometry = OdometryWorker(awareness, vehicle, frames, on[2]) if awareness is not None else None
    timer = RateTimer(pilot.config.rate_hz)
    stop = stop or threading.Event()
    logf = open(log_path, "w", buffering=1) if log_path else None  # a line at a time: a kill loses no tick
    t_start = time.monotonic()
    last_status = 0.0
    landing_since = link_down_since = None
    following_since = None  # the duration counts trail following, not arming and the climb
    interrupted = False
    network = [[0.0, "on" if pilot.dnn_enabled else "off"]]
    try:
        if processes is not None and not worker.wait_ready(STARTUP_WAIT_S):  # before arming: it builds its model
            raise TrailnavError(f"TrailNet's process gave no estimate in {STARTUP_WAIT_S:g} s "
                                f"({worker.error or 'still starting'})")
        pilot.start()
        while True:
            t, interrupted = _next_tick(timer, stop, interrupted, landing_since is not None)
            elapsed = t - t_start
            if pilot.mode == IDLE and pilot.fault:  # could not enter OFFBOARD and arm
                break
            if following_since is None and pilot.mode in (NAVIGATE, HOVER):
                following_since = t
            if landing_since is None and _time_to_land(t, elapsed, following_since, duration_s, stop):
                if not land_at_end:
                    break
                pilot.land()
                landing_since = t
            cmd = teleop.poll(t) if teleop is not None else None
            sp = loop.tick(t, trail=worker.latest, teleop=cmd,
                           detections=detections.latest if detections is not None else None,
                           obstacles=odometry.latest if odometry is not None else None)
            st = vehicle.state()
            _note_network_switch(network, pilot, elapsed)
            if mcap is not None:
                mcap.on_tick(t, pilot, cmd, sp, st)
            if logf is not None:
                logf = _write_line(logf, log_path, _tick_record(elapsed, pilot, sp, st, worker))
            if on_status is not None and t - last_status >= 1.0:
                last_status = t
                on_status(pilot, st, worker)
            if pilot.mode == LANDED:  # our landing, or a failsafe's / the operator's
                break
            link_down_since = (link_down_since or t) if st is not None and not st.connected else None
            if landing_since is not None and _landing_given_up(t, landing_since, link_down_since):
                break
    finally:
        health = {w.name: {"status": w.status(), "restarts": w.restarts, "error": w.error}  # before they close
                  for w in (worker, detections, odometry) if w is not None}
        for module in (detections, odometry):
            if module is not None:
                module.close()
        _close_flight_logs(worker, logf, log_path, mcap)
    result = _flight_result(pilot, loop, timer, worker, vehicle, t_start, log_path, mcap_path, mcap, network)
    result.modules = health
    if detections is not None:
        lat = detections.latencies_ms
        result.detections = len(lat)
        result.detector_ms_p50 = float(np.median(lat)) if lat else None
    if odometry is not None:
        lat = odometry.latencies_ms
        stats = odometry.stats() if hasattr(odometry, "stats") else awareness.stats()  # a process's: its last
        result.odometry = {**stats, "ms_p50": float(np.median(lat)) if lat else None,
                           "error": odometry.error}
    return result


def _next_tick(timer: RateTimer, stop: threading.Event, interrupted: bool, landing: bool) -> tuple[float, bool]:
    """(the next 20 Hz tick's time, whether Ctrl-C was pressed). The first Ctrl-C sets ``stop`` (the vehicle
    lands); a second one, or one while landing, aborts (PX4's failsafe takes over)."""
    try:
        return timer.wait(), interrupted
    except KeyboardInterrupt:
        if interrupted or landing:
            raise
        stop.set()
        log.warning("interrupted: landing (Ctrl-C again to abort)")
        return time.monotonic(), True


def _time_to_land(t: float, elapsed: float, following_since: float | None, duration_s: float,
                  stop: threading.Event) -> bool:
    """Whether the flight should land now: ``duration_s`` of trail following done, ``stop`` set, or still not
    following the trail ``TAKEOFF_TIMEOUT_S`` past the duration."""
    following = t - following_since if following_since is not None else 0.0
    never_up = following_since is None and elapsed >= duration_s + TAKEOFF_TIMEOUT_S
    if never_up:
        log.warning("not following the trail %.0f s after the start; landing", elapsed)
    return following >= duration_s or stop.is_set() or never_up


def _note_network_switch(network: list, pilot: Pilot, elapsed: float) -> None:
    """Append [seconds, "on" / "off"] to ``network`` when the pilot's network switch changed (A / B, or an object
    stop's latch)."""
    if pilot.dnn_enabled != (network[-1][1] == "on"):
        network.append([round(elapsed, 2), "on" if pilot.dnn_enabled else "off"])
        log.info("network %s at %.1f s", network[-1][1], elapsed)


def _tick_record(elapsed: float, pilot: Pilot, sp, st, worker: TrailWorker) -> dict:
    """One tick of the per-tick JSON log."""
    return {
        "t": round(elapsed, 3), "mode": pilot.mode, "fault": pilot.fault, "reason": pilot.reason,
        "dnn": pilot.dnn_enabled,
        "sp": None if sp is None else [round(float(v), 3) for v in sp.position] + [round(sp.yaw, 3)],
        "source": None if sp is None else sp.source,
        "pos": None if st is None else [round(float(v), 3) for v in st.position],
        "vehicle_mode": None if st is None else st.mode,
        "trail": None if worker.latest is None else [round(v, 4) for v in worker.latest.raw]}


def _landing_given_up(t: float, landing_since: float, link_down_since: float | None) -> bool:
    """Whether to stop waiting for the landing: not down ``LAND_TIMEOUT_S`` after the land command, or the link
    lost for ``LAND_LINK_LOST_S`` (nothing we send arrives)."""
    if t - landing_since > LAND_TIMEOUT_S:
        log.warning("not landed %.0f s after the land command; giving up", LAND_TIMEOUT_S)
        return True
    if link_down_since is not None and t - link_down_since > LAND_LINK_LOST_S:
        log.warning("vehicle link lost for %.0f s while landing: left to PX4's offboard-loss failsafe",
                    LAND_LINK_LOST_S)
        return True
    return False


def _close_flight_logs(worker: TrailWorker, logf, log_path, mcap: FlightLog | None) -> None:
    """Stop the TrailNet worker and close the per-tick log and the MCAP log (a failing close is a warning)."""
    worker.close()
    if logf is not None:
        try:
            logf.close()
        except OSError as e:
            log.warning("%s: per-tick log not closed (%s)", log_path, e)
    if mcap is not None:
        mcap.close()


def _flight_result(pilot: Pilot, loop: PilotLoop, timer: RateTimer, worker: TrailWorker, vehicle, t_start: float,
                   log_path, mcap_path, mcap: FlightLog | None, network: list) -> FlightResult:
    """What ``fly_live`` returns: how the flight ended, the loop's timing, inference, requests and logs."""
    lat = worker.latencies_ms
    return FlightResult(seconds=time.monotonic() - t_start, final_mode=pilot.mode, fault=pilot.fault,
                        loop=timer.stats(),
                        inference_ms_p50=float(np.median(lat)) if lat else None, estimates=len(lat),
                        requests=[(round(t - t_start, 2), r, res) for t, r, res in loop.requests],
                        events=[e for _, e in getattr(vehicle, "events", [])],
                        log_path=str(log_path) if log_path else None,
                        mcap_path=str(mcap_path) if mcap_path else None,
                        mcap_messages=mcap.log.messages if mcap else 0, mcap_dropped=mcap.log.dropped if mcap else 0,
                        network=network, ai_score=round(pilot.ai_score, 4))
