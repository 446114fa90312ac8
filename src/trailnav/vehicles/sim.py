"""The simulated quadrotor as a Vehicle: in process, stepped in simulated time, with PX4's commander rules."""

from __future__ import annotations

import dataclasses
import math

from ..messages import Setpoint, VehicleState
from .autopilot import MAV_RESULT_ACCEPTED, AutopilotConfig, AutopilotEmulator
from .base import Vehicle

_DEFAULT = object()


class SimulatedVehicle(Vehicle):
    """Wraps a ``trailnav.sim.quadrotor.QuadrotorSim``. Nothing moves until ``step(dt)`` is called.

    ``odometry=True`` reports the simulator's noisy PX4FLOW+EKF-like estimate, as a real vehicle would;
    False reports ground truth.

    ``rangefinder``: the downward range finder (``trailnav.sim.rangefinder``; default the Lidar Lite V3-like
    defaults, None for none), sampled at its own rate during ``step`` from the true pose against the physics
    model's ground and seeded from the simulator's seed; ``state().range_m`` is its held reading.
    """

    def __init__(self, sim, config: AutopilotConfig | None = None, odometry: bool = True, rangefinder=_DEFAULT):
        from ..sim.rangefinder import RangeFinder, RangeFinderConfig, quadrotor_ground_cast

        self.sim = sim
        self.autopilot = AutopilotEmulator(sim, config, setpoint_frame="estimate" if odometry else "truth")
        self.odometry = odometry
        if rangefinder is _DEFAULT:
            rangefinder = RangeFinderConfig()
        self.rangefinder = None if rangefinder is None else RangeFinder(rangefinder, seed=getattr(sim, "seed", 0))
        self._cast = quadrotor_ground_cast(sim) if self.rangefinder is not None else None
        if self.rangefinder is not None:
            self._sample_range()

    def clock(self) -> float:
        return float(self.sim.t)

    def range_reading(self):
        """The range finder's held sample (``trailnav.sim.rangefinder.RangeReading``), None without a sensor."""
        return None if self.rangefinder is None else self.rangefinder.reading

    def state(self) -> VehicleState:
        s = self.autopilot.state(self.odometry)
        r = self.range_reading()
        if r is not None and r.range_m is not None and s.t - r.t < 3.0 / self.rangefinder.cfg.rate_hz:
            s = dataclasses.replace(s, range_m=r.range_m)
        return s

    def send(self, setpoint: Setpoint | None) -> None:
        if setpoint is not None:
            self.autopilot.setpoint(position=setpoint.position, yaw=setpoint.yaw)

    def arm(self) -> bool:
        return self.autopilot.command_arm(True)[0] == MAV_RESULT_ACCEPTED

    def disarm(self, force: bool = False) -> bool:
        return self.autopilot.command_arm(False, force)[0] == MAV_RESULT_ACCEPTED

    def set_offboard(self) -> bool:
        return self.autopilot.command_mode("OFFBOARD")[0] == MAV_RESULT_ACCEPTED

    def land(self) -> bool:
        return self.autopilot.command_mode("AUTO.LAND")[0] == MAV_RESULT_ACCEPTED

    def hold(self) -> bool:
        return self.autopilot.command_mode("AUTO.LOITER")[0] == MAV_RESULT_ACCEPTED

    def step(self, dt: float) -> None:
        """Advance the simulation by ``dt`` simulated seconds."""
        rf = self.rangefinder
        if rf is None:
            self.autopilot.step(dt)
            return
        # The physics runs in pieces that end on the sensor's sample times. The commander's rules run before the
        # physics and after it, as in AutopilotEmulator.step; the pieces carry their fractions of a physics step
        # (QuadrotorSim.step), so the vehicle flies exactly as it would in one piece.
        sim, h = self.sim, float(self.sim.cfg.timestep_s)
        self.autopilot.update()
        left = float(dt)
        while left > 1e-12:
            piece = min(left, max(rf.next_t - sim.t, h))
            sim.step(piece)
            left -= piece
            self._sample_range()
        self.autopilot.update()

    def _sample_range(self) -> None:
        s = self.sim.true_state()
        if self.rangefinder.due(s.t) and all(math.isfinite(v) for v in s.position):
            self.rangefinder.measure(s.t, s.position, s.attitude, self._cast,
                                     in_flight=self.sim.armed and not self.sim.landed)
