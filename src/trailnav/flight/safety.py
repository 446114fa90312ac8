"""The virtual safety pilot and the autonomy metric (the paper's Table I: % of flight time without an override).

In the paper a human watched every flight and took over "to prevent collision with trees/bushes on either side
of the trail"; the metric is the share of time in which nobody had to take over to keep the drone going safely
along the trail. In simulation this module plays that human: it knows the ground truth (where the trail centre
is, how far the nearest obstacle is, how far along the trail the drone has come) and takes over when the vehicle

- leaves the trail corridor ("left corridor"),
- is about to hit something ("obstacle close", "collision imminent"), or
- makes no progress along the trail for ``no_progress_s`` ("no progress": a network that hovers or circles
  would otherwise score 100 % until the flight gave up; the override counts from when progress stopped),

flies it back to the trail centre (and, after "no progress", on along the trail) and hands control back. Every
override is recorded with its start, end and reason; autonomy = 100 * (1 - overridden time / flight time). A
collision that happens anyway is not an override: it ends the flight, which then did not complete
(``trailnav.flight.simflight``).

It acts like the human in redtail: through the teleop channel (a ``TeleopCommand`` whose non-zero sticks take
precedence over the network in the pilot), so the pilot's arbitration is exercised. A direct ``Setpoint`` with
the same intent is offered too, for vehicles flown without the pilot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..control.frames import wrap_angle
from ..messages import Setpoint, TeleopCommand, VehicleState

# Bumped when what the safety pilot sees or does changes, so cached autonomy results are flown again
# (3: the no-progress takeover; a collision ends the flight).
SAFETY_REVISION = 3


@dataclass
class SafetyConfig:
    corridor_margin_m: float = 0.0  # take over once |lateral offset| > trail half-width + this (off the trail)
    max_lateral_m: float | None = None  # fixed corridor half-width instead (when set, or when width is unknown)
    default_half_width_m: float = 0.75  # used when the trail width is unknown and max_lateral_m is None
    min_clearance_m: float = 0.45  # take over when an obstacle is closer than this (vehicle centre to surface)
    clearance_hysteresis_m: float = 0.15  # ... and hand back only once it is this much further away
    ttc_s: float = 1.0  # ... or the vehicle would hit one within this time on its current velocity
    ttc_range_m: float = 2.5  # (without a geometric time to collision: closing speed of obstacles this near)
    hand_back_lateral_m: float = 0.3  # hand back once within this of the centre line ...
    hand_back_yaw_deg: float = 15.0  # ... heading within this of the trail direction ...
    settle_s: float = 0.5  # ... for this long ...
    min_override_s: float = 1.0  # ... and the override has lasted at least this long
    lookahead_m: float = 1.0  # steer to the centre-line point this far ahead of the nearest one (a short way back)
    detour_deg: tuple = (20.0, 40.0, 60.0, 90.0)  # when that way is blocked, try headings turned this much
    max_turn_deg: float = 60.0  # largest turn commanded in one step
    obstacle_slowdown: float = 0.5  # stick scale while an obstacle is what triggered the override
    no_progress_s: float = 5.0  # take over after this long without progress_m of progress along the trail ...
    progress_m: float = 1.0
    hand_back_progress_m: float = 2.0  # ... and hand such an override back only once it has gained this much
    enabled: bool = True

    def validate(self) -> None:
        """One line per setting that would make the safety pilot meaningless (a negative clearance never takes
        over; a NaN compares false everywhere)."""
        from ..errors import BadInputError

        for name in ("default_half_width_m", "min_clearance_m", "clearance_hysteresis_m", "ttc_s", "ttc_range_m",
                     "hand_back_lateral_m", "hand_back_yaw_deg", "settle_s", "min_override_s", "lookahead_m",
                     "max_turn_deg", "obstacle_slowdown", "no_progress_s", "progress_m", "hand_back_progress_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise BadInputError(f"safety.{name} must be a finite number >= 0, got {v}")
        if not self.no_progress_s > 0 or not self.progress_m > 0:
            raise BadInputError("safety.no_progress_s and safety.progress_m must be > 0")
        if not math.isfinite(self.corridor_margin_m):
            raise BadInputError(f"safety.corridor_margin_m must be finite, got {self.corridor_margin_m}")
        if self.max_lateral_m is not None and not (math.isfinite(self.max_lateral_m) and self.max_lateral_m > 0):
            raise BadInputError(f"safety.max_lateral_m must be > 0 m, got {self.max_lateral_m}")


@dataclass(frozen=True)
class Situation:
    """What the safety pilot sees at one instant: ground truth about the vehicle relative to the trail."""

    t: float
    lateral_offset: float  # m, > 0: left of the centre line (ENU, looking along the trail)
    yaw_error: float  # rad, vehicle yaw minus trail tangent yaw, > 0: aimed left
    centre_ahead: np.ndarray  # (2,) or (3,) ENU: the centre-line point lookahead_m further along the trail
    trail_width: float | None = None  # m
    obstacle_distance: float = math.inf  # m, nearest obstacle surface
    time_to_collision: float | None = None  # s, on the current velocity (None: estimate from the distance)
    clearance: object = None  # callable(heading ENU rad) -> free distance in m, to steer around obstacles
    obstacle_heading: float | None = None  # ENU heading from the vehicle to the nearest obstacle, if known
    progress_s: float | None = None  # m along the trail (None: progress is not watched)
    stop_expected: bool = False  # the drone holds for a reason a human would accept (a person on the trail)


@dataclass
class Override:
    start_t: float
    reason: str
    end_t: float | None = None
    max_abs_lateral_m: float = 0.0

    @property
    def duration_s(self) -> float:
        return 0.0 if self.end_t is None else self.end_t - self.start_t

    def to_dict(self) -> dict:
        return {"start_t": round(self.start_t, 4), "end_t": None if self.end_t is None else round(self.end_t, 4),
                "duration_s": round(self.duration_s, 4), "reason": self.reason,
                "max_abs_lateral_m": round(self.max_abs_lateral_m, 4)}


@dataclass(frozen=True)
class SafetyAction:
    """The safety pilot's command while it has control."""

    teleop: TeleopCommand
    setpoint: Setpoint
    reason: str


