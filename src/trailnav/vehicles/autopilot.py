"""PX4's commander rules on top of the simulated quadrotor: modes, arming, offboard, failsafes, landing.

Used by both the in-process :class:`~trailnav.vehicles.sim.SimulatedVehicle` and the MAVLink stand-in
(``trailnav sim serve``), so the two behave alike. Time is the simulator's clock (``sim.t``).

Rules (PX4 docs, ../shared/reference/px4-offboard.md):
- OFFBOARD is refused unless setpoints arrive faster than 2 Hz (at least 3 in the last second, the newest
  under 0.5 s old); it is left for the failsafe (Hold, or Land) after 0.5 s without a setpoint.
- Arming needs the vehicle on the ground and a mode that does not need RC sticks; a disarm in the air needs
  the force code 21196; the vehicle auto-disarms 2 s after landing and 10 s after arming if it never took off.
- Manual modes (POSCTL, ALTCTL, ...) are refused: there is no RC.
- Home is where the vehicle starts, and again where it arms. Return (AUTO.RTL) climbs to RTL_RETURN_ALT above
  home if lower, flies home at that height and lands there; a reposition (MAVLink DO_REPOSITION, MAVSDK's
  goto_location) flies to a point in Hold (AUTO.LOITER), as PX4 does.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from ..messages import VehicleState
from .px4_modes import MANUAL_MODES

MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, \
    MAV_RESULT_FAILED = 0, 1, 2, 3, 4
FORCE_DISARM_MAGIC = 21196
SUPPORTED_MODES = {"OFFBOARD", "AUTO.LOITER", "AUTO.LAND", "AUTO.TAKEOFF", "AUTO.RTL"}


@dataclass(frozen=True)
class AutopilotConfig:
    offboard_min_rate_hz: float = 2.0  # PX4: a stream faster than 2 Hz
    offboard_loss_timeout_s: float = 0.5  # COM_OF_LOSS_T as in redtail's PX4 (redtail #130)
    failsafe: str = "hold"  # what offboard loss does: "hold" (AUTO.LOITER) or "land" (AUTO.LAND)
    land_speed_mps: float = 0.7  # MPC_LAND_SPEED
    takeoff_altitude_m: float = 2.5  # MIS_TAKEOFF_ALT
    disarm_after_land_s: float = 2.0  # COM_DISARM_LAND
    preflight_disarm_s: float = 10.0  # COM_DISARM_PRFLT
    rtl_return_altitude_m: float = 60.0  # RTL_RETURN_ALT: the height above home a return flies at
    initial_mode: str = "AUTO.LOITER"

    def __post_init__(self):
        if self.failsafe not in ("hold", "land"):
            raise ValueError("failsafe must be 'hold' or 'land'")


@dataclass
class _Target:
    t: float
    position: np.ndarray | None  # ENU, None = not commanded
    yaw: float | None
    velocity: np.ndarray | None  # ENU
    yaw_rate: float | None


class AutopilotEmulator:
    """``setpoint_frame``: the frame offboard setpoints are given in. PX4 flies on its EKF estimate, so a client
    that sees the (drifting) odometry commands in the estimate's frame ("estimate", the default); the flight
    controller here runs on the simulator's truth, so those setpoints are moved into truth by the estimate's
    current error. "truth" is for clients that are shown ground truth."""

    def __init__(self, sim, config: AutopilotConfig | None = None, setpoint_frame: str = "estimate"):
        if setpoint_frame not in ("estimate", "truth"):
            raise ValueError("setpoint_frame must be 'estimate' or 'truth'")
        self.sim = sim
        self.config = config or AutopilotConfig()
        self.setpoint_frame = setpoint_frame
        self.mode = self.config.initial_mode
        self.messages: deque[tuple[int, str]] = deque(maxlen=100)  # (severity, text) like STATUSTEXT
        self.events: list[tuple[float, str]] = []  # (t, what) for tests and logs
        self._stamps: deque[float] = deque(maxlen=64)  # arrival times of offboard setpoints
        self._target: _Target | None = None
        self._hold: tuple[np.ndarray, float] | None = None
        self._armed_at: float | None = None
        self._landed_since: float | None = None
        self._took_off = False
        self._armed_z = 0.0
        self._moving_target: np.ndarray | None = None
        self._moving_t = 0.0
        self._rtl_phase = "climb"  # climb | return | land
        self._hold_here()
        self.home = self._hold[0].copy()  # ENU; reset where the vehicle arms

    # ------------------------------------------------------------------ state
    @property
    def t(self) -> float:
        return float(self.sim.t)

    @property
    def armed(self) -> bool:
        return bool(self.sim.armed)

    @property
    def landed(self) -> bool:
        return bool(self.sim.landed)

    def state(self, odometry: bool = True) -> VehicleState:
        s = self.sim.odometry() if odometry else self.sim.true_state()
        return replace(s, armed=self.armed, mode=self.mode, landed=self.landed, connected=True)

    def _say(self, text: str, severity: int = 6) -> None:
        self.messages.append((severity, text))
        self.events.append((self.t, text))

    def offboard_stream_ok(self) -> bool:
        now = self.t
        recent = [s for s in self._stamps if now - s < 1.0]
        need = int(math.floor(self.config.offboard_min_rate_hz)) + 1  # > 2 Hz: 3 in the last second
        return len(recent) >= need and now - recent[-1] < self.config.offboard_loss_timeout_s if recent else False

    # ------------------------------------------------------------------ inputs
    def setpoint(self, position=None, yaw=None, velocity=None, yaw_rate=None) -> None:
        """An offboard setpoint (ENU), as SET_POSITION_TARGET_LOCAL_NED after the frame conversion."""
        vals = [v for v in (position, velocity) if v is not None] + [v for v in (yaw, yaw_rate) if v is not None]
        if not all(np.all(np.isfinite(np.asarray(v, dtype=np.float64))) for v in vals):
            self._say("offboard setpoint with NaN ignored", 4)
            return
        self._stamps.append(self.t)
        self._target = _Target(self.t, None if position is None else np.asarray(position, float).copy(), yaw,
                               None if velocity is None else np.asarray(velocity, float).copy(), yaw_rate)
        if position is not None:
            self._moving_target = None

    def arm_refusal(self) -> str | None:
        """Why an arm command would be refused now (PX4's pre-arm checks), or None when it would be accepted."""
        if not self.landed:
            return "Arming denied: not landed"
        if self.mode in MANUAL_MODES:
            return "Arming denied: no RC for a manual mode"
        if self.mode == "OFFBOARD" and not self.offboard_stream_ok():
            return "Arming denied: no offboard signal"
        return None

    def command_arm(self, arm: bool, force: bool = False) -> tuple[int, str]:
        if arm:
            if self.armed:
                return MAV_RESULT_ACCEPTED, ""
            refusal = self.arm_refusal()
            if refusal:
                return self._deny(refusal)
            self.sim.arm()
            self._armed_at, self._took_off, self._landed_since = self.t, False, None
            self._armed_z = float(self.sim.true_state().position[2])
            self.home = np.asarray(self.sim.true_state().position, float).copy()
            if self.mode != "OFFBOARD":
                self._hold_here()
            self._say("Armed")
            return MAV_RESULT_ACCEPTED, ""
        if not self.armed:
            return MAV_RESULT_ACCEPTED, ""
        if not self.landed and not force:
            return self._deny("Disarming denied: not landed")
        self._disarm("Disarmed")
        return MAV_RESULT_ACCEPTED, ""

    def command_mode(self, name: str) -> tuple[int, str]:
        name = name.upper()
        if name == self.mode:
            return MAV_RESULT_ACCEPTED, ""
        if name in MANUAL_MODES:
            return self._deny(f"Switching to {name} is currently not available: no RC")
        if name not in SUPPORTED_MODES:
            return MAV_RESULT_UNSUPPORTED, f"{name} is not supported by this simulator"
        if name == "OFFBOARD" and not self.offboard_stream_ok():
            return self._deny("Switching to Offboard is currently not available: no setpoint stream", 1)
        if name == "AUTO.TAKEOFF" and not self.armed:
            return self._deny("Takeoff denied: disarmed")
        if name == "AUTO.RTL" and not (self.armed and self._took_off):
            return self._deny("Return denied: not flying")
        self._set_mode(name)
        return MAV_RESULT_ACCEPTED, ""

    def command_takeoff(self, above_home_m: float | None = None) -> tuple[int, str]:
        """Take off to ``above_home_m`` over home, or to MIS_TAKEOFF_ALT when not given or lower (as PX4: "Using
        minimum takeoff altitude")."""
        result, text = self.command_mode("AUTO.TAKEOFF")
        if result == MAV_RESULT_ACCEPTED and above_home_m is not None:
            p, yaw = self._hold
            if above_home_m < self.config.takeoff_altitude_m:
                self._say(f"Using minimum takeoff altitude: {self.config.takeoff_altitude_m:.2f} m", 4)
            else:
                self._hold = (np.array([p[0], p[1], self.home[2] + above_home_m]), yaw)
        return result, text

    def command_reposition(self, position=None, yaw: float | None = None) -> tuple[int, str]:
        """Fly to ``position`` (ENU; None = stay) and hold there facing ``yaw`` (None = keep the heading)."""
        if not (self.armed and self._took_off):
            return self._deny("Reposition denied: not flying")
        vals = [v for v in (position, yaw) if v is not None]
        if not all(np.all(np.isfinite(np.asarray(v, dtype=np.float64))) for v in vals):
            return self._deny("Reposition denied: not a finite position")
        if self.mode != "AUTO.LOITER":
            self._set_mode("AUTO.LOITER")
        p, hold_yaw = self._hold
        self._hold = (p if position is None else np.asarray(position, float).copy(),
                      hold_yaw if yaw is None else float(yaw))
        return MAV_RESULT_ACCEPTED, ""

    def _deny(self, text: str, result: int = MAV_RESULT_DENIED) -> tuple[int, str]:
        self._say(text, 4)
        return result, text

    def _set_mode(self, name: str) -> None:
        self.mode = name
        self._say(f"mode {name}")
        if name.startswith("AUTO."):
            self._hold_here()
            if name == "AUTO.TAKEOFF":
                p, yaw = self._hold
                self._hold = (p + np.array([0.0, 0.0, self.config.takeoff_altitude_m]), yaw)
            if name == "AUTO.RTL":
                self._rtl_phase = "climb"
        if name == "OFFBOARD":
            self._moving_target = None

    def _disarm(self, why: str) -> None:
        self.sim.disarm()
        self._armed_at = None
        self._say(why)

    def _hold_here(self) -> None:
        s = self.sim.true_state()
        self._hold = (np.asarray(s.position, float).copy(), s.yaw)

    # ------------------------------------------------------------------ time
    def step(self, dt: float) -> None:
        self.update()
        self.sim.step(dt)
        self._check_offboard_loss()

    def _check_offboard_loss(self) -> None:
        cfg = self.config
        if self.mode == "OFFBOARD" and (self._target is None or
                                        self.t - self._target.t > cfg.offboard_loss_timeout_s):
            self._say("Failsafe: offboard signal lost", 3)
            self._set_mode("AUTO.LAND" if cfg.failsafe == "land" and not self.landed else "AUTO.LOITER")

    def update(self) -> None:
        """Apply the mode's rules and hand the flight controller its setpoint for the next physics step."""
        now, cfg = self.t, self.config
        self._check_offboard_loss()
        s = self.sim.true_state()
        if not self.armed:
            return
        if not self.landed and s.position[2] > self._armed_z + 0.2:
            self._took_off = True
        if self.landed and self._took_off:
            self._landed_since = now if self._landed_since is None else self._landed_since
            if now - self._landed_since >= cfg.disarm_after_land_s:
                self._took_off = False
                self._disarm("Disarmed by auto disarm on land")
                return
        else:
            self._landed_since = None
        if not self._took_off and self._armed_at is not None and now - self._armed_at > cfg.preflight_disarm_s:
            self._disarm("Disarmed by auto preflight disarming")
            return

        if self.mode == "OFFBOARD":
            tgt = self._target
            pos, yaw, vel = tgt.position, tgt.yaw, tgt.velocity
            if self.setpoint_frame == "estimate":
                pos, yaw, vel = self.sim.estimate_to_truth(pos, yaw, vel)
            if pos is None and vel is not None:  # velocity control: a carrot moving at v (in truth)
                if self._moving_target is None:
                    self._moving_target, self._moving_t = np.asarray(s.position, float).copy(), now
                self._moving_target = self._moving_target + vel * (now - self._moving_t)
                self._moving_t = now
                pos = self._moving_target
            if pos is None:
                pos = np.asarray(s.position, float)
            if yaw is None:
                yaw = s.yaw + (tgt.yaw_rate or 0.0) * 0.1
            self.sim.set_setpoint(pos, yaw)
        elif self.mode == "AUTO.RTL" and self._rtl_phase != "land":
            self._return_home(s)
        elif self.mode in ("AUTO.LAND", "AUTO.RTL"):
            self.sim.set_setpoint(np.array([s.position[0], s.position[1], s.position[2] - cfg.land_speed_mps]),
                                  self._hold[1] if self._hold else s.yaw)
        elif self.mode == "AUTO.TAKEOFF":
            p, yaw = self._hold
            self.sim.set_setpoint(p, yaw)
            if abs(float(s.position[2]) - p[2]) < 0.2:
                self._set_mode("AUTO.LOITER")
        elif not self._took_off and self.mode == "AUTO.LOITER":  # armed on the ground in Hold: stay there
            self.sim.set_setpoint(np.array([s.position[0], s.position[1], self._armed_z - 1.0]), self._hold[1])
        else:  # AUTO.LOITER and anything else: hold the point where the mode began
            p, yaw = self._hold
            self.sim.set_setpoint(p, yaw)

    def _return_home(self, s) -> None:
        """AUTO.RTL before its landing: up to the return height (if lower) where it is, then home at that height
        (the flight controller's speed limits pace both); over home it lands (``update``'s AUTO.LAND branch)."""
        pos, home = np.asarray(s.position, float), self.home
        z = max(float(pos[2]), float(home[2]) + self.config.rtl_return_altitude_m) if self._rtl_phase == "climb" \
            else self._hold[0][2]
        if self._rtl_phase == "climb":
            self._hold = (np.array([*self._hold[0][:2], z]), self._hold[1])  # straight up from where RTL began
            if abs(pos[2] - z) < 0.3:
                self._rtl_phase = "return"
                self._say("RTL: return at {:.0f} m".format(z - home[2]))
        if self._rtl_phase == "return":
            self._hold = (np.array([home[0], home[1], z]), self._hold[1])
            if math.hypot(*(pos[:2] - home[:2])) < 0.5:
                self._rtl_phase = "land"
                self._say("RTL: landing at home")
        self.sim.set_setpoint(*self._hold)
