"""The flight's link to the simulator: world generation for a trail kind, the quadrotor behind the Vehicle
interface, and the ground truth the safety pilot and the reports need.

This is the one place that knows the simulator's API, so the rest of ``trailnav.flight`` stays generic.

Terrain following: over hills PX4 holds height above ground (MPC_ALT_MODE 1 with the Lidar-Lite, as the paper's
vehicle does). When the world has hills the link plays that autopilot role: the pilot sees and commands
heights relative to the take-off ground level, and the link shifts them by its estimate of the ground under the
vehicle, made only from the vehicle's own sensors (``trailnav.sim.rangefinder``): the odometry's height minus the
downward range finder's reading along the tilted beam, held while the sensor has no return. Ground truth serves
the safety pilot, the scoring and the set-up before the flight, never the control.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import BadInputError
from ..messages import CameraFrame, Setpoint, VehicleState


def make_world(seed: int, trail: str, length_m: float, *, width_m: float | None = None,
               overrides: dict | None = None):
    """A held-out world for a flight: straight, a zigzag with the paper's turn density (6 turns in 250 m), or
    the long one (1 km-class zigzag over hills)."""
    from ..sim.world import WorldConfig, generate_world

    if trail == "straight":
        cfg = WorldConfig.preset("straight", length_m=length_m)
    elif trail == "zigzag":
        cfg = WorldConfig.preset("paper250", length_m=length_m, turns=max(1, round(6 * length_m / 250.0)))
    elif trail == "long":
        cfg = WorldConfig.preset("hilly1km", length_m=length_m, trail_kind="zigzag",
                                 turns=max(1, round(12 * length_m / 1000.0)))
    else:
        raise BadInputError(f"unknown trail kind {trail!r}")
    if width_m is not None:
        cfg = dataclasses.replace(cfg, width_min_m=width_m, width_max_m=width_m)
    if overrides:
        cfg = dataclasses.replace(cfg, **overrides)
    return generate_world(int(seed), cfg.validate())


def make_pilot(cfg, climb_m: float | None = None, camera=None, detector=None):
    """The pilot of a simulated flight; ``camera`` (a ``sim.camera.CameraConfig``) tells it the forward camera's
    field of view and tilt; ``detector`` (weights path) its stop thresholds where ``cfg`` leaves them unset."""
    from .detection import with_detector_thresholds
    from ..control.pilot import DEFAULT_STOP_LATERAL_M, Pilot, PilotConfig
    from ..control.steering import SteeringConfig

    steering = SteeringConfig(beta1_deg=cfg.beta1_deg, beta2_deg=cfg.beta2_deg,
                              waypoint_distance_m=cfg.waypoint_distance_m, use_lateral=cfg.beta2_deg > 0)
    return Pilot(with_detector_thresholds(PilotConfig(rate_hz=cfg.pilot_hz, steering=steering,
                             takeoff_altitude_m=cfg.altitude_m if climb_m is None else climb_m,
                             object_stop_latch=getattr(cfg, "object_stop_latch", True),
                             object_stop_centre_fraction=getattr(cfg, "object_stop_centre_fraction", 1.0),
                             object_stop_lateral_m=getattr(cfg, "object_stop_lateral_m", DEFAULT_STOP_LATERAL_M),
                             object_stop_min_prob=getattr(cfg, "object_stop_min_prob", None),
                             object_stop_class_min_prob=getattr(cfg, "object_stop_class_min_prob", None),
                             camera_hfov_deg=None if camera is None else camera.hfov_deg,
                             camera_pitch_deg=None if camera is None else camera.pitch_deg), detector))


class SimLink:
    """The quadrotor in the world, stepped by the runner in simulated time."""

    def __init__(self, world, *, seed: int, camera_size: tuple[int, int] = (320, 180), with_camera: bool = True,
                 terrain_following: bool | None = None, px4: dict | None = None,
                 timestep_s: float | None = None, rangefinder=None) -> None:
        """``rangefinder``: a ``trailnav.sim.rangefinder.RangeFinderConfig`` or a dict of its fields (default: the
        Lidar Lite V3-like defaults)."""
        from ..sim.camera import CameraConfig
        from ..sim.controller import ControllerConfig
        from ..sim.quadrotor import QuadrotorConfig, QuadrotorSim

        self.world = world
        w, h = camera_size
        try:
            qcfg = QuadrotorConfig(controller=ControllerConfig(**(px4 or {})))
            if timestep_s is not None:
                qcfg = dataclasses.replace(qcfg, timestep_s=float(timestep_s))
        except TypeError as e:
            raise BadInputError(f"unknown simulated PX4 parameter: {e}") from None
        self.sim = QuadrotorSim(world=world, config=qcfg, seed=seed, camera=CameraConfig(width=int(w), height=int(h)))
        self.with_camera = with_camera
        hills = float(getattr(world.config, "hill_amplitude_m", 0.0) or 0.0)
        self.terrain_following = hills > 0 if terrain_following is None else terrain_following
        self.rangefinder_config = _rangefinder_config(rangefinder)
        self._ground0 = 0.0
        self.terrain = None  # the ground estimate under the vehicle (trailnav.sim.rangefinder.TerrainEstimate)
        self.last_state: VehicleState | None = None  # the last state handed to the pilot
        self.last_odometry: VehicleState | None = None  # the same before terrain following re-bases its height
        self._timestep = float(self.sim.cfg.timestep_s)
        self._obstacles = None
        self._tree_cache = None
        self.vehicle_radius = float(self.sim.cfg.arm_m) + 0.12  # arms plus propeller

    # ------------------------------------------------------------------ vehicle (the Vehicle interface)
    def reset(self, position, yaw: float) -> None:
        from ..sim.rangefinder import TerrainEstimate
        from ..vehicles.sim import SimulatedVehicle

        p = np.asarray(position, dtype=np.float64).copy()
        self.sim.reset(p, yaw)
        # PX4's commander rules (offboard stream, arming, failsafes) and the downward range finder
        self.vehicle = SimulatedVehicle(self.sim, rangefinder=self.rangefinder_config)
        # The take-off point's ground is where the pilot's heights count from (set up before the flight, as the
        # operator places the vehicle); the autopilot starts its ground estimate there.
        self._ground0 = self.sim.ground_height(p[0], p[1])
        self.terrain = TerrainEstimate(self._ground0, self.rangefinder_config.mount_m)

    def settle(self, seconds: float) -> None:
        """Step the disarmed vehicle so it rests on the ground before the flight starts."""
        self.vehicle.step(seconds)

    def height_above_ground(self) -> float:
        p = self.sim.true_state().position
        return float(p[2] - self.sim.ground_height(p[0], p[1]))

    def advance(self, t: float) -> None:
        """Move the physics to run-clock time ``t`` (whole physics steps; never backwards)."""
        dt = t - self.sim.t
        if dt >= 0.5 * self._timestep:
            self.vehicle.step(dt)

    def _terrain_offset(self) -> float:
        """How far the estimated ground under the vehicle is above the take-off ground (0 without terrain
        following)."""
        return self.terrain.ground_z - self._ground0 if self.terrain_following else 0.0

    def _as_pilot_sees(self, s: VehicleState) -> VehicleState:
        if not self.terrain_following:
            return s
        self.terrain.update(s.position, s.attitude, s.range_m)
        p = s.position.copy()
        p[2] -= self._terrain_offset()
        return dataclasses.replace(s, position=p)

    def state(self) -> VehicleState:
        """What the pilot gets: the noisy odometry (PX4FLOW + EKF role) with PX4's mode and arming state and the
        range finder's reading; with terrain following, heights above the take-off ground as the autopilot
        estimates the ground under the vehicle (the estimate is renewed here, from this state)."""
        self.last_odometry = self.vehicle.state()  # the estimator's own frame, for the visual odometry's scale
        self.last_state = self._as_pilot_sees(self.last_odometry)
        return self.last_state

    def sensor_stats(self) -> dict:
        """The range finder's in-flight counters (readings, dropouts, out of range, longest gap without a return)
        and how often the ground estimate was held for want of a reading; for the flight's summary."""
        out = {"terrain_following": bool(self.terrain_following)}
        rf = getattr(getattr(self, "vehicle", None), "rangefinder", None)
        if rf is not None:
            out.update(rf.stats())
        if self.terrain is not None and self.terrain_following:
            out.update(estimate_updates=self.terrain.updates, estimate_held=self.terrain.held)
        return out

    def oracle_inputs(self) -> list[str]:
        """What the flight loop gets from ground truth through this link rather than from the vehicle's sensors
        (empty: terrain following uses the range finder, the pilot the odometry)."""
        v = getattr(self, "vehicle", None)
        return ["vehicle state is the true pose (odometry off)"] if v is not None and not v.odometry else []

    def true_state(self) -> VehicleState:
        return self.sim.true_state()

    def send(self, sp: Setpoint | None) -> None:
        if sp is None:
            return
        if self.terrain_following:  # the setpoint's height is above the ground under the vehicle, as PX4 holds it
            p = np.asarray(sp.position, dtype=np.float64).copy()
            p[2] += self._terrain_offset()
            sp = dataclasses.replace(sp, position=p)
        self.vehicle.send(sp)

    def arm(self):
        return self.vehicle.arm()

    def set_offboard(self):
        return self.vehicle.set_offboard()

    def land(self):
        return self.vehicle.land()

    # ------------------------------------------------------------------ camera and ground truth
    def render(self, t: float) -> CameraFrame:
        frame = self.sim.render_camera()
        return dataclasses.replace(frame, t=t) if abs(frame.t - t) > 1e-9 else frame

    def move_object(self, obj, xy) -> None:
        """Move a world object (``QuadrotorSim.move_object``); the obstacle ground truth follows it."""
        self.sim.move_object(obj, xy)
        self._obstacles = None

    def _obstacle_axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the vehicle can hit at flight height: trunks, people, animals, vehicles, obstacles (low rocks and
        undergrowth it flies over are left out), each as an axis (N x 3 point on it, N x 2 horizontal drift per
        metre of height; ``trailnav.sim.world.trunk_axis``: trunks lean) and a radius."""
        if self._obstacles is None:
            objs, pts, drift = self.world.obstacle_axes(("tree", "obstacle", "person", "animal", "vehicle"))
            self._obstacles = (pts, drift, np.array([_trunk_radius(o) for o in objs], dtype=np.float64))
        return self._obstacles

    def _obstacle_discs(self, z: float) -> tuple[np.ndarray, np.ndarray]:
        """(N x 2 centres, N radii) of the obstacles' cross-sections at height ``z`` (ENU)."""
        pts, drift, r = self._obstacle_axes()
        return pts[:, :2] + drift * (float(z) - pts[:, 2:3]), r

    def obstacle_distance(self, state: VehicleState) -> float:
        """Distance from the vehicle centre to the nearest obstacle surface at flight height."""
        return self.nearest_obstacle(state)[0]

    def nearest_obstacle(self, state: VehicleState) -> tuple[float, float | None]:
        """(distance to the nearest obstacle surface, ENU heading from the vehicle to it; None if none)."""
        xy, r = self._obstacle_discs(state.position[2])
        if not len(r):
            return math.inf, None
        rel = xy - np.asarray(state.position[:2], dtype=np.float64)
        d = np.hypot(rel[:, 0], rel[:, 1]) - r
        i = int(np.argmin(d))
        return float(d[i]), math.atan2(rel[i, 1], rel[i, 0])

    def _first_hit(self, position, v: np.ndarray, horizon_s: float) -> float:
        """Time until a disc of ``vehicle_radius`` at ``position`` moving at ``v`` (2D) touches an obstacle trunk;
        inf if nothing within ``horizon_s``. Touching an obstacle counts only while moving towards it."""
        xy, r = self._obstacle_discs(position[2])
        speed2 = float(v @ v)
        if not len(r) or speed2 < 1e-6:
            return math.inf
        rel = xy - np.asarray(position[:2], dtype=np.float64)
        near = np.hypot(rel[:, 0], rel[:, 1]) < math.sqrt(speed2) * horizon_s + r + self.vehicle_radius
        if not near.any():
            return math.inf
        rel, rad = rel[near], r[near] + self.vehicle_radius
        # |rel - v t| = rad  ->  speed2 t^2 - 2 (rel.v) t + |rel|^2 - rad^2 = 0; first root
        b = rel @ v
        c = np.einsum("ij,ij->i", rel, rel) - rad ** 2
        disc = b * b - speed2 * c
        t_hit = np.full(len(b), math.inf)
        ok = disc >= 0
        t_hit[ok] = (b[ok] - np.sqrt(disc[ok])) / speed2
        t_hit[(c <= 0) & (b > 0)] = 0.0  # touching and moving further in
        t_hit[(c <= 0) & (b <= 0)] = math.inf  # touching but moving away
        t_hit[t_hit < 0] = math.inf
        t = float(t_hit.min())
        return t if t <= horizon_s else math.inf

    def time_to_collision(self, state: VehicleState, horizon_s: float = 3.0) -> float:
        """Seconds until the vehicle would touch an obstacle flying on at its current horizontal velocity."""
        return self._first_hit(state.position, np.asarray(state.velocity[:2], dtype=np.float64), horizon_s)

    def clearance(self, position, heading: float, max_m: float = 3.0) -> float:
        """Free distance (m) for the vehicle flying from ``position`` along ``heading`` (ENU yaw)."""
        return min(max_m, self._first_hit(position, np.array([math.cos(heading), math.sin(heading)]), max_m))

    def trees_xyr(self) -> np.ndarray:
        if self._tree_cache is None:
            trees = [o for o in self.world.objects if o.cls == "tree"]
            self._tree_cache = np.array([[o.position[0], o.position[1], _trunk_radius(o)] for o in trees]) \
                if trees else np.zeros((0, 3))
        return self._tree_cache

    def collision_count(self, since_t: float = -math.inf) -> int:
        return sum(c.t >= since_t for c in self.sim.collisions)

    def collisions(self) -> list[dict]:
        return [{"t": round(c.t, 3), "what": c.what, "class": c.cls, "speed_mps": round(c.speed, 2)}
                for c in self.sim.collisions]

    def crashed(self, since_t: float) -> bool:
        """Hit the ground, or resting on it while armed, after ``since_t`` (the flight cannot go on)."""
        return any(c.cls == "ground" and c.t >= since_t for c in self.sim.collisions) or \
            (self.sim.armed and self.sim.landed)


def _rangefinder_config(value):
    from ..sim.rangefinder import RangeFinderConfig

    if value is None or isinstance(value, RangeFinderConfig):
        return (value or RangeFinderConfig()).validate()
    if isinstance(value, dict):
        try:
            return RangeFinderConfig(**value).validate()
        except TypeError as e:
            raise BadInputError(f"unknown range finder setting: {e}") from None
    raise BadInputError(f"rangefinder must be a RangeFinderConfig or a dict, got {type(value).__name__}")


def _trunk_radius(obj) -> float:
    """The radius that matters at flight height: the widest vertical primitive's radius (a tree's trunk), else
    the object's horizontal extent."""
    best = 0.0
    for p in getattr(obj, "prims", []):
        if p.kind in ("cylinder", "capsule") and len(p.size) >= 1:
            best = max(best, float(p.size[0]))
    return best if best > 0 else float(obj.radius)
