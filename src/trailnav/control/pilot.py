"""The pilot: a 20 Hz state machine with fixed command precedence (redtail px4_controller, spec 5.3-5.9).

Modes: idle -> arming (offboard + arm) -> takeoff -> navigate <-> hover -> land -> landed.

Each ``step`` in navigate/hover picks one command, in this order:
  1. teleoperation (any non-zero stick, or LB/RB debug turns; A/B switch the network on/off),
  2. object stop: a detected person/animal whose box is taller than a set fraction of the frame -> hover
     (latched until A is pressed again, as redtail; configurable),
  3. obstacle stop: an obstacle in the flight corridor closer than a set distance -> hover (with hysteresis),
  4. TrailNet steering (the turn angle of ``steering``), once per new estimate: a step without a new estimate
     leaves the setpoint where it is (redtail spec 5.5 step 4c), so the vehicle flies on to the last waypoint.
Stale or broken input is a fault with a stated reason (``pilot.fault``) and makes the vehicle hover: no trail
estimate for over 0.5 s, no (or an old) vehicle state, a NaN in any input.

The pilot only computes setpoints. What it needs from the autopilot (OFFBOARD, arming, landing) it states in
``pilot.request``; ``trailnav.control.loop.PilotLoop`` forwards that to a Vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import BadInputError
from ..messages import Detections, Obstacles, Setpoint, TeleopCommand, TrailEstimate, VehicleState
from ..perception.detect import STOP_CLASSES, check_class_thresholds
from ..perception.object_position import distance_ahead_m, lateral_offset_m, level_camera_rotation
from ..perception.odometry import pinhole_K
from .frames import quat_to_matrix, wrap_angle
from .steering import AngleFilter, SteeringConfig, body_command, turn_angle, waypoint_from_command

IDLE, ARMING, TAKEOFF, NAVIGATE, HOVER, LAND, LANDED = "idle", "arming", "takeoff", "navigate", "hover", "land", \
    "landed"
OFFBOARD = "OFFBOARD"

# redtail's LB / RB debug buttons simulate these network outputs (spec 5.8)
DEBUG_LEFT_PROBS = (0.0, 0.0, 1.0, 0.0, 1.0, 0.0)
DEBUG_RIGHT_PROBS = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)

# VOC / COCO-style names of people and animals (the paper stops for "people, cars, animals").
REDTAIL_STOP_MIN_PROB = 0.2  # redtail's detection threshold: a box this probable stops the drone
DEFAULT_STOP_CLASSES = STOP_CLASSES  # the detector's stop classes, by the names its decoder gives
# Only objects within 2 m of the heading stop the drone (chosen on validation flights: docs/flight.md); None is
# redtail's rule, any box, which also stops for people beside the trail.
DEFAULT_STOP_LATERAL_M = 2.0
# People 3.5 m beside the trail leave the camera's view 5.8 m ahead or farther (validation flights): 4 m stops for
# anything close without stopping for them.
DEFAULT_STOP_NEAR_M = 4.0
# Beyond 7 m ahead only objects within 1 m count: a person 3.5 m beside the trail, met on a straight stretch just
# before a corner, reads 1.5 m off the heading 9.5 m ahead, while one on the trail reads within 1 m there
# (validation flights: docs/flight.md); nearer, where a stop is due, the 2 m limit holds.
DEFAULT_STOP_FAR_M = 7.0
DEFAULT_STOP_FAR_LATERAL_M = 1.0


@dataclass(frozen=True)
class PilotConfig:
    rate_hz: float = 20.0  # redtail spin_rate
    control_mode: str = OFFBOARD  # the autopilot mode the pilot flies in (redtail: OFFBOARD; APM rover RC: MANUAL)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    takeoff_altitude_m: float = 1.5  # climb above the start point (redtail altitude_gain in the drone launches)
    position_tolerance_m: float = 0.3  # takeoff is done within this 3D distance (redtail)
    arm_timeout_s: float = 30.0  # redtail wait_for_arming_sec
    # redtail starts with the network off and waits for the A button; simulated flights start with it on
    # (`trailnav fly --connect` passes False unless --auto-start)
    dnn_enabled_at_start: bool = True
    # A step without a new trail estimate: False keeps the setpoint (redtail); True re-plans the waypoint
    # 2 m ahead of the current position with the last turn angle, every step (a carrot that never runs out)
    replan_without_new_estimate: bool = False
    # stale input
    trail_timeout_s: float = 0.5
    state_timeout_s: float = 0.5
    # teleop (redtail constants)
    joy_altitude_step_m: float = 0.03
    joy_yaw_gain: float = 0.3
    yaw_lookahead_m: float = 10.0
    # object stop (spec 5.9, with configurable classes; 0.25 = redtail's effective h/180 > 0.5 on a 360 px frame)
    object_stop: bool = True
    object_stop_classes: tuple[str, ...] = DEFAULT_STOP_CLASSES
    object_stop_min_prob: float | None = None  # None: as the detector's weights say ("stop"), else redtail's 0.2
    # per class (VOC names, {"dog": 0.35}): the threshold for that class instead of object_stop_min_prob (a
    # detector less sure of animals than of people); None: as the detector's weights say, else none
    object_stop_class_min_prob: dict | None = None
    object_stop_height_fraction: float = 0.25
    object_stop_latch: bool = True  # redtail: the network stays off until A is pressed
    # only boxes whose centre lies in the middle this share of the frame's width stop the drone (1.0: any box,
    # redtail's rule, which also stops for a person standing beside the trail once the drone is near)
    object_stop_centre_fraction: float = 1.0
    # only objects standing within this many metres of the drone's heading (perception.object_position: from
    # the box with the class's typical height and, given the camera model below and a range-finder reading, the
    # box's feet on the ground plane) stop the drone; None: any (redtail's rule, which also stops for a person
    # standing beside the trail once the drone is near)
    object_stop_lateral_m: float | None = DEFAULT_STOP_LATERAL_M
    # ... but an object estimated this near ahead (perception.object_position.distance_ahead_m) stops the drone
    # wherever it stands in the frame: a turn can bring it into the path before the drone can stop
    object_stop_near_m: float = DEFAULT_STOP_NEAR_M
    # ... and one estimated farther ahead than object_stop_far_m must stand within object_stop_far_lateral_m
    # (needs the camera model below for its distance; None: the one limit at every distance)
    object_stop_far_m: float | None = DEFAULT_STOP_FAR_M
    object_stop_far_lateral_m: float = DEFAULT_STOP_FAR_LATERAL_M
    # an unlatched stop ends only after this long without a box to stop for (no stop-go-stop while a box's
    # probability hovers about the threshold)
    object_stop_release_s: float = 1.0
    # the forward camera (horizontal field of view, tilt below the body's x axis), for where a box stands on the
    # ground; None: unknown (the lateral limit then uses the class height alone)
    camera_hfov_deg: float | None = None
    camera_pitch_deg: float | None = None
    detections_max_age_s: float = 2.0  # the detector runs at ~1 Hz
    # obstacle stop
    obstacle_stop: bool = True
    obstacle_stop_m: float = 1.5
    obstacle_resume_m: float = 2.0
    # a stop ends only once the corridor has read clear (beyond obstacle_resume_m) for this long: the odometry's
    # points on an obstacle come and go from frame to frame, and a stop that ended on the first frame without
    # them flew the drone on into the obstacle (docs/odometry.md)
    obstacle_release_s: float = 1.0
    obstacles_max_age_s: float = 1.0
    # an obstacle stop latches, as the object stop does: the drone hovers until A is pressed. A hovering monocular
    # odometry cannot tell whether the obstacle is still there (no motion, no parallax: its points on it fade and
    # its track is lost), and a stop that ended on its "clear" flew the drone on into the obstacle
    # (docs/odometry.md). False: the stop ends once the corridor has read clear for obstacle_release_s, and holds
    # while the corridor is unknown (no or stale obstacles: unknown is not clear)
    obstacle_stop_latch: bool = True
    # landing
    land_descent_mps: float = 0.5
    # After a link loss PX4's failsafe owns the vehicle (it holds position or returns). True: ask for OFFBOARD
    # again once the link is back, while the failsafe holds position in AUTO.LOITER (never after an operator's
    # switch to another mode, which is not preceded by a link loss).
    reclaim_offboard_after_link_loss: bool = False
    reclaim_window_s: float = 60.0
    offboard_warmup_s: float = 1.0  # stream setpoints this long before the first OFFBOARD request

    def __post_init__(self):
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError("rate_hz must be > 0")
        # A negative or NaN climb target would send the vehicle into the ground (0: rovers, no climb).
        if not (math.isfinite(self.takeoff_altitude_m) and 0.0 <= self.takeoff_altitude_m <= MAX_ALTITUDE_M):
            raise ValueError(f"takeoff_altitude_m must be between 0 and {MAX_ALTITUDE_M:g} m, "
                             f"got {self.takeoff_altitude_m}")
        if self.obstacle_resume_m < self.obstacle_stop_m:
            raise ValueError("obstacle_resume_m must be >= obstacle_stop_m")
        if not (math.isfinite(self.obstacle_release_s) and self.obstacle_release_s >= 0):
            raise ValueError("obstacle_release_s must be >= 0")
        if not (math.isfinite(self.object_stop_near_m) and self.object_stop_near_m >= 0):
            raise ValueError("object_stop_near_m must be >= 0")
        if self.object_stop_far_m is not None and not (math.isfinite(self.object_stop_far_m)
                                                       and self.object_stop_far_m >= 0):
            raise ValueError("object_stop_far_m must be >= 0 (or null)")
        if not (math.isfinite(self.object_stop_far_lateral_m) and self.object_stop_far_lateral_m >= 0):
            raise ValueError("object_stop_far_lateral_m must be >= 0")
        if not (math.isfinite(self.object_stop_release_s) and self.object_stop_release_s >= 0):
            raise ValueError("object_stop_release_s must be >= 0")
        if self.object_stop_class_min_prob is not None:
            try:
                check_class_thresholds(self.object_stop_class_min_prob)
            except BadInputError as e:
                raise ValueError(str(e)) from None
        if self.camera_hfov_deg is not None and not (math.isfinite(self.camera_hfov_deg)
                                                     and 20 <= self.camera_hfov_deg <= 160):
            raise ValueError(f"camera_hfov_deg must be between 20 and 160, got {self.camera_hfov_deg}")
        if self.camera_pitch_deg is not None and not (math.isfinite(self.camera_pitch_deg)
                                                      and -90 < self.camera_pitch_deg < 90):
            raise ValueError(f"camera_pitch_deg must be between -90 and 90, got {self.camera_pitch_deg}")


MAX_ALTITUDE_M = 30.0  # a trail follower flies below the canopy; more is a typo, not a plan
MIN_FLIGHT_ALTITUDE_M = 0.3  # a drone's climb: lower and the ground effect and the undergrowth are in the way


def check_flight_altitude(altitude_m: float, where: str, name: str = "--altitude") -> None:
    """--altitude for a drone, one line if out of range (a rover's 0 m climb is PilotConfig's business)."""
    if not (math.isfinite(altitude_m) and MIN_FLIGHT_ALTITUDE_M <= altitude_m <= MAX_ALTITUDE_M):
        raise BadInputError(f"{name} must be between {MIN_FLIGHT_ALTITUDE_M:g} and {MAX_ALTITUDE_M:g} m "
                            f"{where}, got {altitude_m}")


def _finite(*arrays) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(a, dtype=np.float64)))) for a in arrays)


def object_stop_boxes(det: Detections, cfg: "PilotConfig", state: VehicleState | None = None,
                      steer_rad: float = 0.0) -> list:
    """The boxes the object stop looks at, whatever their probability: a stop class, taller than
    ``object_stop_height_fraction`` of the frame, centred within ``object_stop_centre_fraction`` of its width
    and, with ``object_stop_lateral_m``, standing within that many metres of both the drone's heading and the
    line it is steering along (the heading turned by ``steer_rad``, CCW: the pilot's filtered turn angle; a class
    without a typical height always counts: unknown is not clear of the path). ``state`` (attitude, range
    finder) lets the lateral limit place a box's feet on the ground."""
    if det.image_height <= 0:
        return []
    half_band = cfg.object_stop_centre_fraction / 2
    out = []
    for b in det.boxes:
        centre = (b.x + b.w / 2) / det.image_width if det.image_width > 0 else 0.5
        if b.name in cfg.object_stop_classes and b.h / det.image_height > cfg.object_stop_height_fraction \
                and abs(centre - 0.5) <= half_band:
            out.append(b)
    if not out or cfg.object_stop_lateral_m is None:
        return out
    ground = _ground_model(det, cfg, state)  # only when a box needs placing: this runs every pilot step
    return [b for b in out if _in_path(b, det, cfg, ground, steer_rad)]


