"""One closed-loop flight in the simulator: TrailNet flies the quadrotor along a generated forest trail.

The modules run on the runner at their own rates, in simulated time (lockstep):

    physics (advanced to every tick)
    camera    30 Hz  render the onboard camera                       -> /camera/image     CameraFrame
    trailnet  30 Hz  the inference backend on the newest frame when  -> /trail/estimate   TrailEstimate
                     free; each estimate delivered after its compute time (``flight.compute``), stamped with
                     its frame's capture time, as on a drone
    detector  10 Hz  the object detector (``flight.detection``) the  -> /detections       Detections
                     same way, in a thread of its own; the pilot stops for people and animals
    odometry  30 Hz  visual odometry, metric scale from the vehicle's -> /obstacles       Obstacles
                     odometry, obstacles in the corridor (``perception.awareness``; ``odometry=True``), each
                     result after its compute time, in a thread of its own; the pilot's obstacle stop
    safety    20 Hz  the virtual safety pilot looks at ground truth  -> /teleop           TeleopCommand
    pilot     20 Hz  trailnav.control.pilot.Pilot: state -> setpoint -> /pilot/setpoint   Setpoint
    recorder  20 Hz  ground-truth trace, end conditions, progress
    video     15 Hz  onboard video with the predictions and detections drawn

Every message on the bus goes to the MCAP log. The run folder gets summary.json, topdown.png, onboard.mp4,
flight.mcap, trace.csv and run.json.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import config as config_io
from ..control.frames import wrap_angle
from ..control.pilot import DEFAULT_STOP_LATERAL_M, check_flight_altitude, object_stop_boxes
from ..cpu import native_bf16
from ..deploy.calib_option import check_calib
from ..errors import BadInputError, Interrupted
from ..messages import CameraFrame, TeleopCommand, TrailEstimate, VehicleState
from ..runs import start_run, write_json
from .. import splits
from ..sim.world import MAX_LENGTH_M, WORLD_REVISION, check_seed
from .bus import Bus
from .actors import PlacedObjectMotion, check_motion
from ..perception.awareness import Awareness, AwarenessInput, AwarenessOutput
from ..perception.detect import check_class_thresholds
from .compute import DelayedCompute, LatencyConfig
from .detection import (DEFAULT_DETECTOR_BACKEND, DEFAULT_DETECTOR_THREADS, box_summary, detection_rows,
                        make_detector)
from .interrupt import graceful_stop
from .mcaplog import McapLog
from .oracle import OracleConfig, oracle_estimate
from .plots import plot_top_down
from .runner import Runner, Task
from .safety import SAFETY_REVISION, SafetyConfig, SafetyPilot, Situation, autonomy_pct
from .trace import FlightTrace, summarize
from .video import OnboardVideo, draw_depth, draw_overlay

TRAILS = ("straight", "zigzag", "long")
DEFAULT_DISTANCE = {"straight": 100.0, "zigzag": 250.0, "long": 1000.0}
MAX_STOP_CANDIDATES = 20000  # kept per flight (10 Hz for over half an hour)
ORACLE_BACKENDS = ("oracle", "oracle-3class")
# Flights and experiments fly test worlds by default (``trailnav.splits``): HELD_OUT_SEED_BASE + k is test world k.
HELD_OUT_SEED_BASE = splits.BASES["test"]


# A person or animal within this far of the trail's edge is "on the trail"; the safety pilot accepts a hold
# while one is at most STOP_EXPECTED_AHEAD_M ahead along the trail.
STOP_EXPECTED_MARGIN_M = 0.5
STOP_EXPECTED_AHEAD_M = 20.0

# What a flight was flown under; a cached result whose revisions differ (a missing one counts as 1) is stale.
REVISIONS = {"safety_revision": SAFETY_REVISION, "world_revision": WORLD_REVISION}


def latency_rule(cfg: FlightConfig) -> str:
    """How a flight delays TrailNet's estimates, as its summary records it: a fixed latency, the measured compute
    times, or none (the ground-truth oracle takes no compute, so it is delayed only by a latency set for it)."""
    if cfg.backend in ORACLE_BACKENDS and cfg.latency.trailnet_ms is None:
        return "none (ground truth)"
    return cfg.latency.describe("trailnet")


def flown_under_current_revisions(summary: dict) -> bool:
    return all(summary.get(k, 1) == v for k, v in REVISIONS.items())


@dataclass
class FlightConfig:
    seed: int = HELD_OUT_SEED_BASE + 1
    trail: str = "zigzag"  # straight | zigzag | long (1 km over hills)
    distance_m: float | None = None  # default: straight 100, zigzag 250, long 1000
    trail_width_m: float | None = None  # a fixed width (the disturbance experiment's 2 m); None: the world's
    altitude_m: float = 1.5  # flight height above the ground (redtail's drone launches climb 1.5 m)
    waypoint_distance_m: float = 2.0  # carrot distance: sets the speed (redtail linear_speed)
    beta1_deg: float = 10.0
    beta2_deg: float = 10.0
    backend: str = "openvino-bf16"  # a trailnav.deploy backend, or oracle / oracle-3class (ground truth)
    model: str | None = None  # weights; None = the shipped model
    # inference threads; None: 1 for a mirror-averaged network on a CPU with native bf16, else the runtime's default
    threads: int | None = None
    mirror: bool | None = None  # test-time mirror averaging (None: as the weights' metadata says)
    calib: str | None = None  # openvino-int8: a folder of frames to quantize on (once; later flights reuse it)
    camera_width: int = 320
    camera_height: int = 180
    camera_hz: float = 30.0
    trailnet_hz: float = 30.0
    # The object detector (flight.detection): "auto" = the shipped one (none in a flight that renders no camera),
    # "none", or a file
    detector: str | None = "auto"
    detector_backend: str = DEFAULT_DETECTOR_BACKEND
    detector_threads: int | None = DEFAULT_DETECTOR_THREADS
    detector_hz: float = 10.0
    # Visual odometry -> metric depth -> the obstacle stop (perception.awareness). Off by default: it misses
    # obstacles straight ahead and stops now and then for nothing (measured: docs/odometry.md)
    odometry: bool = False
    pilot_hz: float = 20.0
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    video: bool = True
    video_fps: float = 15.0
    mcap: bool = True
    mcap_image_every: int = 6  # log every n-th camera frame (5 Hz at 30 Hz; about 15 MB per 250 m)
    live: bool = False  # serve the flight log's channels to Foxglove while it flies (flight.liveview)
    live_port: int = 8765
    max_time_s: float | None = None  # default: distance at 0.4 m/s plus a minute
    stuck_s: float = 30.0  # end the flight after this long without 1 m of progress along the trail
    # end the flight once the pilot's object stop has held this long (experiment objects: it ended in a hover)
    end_after_object_stop_s: float | None = None
    end_after_obstacle_stop_s: float | None = None  # the same for the obstacle stop (experiment obstacles)
    object_stop_latch: bool = True  # redtail: after an object stop the network stays off until switched on again
    object_stop_centre_fraction: float = 1.0  # only boxes centred in the middle this share of the width stop it
    object_stop_lateral_m: float | None = DEFAULT_STOP_LATERAL_M  # only objects this near the axis stop it (None: any)
    # only boxes at least this probable stop it; None: the detector's weights say (flight.detection.stop_threshold)
    object_stop_min_prob: float | None = None
    object_stop_class_min_prob: dict | None = None  # per class ({"dog": 0.35}); None: the detector's own, if any
    # the world's last placed object moves (flight.actors): none | walk (along the trail) | leave (off it)
    placed_motion: str = "none"
    placed_speed_mps: float = 0.7
    placed_leave_after_s: float = 3.0
    start_s: float = 2.0  # start this far along the trail
    start_lateral_m: float = 0.0  # take off this far left (+) / right (-) of the centre line
    start_yaw_deg: float = 0.0  # facing this far left (+) / right (-) of the trail's direction
    end_margin_m: float = 20.0  # trail generated beyond the goal, so the camera sees trail at the end
    # injected disturbances (the paper's Fig. 7): ((s along the trail in m, "left" | "right"), ...)
    disturbances: tuple = ()
    disturbance_duration_s: float = 2.0
    disturbance_rate_dps: float = 15.0  # yaw rate of the injected rotation (deg/s)
    # The simulated PX4's parameters (ControllerConfig fields): the paper's Iris+ (redtail
    # tools/platforms/iris/px4settings.params: MPC_XY_P 0.5, MPC_XY_VEL_MAX 2.0), so a 2 m carrot flies ~1 m/s.
    px4: dict = field(default_factory=lambda: {"pos_p_xy": 0.5, "vel_max_xy": 2.0})
    # Physics (and the rate/attitude loops) at 250 Hz instead of the simulator's 500 Hz: half the cost, same
    # flight (PX4's rate loop ran at 250 Hz on the Pixhawk of the paper's time).
    physics_timestep_s: float = 0.004
    # Compute latency (flight.compute): each module's output arrives after its measured compute time, or after a
    # fixed latency (``latency.trailnet_ms``; a fixed one makes a network's flight repeatable to the bit).
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    # TrailNet computes in a worker thread while the physics and the next render go on (both release the GIL);
    # False: in the simulation's own thread. The delivery times are the same either way.
    pipeline: bool = True
    realtime: bool = False  # run on the wall clock (the simulator as a stand-in for a real vehicle) instead of lockstep
    render: bool | None = None  # None: render only when the backend, video or log needs frames
    world_overrides: dict = field(default_factory=dict)  # extra WorldConfig fields

    def resolved_distance(self) -> float:
        if self.trail not in TRAILS:
            raise BadInputError(f"--trail must be one of {', '.join(TRAILS)}, got {self.trail!r}")
        return float(self.distance_m if self.distance_m is not None else DEFAULT_DISTANCE[self.trail])

    def validate(self) -> None:
        check_seed(self.seed, "--seed")  # the world's own check, before any progress bar or run folder
        splits.split_of(self.seed)  # a seed outside every split is one line
        self.latency.validate()
        if self.trail not in TRAILS:
            raise BadInputError(f"--trail must be one of {', '.join(TRAILS)}, got {self.trail!r}")
        longest = MAX_LENGTH_M - self.start_s - self.end_margin_m  # the world holds the run-up and the margin
        if not 0 < self.resolved_distance() <= longest:
            raise BadInputError(f"--distance must be > 0 and at most {longest:g} m (the longest world), "
                                f"got {self.distance_m}")
        if self.camera_width < 16 or self.camera_height < 16:
            raise BadInputError(f"camera size {self.camera_width}x{self.camera_height} is too small")
        check_flight_altitude(self.altitude_m, "above the ground")
        for name in ("camera_hz", "trailnet_hz", "detector_hz", "pilot_hz", "video_fps", "waypoint_distance_m",
                     "stuck_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise BadInputError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.physics_timestep_s <= 0.02:
            raise BadInputError(f"physics_timestep_s must be in (0, 0.02] s, got {self.physics_timestep_s}")
        check_motion(self.placed_motion, self.placed_speed_mps, self.placed_leave_after_s)
        if not (math.isfinite(self.object_stop_centre_fraction) and 0.0 < self.object_stop_centre_fraction <= 1.0):
            raise BadInputError(f"object_stop_centre_fraction must be in (0, 1], got {self.object_stop_centre_fraction}")
        if self.object_stop_lateral_m is not None and not (math.isfinite(self.object_stop_lateral_m)
                                                           and self.object_stop_lateral_m > 0):
            raise BadInputError(f"object_stop_lateral_m must be > 0 metres (or none), got {self.object_stop_lateral_m}")
        if self.object_stop_min_prob is not None and not (math.isfinite(self.object_stop_min_prob)
                                                          and 0.0 <= self.object_stop_min_prob <= 1.0):
            raise BadInputError(f"object_stop_min_prob must be in [0, 1], got {self.object_stop_min_prob}")
        if self.object_stop_class_min_prob is not None:
            check_class_thresholds(self.object_stop_class_min_prob)
        for name in ("end_after_object_stop_s", "end_after_obstacle_stop_s"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise BadInputError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_time_s is not None and not self.max_time_s > 0:
            raise BadInputError(f"max_time_s must be > 0, got {self.max_time_s}")
        if self.mcap_image_every < 1:
            raise BadInputError(f"mcap_image_every must be >= 1, got {self.mcap_image_every}")
        if self.live and not self.mcap:
            raise BadInputError("live serves the flight log's channels: it needs mcap on")
        if not 0 <= self.live_port <= 65535:
            raise BadInputError(f"live_port must be 0-65535, got {self.live_port}")
        if not (math.isfinite(self.start_lateral_m) and abs(self.start_lateral_m) <= 5.0):
            raise BadInputError(f"start_lateral_m must be within +-5 m of the centre line, got {self.start_lateral_m}")
        if not (math.isfinite(self.start_yaw_deg) and abs(self.start_yaw_deg) <= 90.0):
            raise BadInputError(f"start_yaw_deg must be within +-90 deg of the trail, got {self.start_yaw_deg}")
        self.safety.validate()
        check_calib(self.backend, self.calib)
        for s, side in self.disturbances:
            if side not in ("left", "right"):
                raise BadInputError(f"a disturbance turns 'left' or 'right', got {side!r}")


def make_estimator(cfg: FlightConfig) -> tuple[Callable | None, dict]:
    """The trail module: a callable (frame) -> TrailEstimate for a real backend, or None for the oracle."""
    if cfg.backend in ORACLE_BACKENDS:
        return None, {"backend": cfg.backend, "model": "ground truth (no network)"}
    from ..deploy.backends import create_backend
    from ..deploy.weights import mirror_average_of, read_header
    from ..perception.trail import TrailPerception

    model_path = cfg.model
    if model_path is None:
        from ..deploy.weights import default_model_path

        model_path = default_model_path()  # raises a clear TrailnavError when the shipped model is absent
    model_path = Path(model_path)
    if not model_path.exists():
        raise BadInputError(f"{model_path}: no such model file")
    mirror = mirror_average_of(read_header(model_path)[1], cfg.mirror)
    # The frames render while the previous one is inferred (pipelined), on the same cores. Where the network is
    # fast next to the render (native bf16: AVX512-BF16 or AMX), a mirror-averaged network (two passes per
    # frame) flies faster on one inference thread, which leaves the other cores to the renderer; a bare one
    # flies faster on the runtime's default. Without native bf16 the network runs f32 and is the bottleneck, and
    # the runtime's default flies faster. ``threads`` set explicitly always wins.
    threads = cfg.threads if cfg.threads is not None else (1 if mirror and native_bf16() else None)
    backend = create_backend(cfg.backend, model_path, threads=threads, mirror=mirror, calib=cfg.calib)
    info = {"backend": cfg.backend, "model": str(model_path), "mirror_average": backend.mirror,
            "inference_threads": threads}
    if backend.temperatures:
        info["int8_temperatures"] = backend.temperatures
    meta = getattr(backend, "meta", None)
    if isinstance(meta, dict):
        info["model_meta"] = {k: meta[k] for k in ("arch", "provenance") if k in meta}

    perception = TrailPerception(backend)

    def estimate(frame: CameraFrame, t: float) -> TrailEstimate:
        c0 = time.perf_counter()
        est = perception(frame, t)
        return dataclasses.replace(est, latency_s=time.perf_counter() - c0)
    # measured compute time: the wall time of the perception call (what the pilot would wait on a drone)

    return estimate, info


class SimFlight:
    """Builds the world, vehicle, pilot and modules for one flight; ``run()`` flies it and writes the reports."""

    def __init__(self, cfg: FlightConfig, out: str | Path | None = None,
                 progress: Callable[[dict], None] | None = None, estimator=None, estimator_info=None) -> None:
        from . import simlink

        cfg.validate()
        self.cfg = cfg
        self.out = Path(out) if out is not None else None
        self.progress = progress
        self.distance = cfg.resolved_distance()
        if estimator is None and estimator_info is None:
            estimator, estimator_info = make_estimator(cfg)
        self.estimator, self.estimator_info = estimator, estimator_info or {}
        self.oracle_cfg = OracleConfig(lateral=cfg.backend != "oracle-3class")
        renders = (self.estimator is not None or (self.out is not None and (cfg.video or cfg.mcap))) \
            if cfg.render is None else cfg.render
        if str(cfg.detector).lower() == "auto" and not renders:
            # a ground-truth flight without a camera: rendering frames only for the detector would make every such
            # flight several times slower; a detector named explicitly still runs (and makes the flight render)
            self.detect, self.detector_info = None, {"detector": "none (auto: this flight renders no camera)"}
        else:
            self.detect, self.detector_info = make_detector(cfg.detector, cfg.detector_backend,
                                                            cfg.detector_threads)
        needs_frames = renders or self.detect is not None or cfg.odometry
        self.render = needs_frames if cfg.render is None else cfg.render
        if (self.estimator is not None or self.detect is not None or cfg.odometry) and not self.render:
            raise BadInputError("a network backend, a detector or the odometry needs camera frames (render=False)")

        self.world = simlink.make_world(cfg.seed, cfg.trail, cfg.start_s + self.distance + cfg.end_margin_m,
                                        width_m=cfg.trail_width_m, overrides=cfg.world_overrides)
        self.trail = self.world.trail
        # what a human safety pilot accepts a hover in front of: people, animals and objects blocking the trail
        # (flight worlds hold none of their own; experiments place them)
        self._stoppers = self.world.objects_of("person", "animal", "obstacle", "vehicle")
        self.link = simlink.SimLink(self.world, seed=cfg.seed, camera_size=(cfg.camera_width, cfg.camera_height),
                                    with_camera=self.render, px4=cfg.px4,
                                    timestep_s=cfg.physics_timestep_s)
        start_xyz, start_yaw = self.trail.pose_at(cfg.start_s)
        if cfg.start_lateral_m:  # off the centre line, on the ground there (a side slope may be higher or lower)
            start_xyz = start_xyz + cfg.start_lateral_m * np.array([-math.sin(start_yaw), math.cos(start_yaw), 0.0])
            start_xyz[2] = self.link.sim.ground_height(start_xyz[0], start_xyz[1])
        self.link.reset(start_xyz, start_yaw + math.radians(cfg.start_yaw_deg))
        self.s_goal = cfg.start_s + self.distance
        # Let the vehicle settle on the ground (disarmed) so the climb is measured from where it really sits.
        self.link.settle(1.0)
        self.pilot = simlink.make_pilot(cfg, climb_m=max(0.3, cfg.altitude_m - self.link.height_above_ground()),
                                        camera=self.link.sim.camera_config,
                                        detector=self.detector_info["detector"] if self.detect is not None else None)
        from ..control.loop import PilotLoop

        self.pilot_loop = PilotLoop(self.pilot, self.link, request_interval_s=0.25)
        self.safety = SafetyPilot(cfg.safety)
        self.bus = Bus()
        self.trace = FlightTrace()
        self.events: list[dict] = []
        self.nav_t0: float | None = None
        self.end_t: float | None = None
        self.end_reason = ""
        self._last_progress = (0.0, cfg.start_s)
        self._best_s = cfg.start_s
        self._last_frame: CameraFrame | None = None
        self._turn_deg = math.nan
        self._disturb: dict | None = None
        self._pending_disturbances = sorted(cfg.disturbances)
        self.disturbance_log: list[dict] = []
        self._teleop_msg: TeleopCommand | None = None
        self.max_time = cfg.max_time_s if cfg.max_time_s is not None else self.distance / 0.4 + 60.0
        self.mcap: McapLog | None = None
        self.live = None  # flight.liveview.LiveView while the flight is served live
        self._pool = self._detect_pool = self._odometry_pool = None
        from concurrent.futures import ThreadPoolExecutor

        if cfg.pipeline and self.estimator is not None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trailnet")
        fixed = cfg.latency.trailnet_ms
        if self.estimator is not None:
            self.trailnet = DelayedCompute(self._infer, None if fixed is None else fixed / 1e3, self._pool)
        else:  # ground truth takes no compute: no latency unless one is set
            self.trailnet = DelayedCompute(self._oracle, (fixed or 0.0) / 1e3)
        self.detector: DelayedCompute | None = None
        if self.detect is not None:
            if cfg.pipeline:
                self._detect_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="detector")
            fixed = cfg.latency.detector_ms
            self.detector = DelayedCompute(self.detect, None if fixed is None else fixed / 1e3, self._detect_pool)
        self._detector_offered_t = -math.inf
        self.awareness: Awareness | None = None
        self.odometer: DelayedCompute | None = None
        self._aware: AwarenessOutput | None = None  # the odometry's latest result (video, log)
        self.odometry_outputs: list[AwarenessOutput] | None = None  # a list here keeps every result (scoring)
        if cfg.odometry:
            self.awareness = Awareness()
            if cfg.pipeline:
                self._odometry_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="odometry")
            fixed = cfg.latency.odometry_ms
            self.odometer = DelayedCompute(self.awareness, None if fixed is None else fixed / 1e3,
                                           self._odometry_pool)
        self._obstacle_stop = ""
        self.obstacle_stops: list[dict] = []
        self.actor = PlacedObjectMotion(self, cfg.placed_motion, cfg.placed_speed_mps, cfg.placed_leave_after_s) \
            if cfg.placed_motion != "none" else None
        self._object_stop = ""  # the pilot's object-stop reason while one holds
        self.object_stops: list[dict] = []
        # (t, probability, class) of each delivered detection's most probable box the object stop looks at (class,
        # height, place), whatever its probability: where a stop threshold would have stopped the drone (choose it
        # on val flights)
        self.stop_candidates: list[tuple[float, float, str]] = []
        self.video: OnboardVideo | None = None

    # ------------------------------------------------------------------ ground truth
    def situation(self, t: float, state: VehicleState) -> tuple[Situation, object]:
        tp = self.trail.nearest(state.position[:2])
        ahead, _ = self.trail.pose_at(tp.s + self.cfg.safety.lookahead_m)
        obstacle, obstacle_heading = self.link.nearest_obstacle(state)
        stop_expected = self._stop_expected(tp.s)
        return Situation(t=t, lateral_offset=tp.lateral_offset, yaw_error=wrap_angle(state.yaw - tp.tangent_yaw),
                         centre_ahead=np.asarray(ahead[:2]), trail_width=tp.width, progress_s=self._best_s,
                         stop_expected=stop_expected,
                         obstacle_distance=obstacle, obstacle_heading=obstacle_heading,
                         time_to_collision=self.link.time_to_collision(state),
                         clearance=lambda heading: self.link.clearance(state.position, heading)), tp

    def _stop_expected(self, s_drone: float) -> bool:
        """A person or animal on the trail (within its edge plus a margin) at most STOP_EXPECTED_AHEAD_M ahead: a
        human safety pilot accepts a hold in front of one instead of taking over for "no progress"."""
        for o in self._stoppers:
            tp = self.trail.nearest(o.position[:2])  # where it stands now (it may walk: flight.actors)
            if abs(tp.lateral_offset) <= tp.width / 2 + STOP_EXPECTED_MARGIN_M and \
                    0.0 < tp.s - s_drone <= STOP_EXPECTED_AHEAD_M:
                return True
        return False

    # ------------------------------------------------------------------ modules
    def _capture(self, t: float) -> CameraFrame:
        return self.link.render(t)

    def _camera(self, t: float) -> None:
        frame = self._capture(t)
        self._last_frame = frame
        self.bus.publish("/camera/image", frame)
        if self.estimator is not None:
            self.trailnet.offer(frame)
        if self.odometer is not None:  # with the vehicle's own pose estimate at the capture
            self.odometer.offer(AwarenessInput(t, frame, self.link.last_odometry))

    def _infer(self, frame: CameraFrame) -> tuple[TrailEstimate, float]:
        est = self.estimator(frame, frame.t)
        return est, est.latency_s

    def _oracle(self, truth: "_TruthSample") -> tuple[TrailEstimate, float]:
        return oracle_estimate(truth.t, truth.yaw_error, truth.lateral_offset, self.oracle_cfg), 0.0

    def _trailnet(self, t: float) -> None:
        if self.estimator is None:  # the oracle "sees" the ground truth of this instant
            truth = self.link.true_state()
            tp = self.trail.nearest(truth.position[:2])
            self.trailnet.offer(_TruthSample(t, wrap_angle(truth.yaw - tp.tangent_yaw), tp.lateral_offset))
        self._deliver(t)

    def _deliver(self, t: float) -> None:
        """Publish the estimates whose compute has finished by ``t``, each stamped with its frame's capture time."""
        for done, item, est in self.trailnet.poll(t):
            self.bus.publish("/trail/estimate", dataclasses.replace(est, t=item.t, frame_t=item.t,
                                                                    latency_s=done - item.t))
        if self.detector is not None:
            for done, item, det in self.detector.poll(t):
                self.bus.publish("/detections", dataclasses.replace(det, t=item.t, frame_t=item.t,
                                                                    latency_s=done - item.t))
                boxes = object_stop_boxes(det, self.pilot.config, self.link.last_state, self.pilot.turn_angle)
                if boxes and len(self.stop_candidates) < MAX_STOP_CANDIDATES:
                    best = max(boxes, key=lambda b: b.prob)
                    self.stop_candidates.append((round(done, 3), round(best.prob, 4), best.name))
        if self.odometer is not None:
            for done, item, out in self.odometer.poll(t):
                self._aware = out
                if self.odometry_outputs is not None:
                    self.odometry_outputs.append(out)
                if out.obstacles is not None:
                    self.bus.publish("/obstacles", out.obstacles)
                odometry_map = out.map_message(done)
                if odometry_map is not None:
                    self.bus.publish("/odometry", odometry_map)

    def _detector(self, t: float) -> None:
        """Hand the detector the newest frame (it takes it when free) and deliver what has finished."""
        frame = self._last_frame
        if frame is not None and frame.t > self._detector_offered_t:  # each frame once
            self._detector_offered_t = frame.t
            self.detector.offer(frame)
        self._deliver(t)

    def _safety(self, t: float) -> None:
        if self.pilot.mode not in ("navigate", "hover"):
            return
        truth = self.link.true_state()
        sit, tp = self.situation(t, truth)
        was_active = self.safety.active
        action = self.safety.update(truth, sit, altitude=self._altitude())
        if action is not None and not was_active:
            self._event(t, "override_start", reason=action.reason, lateral_m=round(sit.lateral_offset, 3))
        elif action is None and was_active:
            self._event(t, "override_end", duration_s=round(self.safety.overrides[-1].duration_s, 3))
        teleop = action.teleop if action is not None else self._disturbance(t, truth, tp)
        if teleop is not None:
            self._teleop_msg = teleop
            self.bus.publish("/teleop", teleop)

    def _disturbance(self, t: float, truth: VehicleState, tp) -> TeleopCommand | None:
        """The experimenter's injected rotation: for ``disturbance_duration_s`` the teleop sticks turn the vehicle
        at ``disturbance_rate_dps``, through the pilot's teleop precedence (so the network is overruled)."""
        cfg = self.cfg
        if self._disturb is None and self._pending_disturbances and tp.s >= self._pending_disturbances[0][0]:
            s_mark, side = self._pending_disturbances.pop(0)
            self._disturb = {"t0": t, "s": tp.s, "side": side, "yaw0": truth.yaw, "s_mark": s_mark}
            self._event(t, "disturbance_start", side=side, s=round(tp.s, 3))
        d = self._disturb
        if d is None:
            return None
        elapsed = t - d["t0"]
        if elapsed >= cfg.disturbance_duration_s - 1e-9:
            d["t1"] = t
            self.disturbance_log.append(d)
            self._disturb = None
            self._event(t, "disturbance_end", side=d["side"])
            return None
        sign = 1.0 if d["side"] == "left" else -1.0
        target = d["yaw0"] + sign * math.radians(cfg.disturbance_rate_dps) * (elapsed + 1.0 / cfg.pilot_hz)
        a = max(-math.pi / 3, min(math.pi / 3, wrap_angle(target - truth.yaw)))
        return TeleopCommand(t=t, linear=math.cos(a), angular=math.sin(a))

    def _pilot(self, t: float) -> None:
        self._deliver(t)
        sp = self.pilot_loop.tick(t, trail=self.bus.latest("/trail/estimate"), teleop=self._teleop_msg,
                                  detections=self.bus.latest("/detections"),
                                  obstacles=self.bus.latest("/obstacles"))
        self.bus.publish("/vehicle/state", self.link.last_state)
        self._teleop_msg = None
        if sp is not None:
            self.bus.publish("/pilot/setpoint", sp)
            self._note_object_stop(t, sp.reason)
            self._note_obstacle_stop(t, sp.reason)
        self._turn_deg = math.degrees(getattr(self.pilot, "turn_angle", math.nan))
        if self.nav_t0 is None and self.pilot.mode == "navigate":
            self.nav_t0 = t
            self._last_progress = (t, self._best_s)
            self._event(t, "navigate")

    def _note_object_stop(self, t: float, reason: str) -> None:
        """Events for the pilot's object stop: when it starts (with the boxes that caused it) and ends."""
        stop = reason if ("ahead (box" in reason or reason.startswith("object stop")) else ""
        if stop and not self._object_stop:
            det = self.bus.latest("/detections")
            ev = {"t": round(t, 4), "reason": stop, "boxes": box_summary(det) if det is not None else []}
            self.object_stops.append(ev)
            self._event(t, "object_stop", reason=stop, boxes=ev["boxes"])
        elif self._object_stop and not stop:
            self._event(t, "object_stop_end")
        self._object_stop = stop

    def _note_obstacle_stop(self, t: float, reason: str) -> None:
        """Events for the pilot's obstacle stop, with the distance it saw and the true one (for scoring only)."""
        stop = reason if reason.startswith("obstacle at") else ""
        if stop and not self._obstacle_stop:
            obs = self.bus.latest("/obstacles")
            truth = self.link.true_state()
            ev = {"t": round(t, 4), "reason": stop,
                  "seen_m": None if obs is None else round(float(obs.nearest_m), 3),
                  "true_m": round(float(self.link.obstacle_distance(truth)), 3),
                  "s": round(self._best_s, 3)}
            self.obstacle_stops.append(ev)
            self._event(t, "obstacle_stop", **{k: v for k, v in ev.items() if k != "t"})
        elif self._obstacle_stop and not stop:
            self._event(t, "obstacle_stop_end")
        self._obstacle_stop = stop

    def _recorder(self, t: float) -> None:
        truth = self.link.true_state()
        tp = self.trail.nearest(truth.position[:2])
        if self.nav_t0 is None:
            if t > 60.0:
                self._end(t, "did not take off within 60 s")
            return
        self._best_s = max(self._best_s, tp.s)
        self.trace.add(t, truth.position, truth.yaw, tp.s, tp.lateral_offset, wrap_angle(truth.yaw - tp.tangent_yaw),
                       self.safety.active, self._turn_deg)
        if self._best_s >= self._last_progress[1] + 1.0:
            self._last_progress = (t, self._best_s)
        held = self.cfg.end_after_object_stop_s
        if self._best_s >= self.s_goal:
            self._end(t, "reached the end of the trail")
        elif held is not None and self.object_stops and self._object_stop and \
                t - self.object_stops[-1]["t"] >= held - 1e-9:
            self._end(t, f"object stop held {held:g} s")
        elif self.cfg.end_after_obstacle_stop_s is not None and self.obstacle_stops and self._obstacle_stop and \
                t - self.obstacle_stops[-1]["t"] >= self.cfg.end_after_obstacle_stop_s - 1e-9:
            self._end(t, f"obstacle stop held {self.cfg.end_after_obstacle_stop_s:g} s")
        elif t - self.nav_t0 > self.max_time:
            self._end(t, f"time limit ({self.max_time:.0f} s)")
        elif t - self._last_progress[0] > self.cfg.stuck_s:
            self._end(t, f"no progress for {self.cfg.stuck_s:.0f} s")
        elif self.link.crashed(self.nav_t0):
            self._end(t, "crashed")
        elif self._obstacle_collisions():
            c = self._obstacle_collisions()[0]
            self._end(t, f"collision with {c.cls} {c.what}")
        if self.progress is not None and len(self.trace) % 10 == 0:
            self.progress(self._progress_info(t))

    def _video(self, t: float) -> None:
        if self.video is None or self._last_frame is None:
            return
        est = self.bus.latest("/trail/estimate")
        s = self._best_s - self.cfg.start_s
        lat = self.trace.rows[-1][6] if self.trace.rows else 0.0
        image = self._last_frame.image
        det = self.bus.latest("/detections")
        if det is not None and det.boxes and t - det.t <= 1.0:
            from ..deploy.detect_files import draw_detections
            from ..perception.detect import VOC_CLASSES

            image = draw_detections(image, detection_rows(det), VOC_CLASSES)
        aware = self._aware
        if aware is not None and aware.similarity is not None and t - aware.t <= 0.5:
            image = draw_depth(image, aware.odometry.pixels, aware.similarity.scale * aware.odometry.points_cam[:, 2])
        self.video.add(draw_overlay(image, est, turn_rad=math.radians(self._turn_deg)
                                    if math.isfinite(self._turn_deg) else None, overriding=self.safety.active,
                                    text=f"t {t:5.1f}s  {s:6.1f}/{self.distance:.0f} m  lat {lat:+.2f} m  "
                                         f"{self.pilot.mode}"))

    # ------------------------------------------------------------------ helpers
    def _altitude(self) -> float:
        alt = getattr(self.pilot, "altitude", None)
        return float(alt) if alt is not None else float(self.link.true_state().position[2])

    def _event(self, t: float, kind: str, **detail) -> None:
        ev = {"t": round(t, 4), "kind": kind, **detail}
        self.events.append(ev)
        self.bus.publish("/events", ev)

    def _obstacle_collisions(self) -> list:
        """What the drone hit during the flight (a tree, a person...): a real drone would be down."""
        t0 = self.nav_t0 if self.nav_t0 is not None else math.inf
        return [c for c in self.link.sim.collisions if c.t >= t0 and c.cls != "ground"]

    def _end(self, t: float, reason: str) -> None:
        if self.end_t is None:
            self.end_t, self.end_reason = t, reason

    def _progress_info(self, t: float) -> dict:
        t0 = self.nav_t0 if self.nav_t0 is not None else t
        return {"t": t, "distance_m": self._best_s - self.cfg.start_s, "goal_m": self.distance,
                "overrides": len(self.safety.overrides),
                "autonomy_pct": autonomy_pct(self.safety.overrides, t0, t),
                "mode": self.pilot.mode, "wall_s": time.perf_counter() - self._wall0}

    def tasks(self) -> list[Task]:
        c = self.cfg
        tasks = []
        if self.render:
            tasks.append(Task("camera", c.camera_hz, self._camera, priority=0))
        tasks.append(Task("trailnet", c.trailnet_hz, self._trailnet, priority=1))
        if self.detector is not None:
            tasks.append(Task("detector", c.detector_hz, self._detector, priority=1))
        if self.odometer is not None:  # offered each frame by the camera; this delivers what has finished
            tasks.append(Task("odometry", c.camera_hz, self._deliver, priority=1))
        tasks += [Task("safety", c.pilot_hz, self._safety, priority=2),
                  Task("pilot", c.pilot_hz, self._pilot, priority=3),
                  Task("recorder", c.pilot_hz, self._recorder, priority=4)]
        if self.actor is not None:
            tasks.append(Task("actor", c.pilot_hz, lambda t: self.actor.tick(t, self), priority=0))
        if self.video is not None:
            tasks.append(Task("video", c.video_fps, self._video, priority=5))
        return tasks

    # ------------------------------------------------------------------ the flight
    def run(self) -> dict:
        cfg = self.cfg
        # Ctrl-C / SIGTERM end the flight between ticks, its files whole: from before the first file is opened
        with graceful_stop() as stop:
            try:
                if self.out is not None:
                    if cfg.live:  # first: a taken port is one line, with no run folder begun
                        from .liveview import LiveView

                        self.live = LiveView(port=cfg.live_port)
                    start_run(self.out, "flight", {"flight": config_io.to_dict(cfg), **self.estimator_info},
                              seed=cfg.seed)
                    self.trace.stream(self.out / "trace.csv")
                    if cfg.mcap:
                        self.mcap = McapLog(self.out / "flight.mcap", image_every=cfg.mcap_image_every,
                                            live=self.live)
                        self.bus.subscribe(self.mcap.log)
                        self.mcap.log_path("/trail/centreline", 0.0, self.trail.points[::4])
                    if cfg.video and self.render:
                        self.video = OnboardVideo(self.out / "onboard.mp4", fps=cfg.video_fps, background=True)
                if self.render:
                    self.link.render(self.link.sim.t)  # build the renderer now: the real-time factor is the flight's
                self._wall0 = time.perf_counter()
                self._t_start = self.link.sim.t
                self.pilot.start()
                runner = Runner(self.tasks(), advance=self.link.advance, keep_latencies=True,
                                start_t=self.link.sim.t, realtime=cfg.realtime)
                stats = runner.run(stop=lambda: self.end_t is not None or stop.signal_number is not None)
            finally:
                self.trace.close_stream()
                for pool in (self._pool, self._detect_pool, self._odometry_pool):
                    if pool is not None:
                        pool.shutdown(wait=True)
                if self.mcap is not None:
                    self.mcap.close()
                if self.live is not None:
                    self.live.close()
                if self.video is not None:
                    self.video.close()
                # the renderer's GL context is freed here, in the thread that made it, not by a garbage
                # collection that may run in another thread (the video writer's, the inference pool's)
                sim_close = getattr(getattr(self.link, "sim", None), "close", None)
                if callable(sim_close):
                    sim_close()
        if stop.signal_number is not None and self.end_t is None:
            self._end(runner.t, f"interrupted ({stop.name})")
        t_end = self.end_t if self.end_t is not None else runner.t
        self.safety.finish(t_end)
        t0 = self.nav_t0 if self.nav_t0 is not None else t_end
        summary = summarize(self.trace, self.safety.overrides, t0, t_end, collisions=self.link.collision_count(t0),
                            realtime_factor=stats.realtime_factor, s_start=cfg.start_s)
        completed = self._best_s >= self.s_goal and not self._obstacle_collisions()
        summary.update({
            "end_reason": self.end_reason or stats.stopped_by, "completed": completed,
            # a pass: the whole distance, nothing hit, and nobody had to take over
            "passed": completed and summary["overrides"] == 0,
            "goal_m": self.distance, "trail": cfg.trail, **splits.describe(cfg.seed),
            "trail_width_m": round(float(np.mean(self.trail.widths)), 3), **self.estimator_info,
            "sim_time_s": round(t_end, 3), "wall_s": round(stats.wall_s, 3),
            "override_events": [o.to_dict() for o in self.safety.overrides],
            "modules": self._module_stats(stats),
            "collision_events": self.link.collisions(),
            "camera": f"{cfg.camera_width}x{cfg.camera_height}" if self.render else "off",
            "latency": {"trailnet": latency_rule(cfg),
                        **({"detector": cfg.latency.describe("detector")} if self.detector is not None else {}),
                        **({"odometry": cfg.latency.describe("odometry")} if self.odometer is not None else {})},
            **self.detector_info, "object_stops": self.object_stops,
            **({"object_stop_candidates": self.stop_candidates,
                "object_stop_min_prob": self.pilot.config.object_stop_min_prob,
                "object_stop_class_min_prob": self.pilot.config.object_stop_class_min_prob,
                "object_stop_lateral_m": cfg.object_stop_lateral_m} if self.detector is not None else {}),
            "odometry": self.awareness.stats() if self.awareness is not None else "off",
            "obstacle_stops": self.obstacle_stops,
            "oracle": self.oracle_inputs(),
            **({"live": self.live.summary()} if self.live is not None else {}),
            **REVISIONS,
        })
        self.summary = summary
        if self.out is not None:
            self.write_reports(summary)
        if stop.signal_number is not None:
            where = f"; {self.out} holds what was flown (summary.json, end_reason)" if self.out is not None else ""
            raise Interrupted(f"{stop.name}: the flight stopped at t = {t_end:.1f} s{where}", stop.signal_number)
        return summary

    def oracle_inputs(self) -> list[str]:
        """What this flight's modules got that a real drone would not have (empty: only its own sensors)."""
        out = []
        if self.estimator is None:
            out.append(f"trail estimate from ground truth ({self.cfg.backend} backend: no camera, no network)")
        out += list(getattr(self.link, "oracle_inputs", lambda: [])())
        return out

    def _module_stats(self, stats) -> dict:
        mods = stats.summary()["modules"]
        if "trailnet" in mods:
            m = mods["trailnet"]
            m.update(self.trailnet.stats())
            elapsed = (self.end_t if self.end_t is not None else self.link.sim.t) - self._t_start
            m["estimates_per_s"] = round(len(self.trailnet.delays_s) / elapsed, 3) if elapsed > 0 else 0.0
            if self.estimator is not None and self.trailnet.compute_s:
                ms = np.asarray(self.trailnet.compute_s) * 1e3
                m["inference_ms"] = {"mean": round(float(ms.mean()), 3),
                                     "p50": round(float(np.percentile(ms, 50)), 3),
                                     "p95": round(float(np.percentile(ms, 95)), 3)}
                m["pipelined"] = self._pool is not None
        for name, module in (("detector", self.detector), ("odometry", self.odometer)):
            if name not in mods or module is None:
                continue
            m = mods[name]
            m.update(module.stats())
            if module.compute_s:
                ms = np.asarray(module.compute_s) * 1e3
                m["inference_ms"] = {"mean": round(float(ms.mean()), 3),
                                     "p50": round(float(np.percentile(ms, 50)), 3),
                                     "p95": round(float(np.percentile(ms, 95)), 3)}
        return mods

    def write_reports(self, summary: dict) -> None:
        out = self.out
        write_json(out / "events.json", self.events)
        self.trace.save_csv(out / "trace.csv")
        n = summary["overrides"]
        title = (f"{self.cfg.trail} trail, seed {self.cfg.seed}: {summary['distance_m']:.0f} m, autonomy "
                 f"{summary['autonomy_pct']:.1f}%, {n} override{'' if n == 1 else 's'} "
                 f"({self.estimator_info.get('backend')})")
        try:
            plot_top_down(out / "topdown.png", self.trail.points, self.trail.widths, self.trace.arrays(),
                          title=title, trees=self.link.trees_xyr())
        finally:  # last: summary.json marks the folder's flight finished (a kill before it leaves a killed one)
            write_json(out / "summary.json", summary)


def fly(cfg: FlightConfig, out: str | Path | None = None, progress=None) -> dict:
    """Fly once in the simulator; with ``out``, write the run folder. Returns the summary."""
    return SimFlight(cfg, out, progress=progress).run()


@dataclass(frozen=True)
class _TruthSample:
    """What the ground-truth oracle "sees" at one instant (its stand-in for a camera frame)."""

    t: float
    yaw_error: float
    lateral_offset: float
