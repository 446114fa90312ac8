"""The simulated quadrotor as a Vehicle: in process, stepped in simulated time, with PX4's commander rules."""

from __future__ import annotations

from ..messages import Setpoint, VehicleState
from .autopilot import MAV_RESULT_ACCEPTED, AutopilotConfig, AutopilotEmulator
from .base import Vehicle


class SimulatedVehicle(Vehicle):
    """Wraps a ``trailnav.sim.quadrotor.QuadrotorSim``. Nothing moves until ``step(dt)`` is called.

    ``odometry=True`` reports the simulator's noisy PX4FLOW+EKF-like estimate, as a real vehicle would;
    False reports ground truth.
    """

    def __init__(self, sim, config: AutopilotConfig | None = None, odometry: bool = True):
        self.sim = sim
        self.autopilot = AutopilotEmulator(sim, config, setpoint_frame="estimate" if odometry else "truth")
        self.odometry = odometry

    def clock(self) -> float:
        return float(self.sim.t)

    def state(self) -> VehicleState:
        return self.autopilot.state(self.odometry)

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
        self.autopilot.step(dt)