def _ground_model(det: Detections, cfg: "PilotConfig", state: VehicleState | None):
    """(K, camera rotation in the heading frame, camera height above the ground) or None when unknown."""
    if cfg.camera_hfov_deg is None or cfg.camera_pitch_deg is None or state is None or state.range_m is None \
            or det.image_width <= 0:
        return None
    # the beam points along the body's -z: its vertical share turns the slant range into height
    cos_tilt = float(quat_to_matrix(state.attitude)[2, 2])
    if not cos_tilt > 0.5:
        return None
    R_level = level_camera_rotation(state.attitude, math.radians(cfg.camera_pitch_deg))
    return pinhole_K(det.image_width, det.image_height, cfg.camera_hfov_deg), R_level, float(state.range_m) * cos_tilt


def _in_path(box, det: Detections, cfg: "PilotConfig", ground, steer_rad: float = 0.0) -> bool:
    """Within the lateral limit of both the heading and the line the drone is turning onto, or near enough
    ahead to stop for anyway. Both: at a zigzag corner the heading can point at a person beside the trail while
    the path bends away from them; on a straight trail the turn angle swings by 10 degrees either way (1.7 m at
    10 m), and a swing alone must not bring a person beside the trail into the path."""
    if ground:
        K, placed = ground[0], ground[1:]
    elif cfg.camera_hfov_deg is not None and det.image_width > 0:
        K, placed = pinhole_K(det.image_width, det.image_height, cfg.camera_hfov_deg), ()
    else:
        K, placed = None, ()
    lines = (0.0, steer_rad) if steer_rad else (0.0,)
    offsets = [lateral_offset_m(box, det.image_width, K, *(placed or (None, None)), steer_rad=s) for s in lines]
    known = [o for o in offsets if o is not None]
    if not known:
        return True
    ahead = None if K is None else distance_ahead_m(box, K, *placed)
    limit = cfg.object_stop_lateral_m
    if cfg.object_stop_far_m is not None and ahead is not None and ahead > cfg.object_stop_far_m:
        limit = min(limit, cfg.object_stop_far_lateral_m)
    if max(abs(o) for o in known) <= limit:
        return True
    return ahead is not None and ahead <= cfg.object_stop_near_m


