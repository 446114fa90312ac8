"""`sim serve` as a PX4 to MAVSDK (the native 4.x binding, its C library inside the wheel): the flow of a plain
MAVSDK ground-station or companion script, on loopback UDP, in real time.

MAVSDK listens (udpin) on the port the simulated PX4 sends its telemetry to, as against PX4 SITL.
"""

import math
import time

import pytest

from udp_ports import free_udp_port
from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig
from trailnav.sim.quadrotor import QuadrotorSim
from trailnav.vehicles.autopilot import AutopilotConfig

from mavsdk.plugins.action import ActionError
from mavsdk.plugins.offboard import (OffboardError, PositionGlobalYaw, PositionNedYaw, VelocityBodyYawspeed,
                                     VelocityNedYaw)
from mavsdk.plugins.telemetry import FlightMode, LandedState
from mavsdk_client import Drone, until

# The link runs on the wall clock against PX4's timing rules; a starved CPU can miss a deadline.
pytestmark = [pytest.mark.slow, pytest.mark.flaky(reruns=2, reruns_delay=1)]


@pytest.fixture
def px4():
    port = free_udp_port()
    sim = QuadrotorSim(world=None, seed=0)
    server = MavlinkServer(sim, ServerConfig(target=f"udp:127.0.0.1:{port}", bind_host="127.0.0.1",
                                             autopilot=AutopilotConfig(rtl_return_altitude_m=4.0))).start()
    drone = Drone(f"udpin://127.0.0.1:{port}")
    yield server, drone
    drone.close()
    server.stop()


def test_telemetry_as_px4_sends_it(px4):
    server, drone = px4
    tel = drone.telemetry
    assert until(lambda: tel.health_all_ok(), 5.0), tel.health()
    h = tel.health()
    assert h.is_armable and h.is_home_position_ok and h.is_global_position_ok and h.is_local_position_ok
    home, pos = tel.home(), tel.position()
    assert home.latitude_deg == pytest.approx(47.397742, abs=1e-6)  # PX4 SITL's home
    assert home.longitude_deg == pytest.approx(8.545594, abs=1e-6)
    assert pos.latitude_deg == pytest.approx(home.latitude_deg, abs=1e-5)
    assert pos.absolute_altitude_m == pytest.approx(488.0, abs=0.5) and abs(pos.relative_altitude_m) < 0.3
    assert not tel.armed() and not tel.in_air() and LandedState(int(tel.landed_state())) == LandedState.ON_GROUND
    assert drone.mode() == FlightMode.HOLD
    bat = tel.battery()
    assert bat.remaining_percent == pytest.approx(100.0) and bat.voltage_v == pytest.approx(12.6, abs=0.01)
    assert int(tel.gps_info().fix_type) == 3 and tel.gps_info().num_satellites >= 6
    ned = drone.ned()
    assert math.hypot(ned.north_m, ned.east_m) < 0.5 and abs(tel.velocity_ned().down_m_s) < 0.5


def test_arm_takeoff_hold_land_and_disarm(px4):
    server, drone = px4
    act, tel = drone.action, drone.telemetry
    act.set_takeoff_altitude(3.0)  # PX4's MIS_TAKEOFF_ALT
    assert server.autopilot.config.takeoff_altitude_m == pytest.approx(3.0)
    assert act.get_takeoff_altitude() == pytest.approx(3.0)
    drone.fly_up(3.0)
    assert tel.armed() and abs(drone.ned().down_m + 3.0) < 0.4
    act.hold()
    assert drone.mode() == FlightMode.HOLD or until(lambda: drone.mode() == FlightMode.HOLD, 2.0)
    with pytest.raises(ActionError, match="COMMAND_DENIED"):  # PX4 refuses a disarm in the air
        act.disarm()
    act.land()
    assert until(lambda: drone.mode() == FlightMode.LAND, 2.0)
    assert until(lambda: LandedState(int(tel.landed_state())) == LandedState.LANDING, 3.0)
    assert until(lambda: not tel.in_air(), 15.0)
    assert until(lambda: not tel.armed(), 5.0)  # auto-disarm after landing (COM_DISARM_LAND)
    act.arm()
    assert until(lambda: tel.armed(), 2.0)
    act.disarm()
    assert until(lambda: not tel.armed(), 2.0)


def test_return_to_launch_climbs_flies_home_and_lands(px4):
    server, drone = px4
    drone.param.set_param_float("RTL_RETURN_ALT", 3.5)
    assert server.autopilot.config.rtl_return_altitude_m == pytest.approx(3.5)
    drone.fly_up(2.0)
    home = drone.telemetry.home()
    north, east = 4.0, 3.0  # fly away with a reposition (MAVSDK's goto_location) to 4 m north, 3 m east
    lat = home.latitude_deg + math.degrees(north / 6371000.0)
    lon = home.longitude_deg + math.degrees(east / (6371000.0 * math.cos(math.radians(home.latitude_deg))))
    drone.action.goto_location(lat, lon, home.absolute_altitude_m + 2.0, 90.0)
    assert until(lambda: math.hypot(drone.ned().north_m - north, drone.ned().east_m - east) < 0.5, 15.0), drone.ned()
    drone.action.return_to_launch()
    assert until(lambda: drone.mode() == FlightMode.RETURN_TO_LAUNCH, 2.0)
    assert until(lambda: drone.ned().down_m < -3.2, 10.0), drone.ned()  # up to RTL_RETURN_ALT first
    assert until(lambda: not drone.telemetry.in_air(), 30.0), drone.ned()
    ned = drone.ned()
    assert math.hypot(ned.north_m, ned.east_m) < 0.6, ned  # down at home


