"""The Vehicle interface: what the pilot loop needs from a simulated quadrotor or a real PX4.

All positions are ENU / FLU (``trailnav.messages`` conventions); a vehicle converts at its own boundary.
Command methods return True (accepted), False (refused) or None (sent; the answer comes later, as for a
MAVLink link that must not block the 20 Hz loop; watch ``state().mode`` / ``state().armed``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ..messages import Setpoint, VehicleState


class Vehicle(ABC):
    @abstractmethod
    def state(self) -> VehicleState | None:
        """The latest vehicle state, or None if none has been received yet."""

    @abstractmethod
    def send(self, setpoint: Setpoint | None) -> None:
        """Send one position + yaw setpoint (None is ignored). Call it at the pilot rate."""

    @abstractmethod
    def arm(self) -> bool | None: ...

    @abstractmethod
    def disarm(self, force: bool = False) -> bool | None: ...

    @abstractmethod
    def set_offboard(self) -> bool | None: ...

    @abstractmethod
    def land(self) -> bool | None: ...

    def hold(self) -> bool | None:
        """Switch to the autopilot's own position hold (PX4 AUTO.LOITER)."""
        return None

    def clock(self) -> float:
        """The run's clock for this vehicle: simulated seconds, or time.monotonic() for real hardware."""
        import time
        return time.monotonic()

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
