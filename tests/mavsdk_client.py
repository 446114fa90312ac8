"""A MAVSDK 4.x client for tests: what a plain MAVSDK script does, through its blocking API."""

import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry


def until(what, timeout: float, every: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = what()
        if value:
            return value
        time.sleep(every)
    return what()


class Drone:
    """One MAVSDK client and its plugins."""

    def __init__(self, url: str, kind=ComponentType.GROUND_STATION):
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(kind))
        assert int(self.mavsdk.add_any_connection(url)) == 0  # ConnectionResult.SUCCESS
        self.system = self.mavsdk.first_autopilot(8.0)
        assert self.system is not None and self.system.is_connected(), "MAVSDK found no autopilot"
        self.telemetry, self.action = Telemetry(self.system), Action(self.system)
        self.offboard, self.param = Offboard(self.system), Param(self.system)

    def mode(self) -> FlightMode:
        return FlightMode(int(self.telemetry.flight_mode()))

    def ned(self):
        return self.telemetry.position_velocity_ned().position

    def fly_up(self, altitude: float = 2.0) -> None:
        self.action.set_takeoff_altitude(altitude)
        until(lambda: self.telemetry.health().is_armable, 5.0)
        self.action.arm()
        self.action.takeoff()
        assert until(lambda: self.telemetry.in_air() and self.ned().down_m < -(altitude - 0.3), 15.0), self.ned()
        assert until(lambda: self.mode() == FlightMode.HOLD, 5.0)  # PX4 holds once the takeoff is done

    def close(self) -> None:
        for plugin in (self.offboard, self.param, self.action, self.telemetry):
            plugin.destroy()
        self.mavsdk.destroy()