@dataclass
class SafetyPilot:
    config: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        self.overrides: list[Override] = []
        self._active: Override | None = None
        self._settled_since: float | None = None
        self._last_obstacle: tuple[float, float] | None = None
        self._closing_mps = 0.0
        self._last_t: float | None = None
        self._progress_mark: tuple[float, float] | None = None  # (t, s) when progress_m was last gained
        self._override_s0: float | None = None  # progress when the active override began

    @property
    def active(self) -> bool:
        return self._active is not None

    def corridor_half_width(self, trail_width: float | None) -> float:
        c = self.config
        if c.max_lateral_m is not None:
            return c.max_lateral_m
        half = trail_width / 2.0 if trail_width else c.default_half_width_m
        return half + c.corridor_margin_m

    def time_to_collision(self) -> float:
        return math.inf if self._closing_mps <= 0.05 or self._last_obstacle is None \
            else self._last_obstacle[1] / self._closing_mps

    def _trigger(self, s: Situation) -> str | None:
        c = self.config
        if abs(s.lateral_offset) > self.corridor_half_width(s.trail_width):
            return "left corridor"
        d = s.obstacle_distance
        if d < c.min_clearance_m:
            return "obstacle close"
        if s.time_to_collision is not None:
            if s.time_to_collision < c.ttc_s:
                return "collision imminent"
        elif d < c.ttc_range_m and self.time_to_collision() < c.ttc_s:
            return "collision imminent"
        if (self._progress_mark is not None and not s.stop_expected
                and s.t - self._progress_mark[0] > c.no_progress_s + 1e-9):
            return "no progress"
        return None

    def _update_progress(self, s: Situation) -> None:
        """The no-progress clock: restarted whenever progress_m more of the trail is gained, and held while the
        drone stops for a reason a human would accept."""
        if s.progress_s is None:
            return
        mark = self._progress_mark
        if mark is None or s.progress_s >= mark[1] + self.config.progress_m:
            self._progress_mark = (s.t, s.progress_s)
        elif s.stop_expected:
            self._progress_mark = (s.t, mark[1])

    def _update_closing_speed(self, s: Situation) -> None:
        d = s.obstacle_distance
        if self._last_obstacle is not None and math.isfinite(d) and math.isfinite(self._last_obstacle[1]):
            dt = s.t - self._last_obstacle[0]
            if dt > 1e-6:
                rate = (self._last_obstacle[1] - d) / dt
                self._closing_mps = 0.5 * self._closing_mps + 0.5 * rate
        else:
            self._closing_mps = 0.0
        self._last_obstacle = (s.t, d)

    def update(self, state: VehicleState, s: Situation, altitude: float) -> SafetyAction | None:
        """One look at the situation (call at the pilot's rate). Returns the override command while overriding."""
        self._last_t = s.t
        if not self.config.enabled:
            return None
        self._update_closing_speed(s)
        self._update_progress(s)
        reason = self._trigger(s)
        if self._active is None:
            if reason is None:
                return None
            # a no-progress override counts from when progress stopped: the drone was not going along the trail
            # for those seconds either, a human would just have waited a little before taking over
            start = self._progress_mark[0] if reason == "no progress" else s.t
            self._active = Override(start_t=start, reason=reason)
            self.overrides.append(self._active)
            self._settled_since = None
            self._override_s0 = s.progress_s
        ov = self._active
        ov.max_abs_lateral_m = max(ov.max_abs_lateral_m, abs(s.lateral_offset))
        if self._may_hand_back(s, reason):
            ov.end_t = s.t
            self._active = None
            if s.progress_s is not None:  # the network gets no_progress_s from here, not from before the override
                self._progress_mark = (s.t, s.progress_s)
            return None
        return self._command(state, s, altitude, ov.reason)

    def _may_hand_back(self, s: Situation, reason: str | None) -> bool:
        c = self.config
        settled = (reason is None and s.obstacle_distance >= c.min_clearance_m + c.clearance_hysteresis_m
                   and abs(s.lateral_offset) <= c.hand_back_lateral_m
                   and abs(s.yaw_error) <= math.radians(c.hand_back_yaw_deg))
        if settled and self._active.reason == "no progress" and s.progress_s is not None:
            # handed back only once the drone is going again, so the override is not a hover of its own
            settled = s.progress_s - (self._override_s0 or 0.0) >= c.hand_back_progress_m - 1e-9
        if not settled:
            self._settled_since = None
            return False
        if self._settled_since is None:
            self._settled_since = s.t
        return (s.t - self._settled_since >= c.settle_s - 1e-9
                and s.t - self._active.start_t >= c.min_override_s - 1e-9)

    def _command(self, state: VehicleState, s: Situation, altitude: float, reason: str) -> SafetyAction:
        c = self.config
        pos = np.asarray(state.position, dtype=np.float64)
        target = np.asarray(s.centre_ahead, dtype=np.float64)[:2]
        heading = math.atan2(target[1] - pos[1], target[0] - pos[0])
        if s.obstacle_heading is not None and s.obstacle_distance < c.min_clearance_m + c.clearance_hysteresis_m:
            # too close to a trunk: side-step away from it while still heading on (a human flies around it)
            away = s.obstacle_heading + math.pi
            v = np.array([math.cos(heading) + 1.5 * math.cos(away), math.sin(heading) + 1.5 * math.sin(away)])
            heading = math.atan2(v[1], v[0])
        heading = self._free_heading(s, heading, float(np.hypot(*(target - pos[:2]))))
        turn = wrap_angle(heading - state.yaw)
        lim = math.radians(c.max_turn_deg)
        turn = max(-lim, min(lim, turn))
        scale = c.obstacle_slowdown if reason in ("obstacle close", "collision imminent") else 1.0
        teleop = TeleopCommand(t=s.t, linear=scale * math.cos(turn), angular=scale * math.sin(turn))
        yaw = wrap_angle(state.yaw + turn)
        dist = c.lookahead_m * scale
        sp = Setpoint(t=s.t, position=np.array([pos[0] + dist * math.cos(yaw), pos[1] + dist * math.sin(yaw),
                                                altitude]), yaw=yaw, source="teleop", reason=f"safety: {reason}")
        return SafetyAction(teleop=teleop, setpoint=sp, reason=reason)

    def _free_heading(self, s: Situation, heading: float, needed_m: float) -> float:
        """The heading nearest the wanted one whose way is free of obstacles (a human flies around a tree)."""
        if s.clearance is None:
            return heading
        need = min(max(needed_m, 0.5), 1.5)
        best, best_free = heading, -1.0
        for d in (0.0, *self.config.detour_deg):
            for cand in ((heading,) if d == 0 else (heading + math.radians(d), heading - math.radians(d))):
                free = s.clearance(cand)
                if free >= need:
                    return cand
                if free > best_free:
                    best, best_free = cand, free
        return best

    def finish(self, t: float) -> None:
        """Close an override still running when the flight ends."""
        if self._active is not None:
            self._active.end_t = t
            self._active = None


def overridden_time(overrides: list[Override], t0: float, t1: float) -> float:
    """Seconds within [t0, t1] covered by the overrides (open ones run to t1)."""
    total = 0.0
    for ov in overrides:
        a = max(t0, ov.start_t)
        b = min(t1, ov.end_t if ov.end_t is not None else t1)
        total += max(0.0, b - a)
    return total


def autonomy_pct(overrides: list[Override], t0: float, t1: float) -> float:
    """The paper's autonomy: percentage of the flight time [t0, t1] without an override."""
    if t1 <= t0:
        return 100.0 if not overrides else 0.0
    return 100.0 * (1.0 - overridden_time(overrides, t0, t1) / (t1 - t0))