def test_offboard_position_velocity_and_stop(px4):
    server, drone = px4
    off = drone.offboard
    drone.fly_up(2.0)
    with pytest.raises(OffboardError, match="NO_SETPOINT_SET"):  # MAVSDK's own rule, before PX4's
        off.start()
    off.set_position_ned(PositionNedYaw(2.0, 0.0, -2.5, 0.0))  # MAVSDK streams it at 20 Hz from now on
    with pytest.raises(OffboardError, match="COMMAND_DENIED"):  # PX4: not before a > 2 Hz stream has begun
        off.start()
    time.sleep(0.3)
    off.start()
    assert off.is_active() and until(lambda: drone.mode() == FlightMode.OFFBOARD, 2.0)
    assert until(lambda: abs(drone.ned().north_m - 2.0) < 0.3 and abs(drone.ned().down_m + 2.5) < 0.3, 10.0)
    off.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0))  # 1 m/s east
    assert until(lambda: drone.telemetry.velocity_ned().east_m_s > 0.7, 5.0)
    off.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 30.0))  # turn in place at 30 deg/s
    yaw0 = drone.telemetry.attitude_euler().yaw_deg
    assert until(lambda: abs(((drone.telemetry.attitude_euler().yaw_deg - yaw0) + 180) % 360 - 180) > 20, 5.0)
    home = drone.telemetry.home()  # a global setpoint: 1 m south, 2 m west of home, 3 m above it
    lat = home.latitude_deg - math.degrees(1.0 / 6371000.0)
    lon = home.longitude_deg - math.degrees(2.0 / (6371000.0 * math.cos(math.radians(home.latitude_deg))))
    off.set_position_global(PositionGlobalYaw(lat, lon, 3.0, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME))
    assert until(lambda: math.hypot(drone.ned().north_m + 1.0, drone.ned().east_m + 2.0) < 0.3
                 and abs(drone.ned().down_m + 3.0) < 0.3, 15.0), drone.ned()
    off.stop()
    assert until(lambda: drone.mode() == FlightMode.HOLD, 2.0) and not off.is_active()


def test_offboard_loss_fails_safe_to_hold(px4):
    """MAVSDK keeps streaming the last setpoint; when the stream stops (here the radio is cut for 1.5 s), PX4
    leaves OFFBOARD for its failsafe after COM_OF_LOSS_T and stays there when the link comes back."""
    server, drone = px4
    drone.fly_up(2.0)
    drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
    time.sleep(0.3)
    drone.offboard.start()
    assert until(lambda: drone.mode() == FlightMode.OFFBOARD, 2.0)
    server.set_link(False)
    time.sleep(1.5)
    assert server.autopilot.mode == "AUTO.LOITER"
    server.set_link(True)
    assert until(lambda: drone.mode() == FlightMode.HOLD, 3.0)
    assert drone.telemetry.in_air()


def test_parameters_get_and_set(px4):
    server, drone = px4
    p = drone.param
    assert p.get_param_float("MPC_LAND_SPEED") == pytest.approx(0.7)
    assert p.get_param_float("COM_OF_LOSS_T") == pytest.approx(0.5)
    assert p.get_param_int("SYSID_THISMAV") == 1
    assert p.get_param_int("COM_OBL_RC_ACT") == 5  # hold
    p.set_param_int("COM_OBL_RC_ACT", 4)  # land
    assert server.autopilot.config.failsafe == "land" and p.get_param_int("COM_OBL_RC_ACT") == 4
    p.set_param_float("COM_OF_LOSS_T", 1.0)
    assert server.autopilot.config.offboard_loss_timeout_s == pytest.approx(1.0)
    names = {q.name for q in p.get_all_params().float_params} | {q.name for q in p.get_all_params().int_params}
    assert set(server.PARAMS) <= names


def test_the_mavsdk_example_in_the_docs_runs():
    """docs/pilot.md's MAVSDK script, as a user copies it, against sim serve (its URL pointed at this test's port)."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "pilot.md").read_text()
    code = re.search(r"<!-- mavsdk-example -->\n```python\n(.*?)```", doc, re.S).group(1)
    port = free_udp_port()
    assert 'URL = "udpin://0.0.0.0:14540"' in code
    code = code.replace('URL = "udpin://0.0.0.0:14540"', f'URL = "udpin://127.0.0.1:{port}"')
    server = MavlinkServer(QuadrotorSim(world=None, seed=0),
                           ServerConfig(target=f"udp:127.0.0.1:{port}", bind_host="127.0.0.1")).start()
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        home = server.autopilot.home.copy()
        final = server.sim.true_state().position
    finally:
        server.stop()
    assert r.returncode == 0, (r.stdout + r.stderr)[-2000:]
    assert "in the air at" in r.stdout and "landed at home" in r.stdout
    assert server.autopilot.config.rtl_return_altitude_m == pytest.approx(4.0)
    assert math.hypot(*(final[:2] - home[:2])) < 0.6 and not server.sim.armed