class Pilot:
    def __init__(self, config: PilotConfig | None = None):
        self.config = config or PilotConfig()
        self.mode = IDLE
        self.fault: str | None = None  # stale/broken input, the reason in words
        self.reason = ""  # why the current setpoint is what it is (stop, fault, teleop...)
        self.request: str | None = None  # what the autopilot must do now: "offboard", "arm", "land" or None
        self.dnn_enabled = self.config.dnn_enabled_at_start
        self.filter = AngleFilter(self.config.steering.filter_innov_coeff)
        self.turn_angle = 0.0  # last filtered turn angle (rad)
        self.altitude: float | None = None  # held altitude (ENU z) while navigating
        self.counters = {"dnn_commands": 0, "joy_commands": 0, "steps": 0}
        # the body command (linear, angular) in force after this step, and whether this step gave a new one
        # (redtail has_command: a new teleop message or a new trail estimate); the rover RC drive (spec 5.10)
        # sends it instead of the setpoint. Between estimates the last trail command stays in force with
        # has_command False; while hovering or stopped it is (0, 0).
        self.command: tuple[float, float] = (0.0, 0.0)
        self.has_command = False
        self._previous_command: tuple[float, float] = (0.0, 0.0)
        self._trail_bad: str | None = None  # why the estimate last taken could not be used
        self._goto_pos: np.ndarray | None = None
        self._goto_yaw = 0.0
        self._moving = False
        self._state: VehicleState | None = None  # last good vehicle state
        self._trail: TrailEstimate | None = None
        self._trail_t_used: float | None = None
        self._teleop_t: float | None = None
        self._detections: Detections | None = None
        self._obstacles: Obstacles | None = None
        self._object_latched = False
        self._object_seen: tuple[float, str] | None = None  # (last time a box stopped the drone, why)
        self._obstacle_hold = False
        self._obstacle_clear_since: float | None = None
        self._obstacle_reason = ""
        self._obstacle_seen_m = math.inf
        self._arming_since: float | None = None
        self._takeoff_target: np.ndarray | None = None
        self._land_xy: np.ndarray | None = None
        self._link_lost_at: float | None = None

    # ------------------------------------------------------------------ commands from the operator / runner
    def start(self) -> None:
        """Begin the flight: stream setpoints, then ask for OFFBOARD and arming, then take off."""
        if self.mode in (IDLE, LANDED):
            self.mode = ARMING
            self._arming_since = None

    def land(self) -> None:
        if self.mode not in (IDLE, LANDED):
            self.mode = LAND
            self._land_xy = None

    @property
    def ai_score(self) -> float:
        """redtail's autonomy measure: dnn / (dnn + joystick) commands."""
        d, j = self.counters["dnn_commands"], self.counters["joy_commands"]
        return d / (d + j) if d + j else 0.0

    # ------------------------------------------------------------------ one 20 Hz iteration
    def step(self, t: float, state: VehicleState | None, trail: TrailEstimate | None = None,
             detections: Detections | None = None, obstacles: Obstacles | None = None,
             teleop: TeleopCommand | None = None) -> Setpoint | None:
        """One loop iteration. Returns the setpoint to send (None only before any vehicle state was ever seen)."""
        self.counters["steps"] += 1
        self._previous_command = self.command  # still in force if this step gives none
        self.command, self.has_command = (0.0, 0.0), False
        self.fault = None
        self.reason = ""
        self.request = None
        faults: list[str] = []

        state = self._check_state(t, state, faults)
        if trail is not None and not (len(trail.vo) == 3 and len(trail.lo) == 3):
            faults.append("malformed trail estimate (needs two 3-way heads)")  # redtail ignores wrong dims
            trail = None
        trail = self._take(trail, lambda m: m.is_finite(), "trail estimate", faults)
        if trail is not None and (self._trail is None or trail.t >= self._trail.t):
            self._trail = trail
        detections = self._take(detections, lambda m: all(_finite([b.prob, b.x, b.y, b.w, b.h])
                                                          for b in m.boxes), "detections", faults)
        if detections is not None:
            self._detections = detections
        obstacles = self._take(obstacles, lambda m: not math.isnan(m.nearest_m), "obstacles", faults)
        if obstacles is not None:
            self._obstacles = obstacles
        teleop = self._take(teleop, lambda m: _finite([m.linear, m.angular, m.altitude, m.yaw]), "teleop",
                            faults)
        if teleop is not None and self._teleop_t is not None and teleop.t <= self._teleop_t:
            teleop = None  # one command per message
        if teleop is not None:
            self._teleop_t = teleop.t
            self._network_buttons(teleop)

        if state is None:  # nothing trustworthy about where we are now
            self.fault = faults[0]
            if self._state is None:
                return None
            if self._goto_pos is None or (self.mode == NAVIGATE and self._moving):
                # stop at the last known position rather than fly on to a carrot planned 2 m ahead
                self._hover_here(self._state)
            if self.mode == NAVIGATE:
                self.mode = HOVER
                self._moving = False
            return self._setpoint(t, "hover", self.fault)

        handler = {IDLE: self._idle, ARMING: self._arming, TAKEOFF: self._takeoff, NAVIGATE: self._navigate,
                   HOVER: self._navigate, LAND: self._land, LANDED: self._idle}[self.mode]
        return handler(t, state, teleop, faults)

    # ------------------------------------------------------------------ input checks
    def _check_state(self, t, state, faults) -> VehicleState | None:
        if state is None:
            faults.append("no vehicle state")
        elif not _finite(state.position, state.velocity, state.attitude, [state.t]):
            faults.append("NaN in vehicle state")
        elif not state.connected:
            faults.append("vehicle link lost")
            if self.mode in (TAKEOFF, NAVIGATE, HOVER):
                self._link_lost_at = t
        elif t - state.t > self.config.state_timeout_s:
            faults.append(f"no vehicle state for {t - state.t:.2f} s")
        else:
            self._state = state
            return state
        return None

    @staticmethod
    def _take(msg, ok, what, faults):
        if msg is None:
            return None
        try:
            good = ok(msg)
        except (TypeError, ValueError):
            good = False
        if not good:
            faults.append(f"NaN in {what}")
            return None
        return msg

    # ------------------------------------------------------------------ helpers
    def _setpoint(self, t: float, source: str, reason: str = "") -> Setpoint:
        self.reason = reason
        return Setpoint(t=t, position=self._goto_pos.copy(), yaw=self._goto_yaw, source=source, reason=reason,
                        turn_angle=self.turn_angle if source == "trail" else None)

    def _mirror(self, t, state: VehicleState, source: str, reason: str = "") -> Setpoint:
        """Setpoint = the current pose (stops a fly-off when OFFBOARD (re)starts, redtail 5.3/5.5)."""
        self._goto_pos = np.asarray(state.position, dtype=np.float64).copy()
        self._goto_yaw = state.yaw
        return self._setpoint(t, source, reason)

    def _hover_here(self, state: VehicleState) -> None:
        z = self.altitude if self.altitude is not None else float(state.position[2])
        self._goto_pos = np.array([state.position[0], state.position[1], z], dtype=np.float64)
        self._goto_yaw = state.yaw

    def _in_offboard(self, state: VehicleState) -> bool:
        return state.mode == self.config.control_mode and state.armed

    # ------------------------------------------------------------------ modes
    def _idle(self, t, state, teleop, faults):
        self.fault = faults[0] if faults else None
        return self._mirror(t, state, "idle")

    def _arming(self, t, state, teleop, faults):
        self.fault = faults[0] if faults else None
        if self._arming_since is None:
            self._arming_since = t
        if self._in_offboard(state):
            self.mode = TAKEOFF
            self._takeoff_target = np.asarray(state.position, dtype=np.float64) + \
                np.array([0.0, 0.0, self.config.takeoff_altitude_m])
            self._goto_pos, self._goto_yaw = self._takeoff_target.copy(), state.yaw
            return self._setpoint(t, "takeoff")
        if t - self._arming_since > self.config.arm_timeout_s:
            self.mode = IDLE
            self.fault = f"could not enter OFFBOARD and arm in {self.config.arm_timeout_s:.0f} s"
            return self._mirror(t, state, "idle", self.fault)
        if t - self._arming_since < self.config.offboard_warmup_s:
            return self._mirror(t, state, "idle", "streaming setpoints before OFFBOARD")
        self.request = "offboard" if state.mode != self.config.control_mode else "arm"
        return self._mirror(t, state, "idle", f"waiting for {self.request}")

    def _takeoff(self, t, state, teleop, faults):
        self.fault = faults[0] if faults else None
        if not self._in_offboard(state):
            return self._mirror(t, state, "mirror", f"vehicle in {state.mode}{'' if state.armed else ', disarmed'}")
        self._goto_pos, self._goto_yaw = self._takeoff_target.copy(), self._goto_yaw
        err = float(np.linalg.norm(np.asarray(state.position) - self._takeoff_target))
        if err <= self.config.position_tolerance_m:
            self.mode = NAVIGATE
            self._moving = True
            self.altitude = float(state.position[2])
        return self._setpoint(t, "takeoff")

    def _land(self, t, state, teleop, faults):
        self.fault = faults[0] if faults else None
        if self._land_xy is None:
            self._land_xy = np.asarray(state.position[:2], dtype=np.float64).copy()
            self._goto_yaw = state.yaw
        if state.landed or not state.armed:
            self.mode = LANDED
            return self._mirror(t, state, "land", "landed")
        self.request = "land"
        z = float(state.position[2]) - self.config.land_descent_mps  # one second below: a steady descent
        self._goto_pos = np.array([self._land_xy[0], self._land_xy[1], z])
        return self._setpoint(t, "land")

    def _navigate(self, t, state, teleop, faults):
        if not self._in_offboard(state):
            return self._follow_outside_offboard(t, state, faults)
        self._link_lost_at = None
        if self.altitude is None:
            self.altitude = float(state.position[2])

        lin, ang, alt, yaw, source, reason = self._teleop_command(t, teleop)
        if not source:
            hover = self._hover_reason(t, faults)
            if hover:
                source, reason = "hover", hover
            else:
                command = self._trail_command(t, faults)
                if command is None:
                    return self._keep_setpoint(t, state)
                lin, ang, source, reason = command
        self.fault = faults[0] if faults else None
        self.command, self.has_command = (lin, ang), source in ("trail", "teleop")
        return self._fly_command(t, state, lin, ang, alt, yaw, source, reason)

    def _follow_outside_offboard(self, t, state, faults):
        """The operator (or a failsafe) took the vehicle out of OFFBOARD: follow it, do not fight it, except to
        take control back after the autopilot's own link-loss failsafe."""
        cfg = self.config
        self.fault = faults[0] if faults else None
        self._moving = True  # re-latch the hover point when control comes back
        if not state.armed and state.landed:  # landed and disarmed under someone else's control
            self.mode = LANDED
            return self._mirror(t, state, "idle", f"landed and disarmed in {state.mode}")
        if (cfg.reclaim_offboard_after_link_loss and self._link_lost_at is not None and state.armed
                and not state.landed and state.mode == "AUTO.LOITER"
                and t - self._link_lost_at <= cfg.reclaim_window_s):
            self.request = "offboard"
        return self._mirror(t, state, "mirror", f"vehicle in {state.mode}{'' if state.armed else ', disarmed'}")

    def _teleop_command(self, t, teleop):
        """(linear, angular, altitude, yaw, source, reason) of the operator's command; source "" if none."""
        lin = ang = yaw = alt = 0.0
        source, reason = "", ""
        if teleop is not None:
            if teleop.debug_left or teleop.debug_right:
                probs = DEBUG_LEFT_PROBS if teleop.debug_left else DEBUG_RIGHT_PROBS
                a = self.filter.update(turn_angle(TrailEstimate.from_raw(t, probs), self.config.steering))
                lin, ang = body_command(a)
                source, reason = "teleop", "debug turn"
            elif teleop.moves:
                lin, ang, alt, yaw = teleop.linear, teleop.angular, teleop.altitude, teleop.yaw
                source, reason = "teleop", "operator override"
            if source:
                self.counters["joy_commands"] += 1
        return lin, ang, alt, yaw, source, reason

    def _hover_reason(self, t, faults) -> str:
        """Why the network must not steer now (object stop, obstacle stop, a fault, network off), "" if it may.
        The obstacle stop is not consulted while an object stop holds."""
        stop = self._object_stop(t)
        if stop:
            return stop
        if self._obstacle_stop(t):
            return self._obstacle_reason
        if faults:
            return faults[0]
        if not self.dnn_enabled:
            return "network off"
        return ""

    def _trail_command(self, t, faults):
        """(linear, angular, source, reason) from the trail estimate, or None when there is no new estimate and
        the setpoint stays where it is. A stale or unusable estimate is a fault (appended to ``faults``)."""
        cfg = self.config
        age = math.inf if self._trail is None else max(0.0, t - self._trail.t)
        if age > cfg.trail_timeout_s:
            faults.append("no trail estimate yet" if self._trail is None else f"no trail estimate for {age:.2f} s")
            return 0.0, 0.0, "hover", faults[-1]
        if self._trail.t != self._trail_t_used:  # a new estimate: one command, one count
            self._trail_t_used = self._trail.t
            try:
                self.turn_angle = self.filter.update(turn_angle(self._trail, cfg.steering))
                self._trail_bad = None
            except ValueError:
                self._trail_bad = "trail estimate cannot be normalised"
                faults.append(self._trail_bad)
                return 0.0, 0.0, "hover", self._trail_bad
            self.counters["dnn_commands"] += 1
            lin, ang = body_command(self.turn_angle)
            return lin, ang, "trail", ""
        if self._trail_bad:  # the newest estimate is unusable: keep hovering
            faults.append(self._trail_bad)
            return 0.0, 0.0, "hover", self._trail_bad
        if cfg.replan_without_new_estimate:
            lin, ang = body_command(self.turn_angle)
            return lin, ang, "trail", "re-planned on the last estimate"
        return None

    def _keep_setpoint(self, t, state):
        """redtail 5.5 step 4c: no new estimate, no command; the setpoint stays where it is."""
        self.fault = None
        self.command = self._previous_command
        self._goto_yaw = wrap_angle(self._goto_yaw)
        if self._goto_pos is None:
            self._hover_here(state)
        self.mode = NAVIGATE if self._moving else HOVER
        return self._setpoint(t, "trail" if self._moving else "hover", "no new estimate")

    def _fly_command(self, t, state, lin, ang, alt, yaw, source, reason):
        """The setpoint of a body command: an altitude step, a yaw in place, a hover, or a waypoint ahead."""
        cfg = self.config
        if alt != 0.0:
            self.altitude += cfg.joy_altitude_step_m * alt
            if self._goto_pos is not None:
                self._goto_pos[2] = self.altitude
        if yaw != 0.0:  # rotate in place: face a point 10 m away, position unchanged
            a = cfg.joy_yaw_gain * yaw
            _, self._goto_yaw = waypoint_from_command(state, math.sqrt(1.0 - a * a), a, cfg.yaw_lookahead_m,
                                                      self.altitude)
            if self._goto_pos is None:
                self._hover_here(state)
        elif lin == 0.0 and ang == 0.0:
            if self._moving or self._goto_pos is None:
                self._hover_here(state)
                self._moving = False
            source = source or "hover"
        else:
            self._moving = True
            wp, wp_yaw = waypoint_from_command(state, lin, ang, cfg.steering.waypoint_distance_m, self.altitude)
            self._goto_pos = wp
            if lin > 0.0:
                self._goto_yaw = wp_yaw
        self.mode = NAVIGATE if self._moving else HOVER
        self._goto_yaw = wrap_angle(self._goto_yaw)
        return self._setpoint(t, source or "hover", reason)

    def _network_buttons(self, teleop: TeleopCommand) -> None:
        """A and B count in every mode, as redtail's joystick callback does: A pressed during the climb has the
        network on when the climb ends."""
        if teleop.enable_dnn:  # A: network on, filter state and object-stop latch reset (redtail initAutopilot)
            self.dnn_enabled = True
            self._object_latched = False
            self._object_seen = None
            self._obstacle_hold = False  # the operator says go: a stop for an obstacle still seen starts again
            self.filter.reset()
        if teleop.disable_dnn:
            self.dnn_enabled = False

    # ------------------------------------------------------------------ stops
    def _object_stop(self, t) -> str:
        cfg = self.config
        if self._object_latched:
            return "object stop (press A to resume)"
        det = self._detections
        reason = ""
        if cfg.object_stop and det is not None and t - det.t <= cfg.detections_max_age_s and det.image_height > 0:
            min_prob = REDTAIL_STOP_MIN_PROB if cfg.object_stop_min_prob is None else cfg.object_stop_min_prob
            by_class = cfg.object_stop_class_min_prob or {}
            for b in object_stop_boxes(det, cfg, self._state, self.turn_angle):
                if b.prob >= by_class.get(b.name, min_prob):
                    if cfg.object_stop_latch:
                        self._object_latched = True
                        self.dnn_enabled = False
                    reason = f"{b.name} ahead (box {b.h / det.image_height:.2f} of frame height)"
                    break
        if reason:
            self._object_seen = (t, reason)
            return reason
        if cfg.object_stop and self._object_seen is not None and t - self._object_seen[0] < cfg.object_stop_release_s:
            return self._object_seen[1]
        self._object_seen = None
        return ""

    def _obstacle_stop(self, t) -> bool:
        """Hover for an obstacle nearer than ``obstacle_stop_m``: latched until A (``obstacle_stop_latch``), or
        until the corridor has read clear beyond ``obstacle_resume_m`` for ``obstacle_release_s``. Stale obstacles
        never start a stop (the stale-input rule: an odometry that cannot see must not stop every flight), but a
        stop that holds goes on holding while they are stale: a hovering monocular odometry cannot start again
        without motion, so the operator's A ends such a stop (the sticks fly the drone meanwhile)."""
        cfg = self.config
        obs = self._obstacles
        if not cfg.obstacle_stop:
            self._obstacle_hold = False
            return False
        if self._obstacle_hold and cfg.obstacle_stop_latch:
            self._obstacle_reason = f"obstacle at {self._obstacle_seen_m:.2f} m (latched: A goes on)"
            return True
        if obs is None or t - obs.t > cfg.obstacles_max_age_s:
            if self._obstacle_hold:
                self._obstacle_clear_since = None
                self._obstacle_reason = f"obstacle at {self._obstacle_seen_m:.2f} m (held: the corridor is unknown)"
            return self._obstacle_hold
        if not self._obstacle_hold:
            self._obstacle_hold = obs.nearest_m < cfg.obstacle_stop_m
            self._obstacle_clear_since = None
        elif obs.nearest_m < cfg.obstacle_resume_m:
            self._obstacle_clear_since = None
        else:
            if self._obstacle_clear_since is None:
                self._obstacle_clear_since = t
            if t - self._obstacle_clear_since >= cfg.obstacle_release_s:
                self._obstacle_hold = False
        if self._obstacle_hold and obs.nearest_m < cfg.obstacle_resume_m:
            self._obstacle_seen_m = obs.nearest_m
            self._obstacle_reason = f"obstacle at {obs.nearest_m:.2f} m"
        elif self._obstacle_hold:  # the same stop (its reason still starts "obstacle at"), waiting to release
            self._obstacle_reason = (f"obstacle at {self._obstacle_seen_m:.2f} m (held: clear for "
                                     f"{t - self._obstacle_clear_since:.1f} s)")
        return self._obstacle_hold
