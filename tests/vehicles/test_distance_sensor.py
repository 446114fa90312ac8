"""The downward range finder over MAVLink: DISTANCE_SENSOR parsed into VehicleState.range_m by PX4Vehicle (the real
pymavlink on loopback UDP), and `sim serve` sending it from the simulated Lidar Lite end to end."""

import os
import time

os.environ.setdefault("MAVLINK20", "1")  # DISTANCE_SENSOR's signal_quality is a MAVLink 2 extension

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from udp_ports import free_udp_port  # noqa: E402
from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig  # noqa: E402
from trailnav.sim.quadrotor import QuadrotorSim  # noqa: E402
from trailnav.vehicles.px4 import RANGE_STALE_S, PX4Vehicle  # noqa: E402

mavlink = mavutil.mavlink

# Real-time links on a shared CPU: a starved process can miss a deadline, so a failure is retried.
pytestmark = pytest.mark.flaky(reruns=2, reruns_delay=1)

DOWN, FORWARD = mavlink.MAV_SENSOR_ROTATION_PITCH_270, mavlink.MAV_SENSOR_ROTATION_NONE


def wait_for(pred, timeout=2.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


class FakeAutopilot:
    """A PX4-looking sender made with pymavlink: HEARTBEAT, pose telemetry and DISTANCE_SENSOR messages."""

    def __init__(self, port):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        self.ms = 1000

    def tick(self):
        self.ms += 20
        m = self.conn.mav
        m.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY)
        m.local_position_ned_send(self.ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0)
        m.attitude_send(self.ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def distance(self, cm, orientation=DOWN, quality=100, lo=5, hi=4000, ms=None):
        self.ms += 1
        self.conn.mav.distance_sensor_send(self.ms if ms is None else ms, lo, hi, cm,
                                           mavlink.MAV_DISTANCE_SENSOR_LASER, 0, orientation, 2,
                                           signal_quality=quality)

    def close(self):
        self.conn.close()


@pytest.fixture
def fake():
    port = free_udp_port()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    ap = FakeAutopilot(port)
    try:
        assert wait_for(lambda: (ap.tick(), vehicle.state() is not None and vehicle.connected)[1], 5.0)
        yield ap, vehicle
    finally:
        ap.close()
        vehicle.close()


def range_becomes(ap, vehicle, want, send):
    def check():
        ap.tick()
        send()
        r = vehicle.state().range_m
        return r == want if want is None or r is None else abs(r - want) < 1e-9
    return wait_for(check, 2.0)


def test_distance_sensor_parsed_into_range_m(fake):
    ap, vehicle = fake
    assert vehicle.state().range_m is None  # no sensor heard yet
    assert range_becomes(ap, vehicle, 1.73, lambda: ap.distance(173))  # centimetres -> metres
    # a forward-looking sensor is not the ground distance: the downward reading stays
    for _ in range(5):
        ap.distance(50, orientation=FORWARD)
        time.sleep(0.02)
    assert vehicle.state().range_m == pytest.approx(1.73)
    assert range_becomes(ap, vehicle, None, lambda: ap.distance(4001))  # over max_distance: no reading
    assert range_becomes(ap, vehicle, 2.5, lambda: ap.distance(250))
    assert range_becomes(ap, vehicle, None, lambda: ap.distance(3))  # under min_distance
    assert range_becomes(ap, vehicle, 2.5, lambda: ap.distance(250))
    assert range_becomes(ap, vehicle, None, lambda: ap.distance(250, quality=1))  # flagged invalid
    assert range_becomes(ap, vehicle, 3.0, lambda: ap.distance(300))


def test_range_goes_stale_and_old_readings_are_dropped(fake):
    ap, vehicle = fake
    assert range_becomes(ap, vehicle, 2.0, lambda: ap.distance(200))
    t_last = time.monotonic()  # (the last reading was sent just before)
    before = vehicle.counters["out_of_order"]
    ap.distance(900, ms=5)  # older than what we have: reordered, not news
    assert wait_for(lambda: vehicle.counters["out_of_order"] > before)
    assert vehicle.state().range_m == pytest.approx(2.0)
    # the pose stream goes on, the range finder falls silent: after RANGE_STALE_S there is no reading
    assert wait_for(lambda: (ap.tick(), vehicle.state().range_m is None)[1], 3.0)
    assert RANGE_STALE_S - 0.05 <= time.monotonic() - t_last <= RANGE_STALE_S + 0.5


@pytest.mark.slow
def test_sim_serve_sends_the_simulated_lidar_end_to_end():
    port = free_udp_port()
    sim = QuadrotorSim(world=None, seed=0)
    server = MavlinkServer(sim, ServerConfig(target=f"udp:127.0.0.1:{port}", bind_host="127.0.0.1")).start()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    try:
        assert vehicle.wait_connected(5.0)
        # it asks for the range finder's stream along with its telemetry, and the stand-in grants it
        assert wait_for(lambda: server.rates_hz["DISTANCE_SENSOR"] == pytest.approx(20.0), 3.0)
        time.sleep(0.3)
        assert vehicle.state().range_m is None  # resting on the ground: under the Lidar's 5 cm minimum
        assert vehicle.arm(wait_s=2.0)
        assert vehicle.command(mavlink.MAV_CMD_NAV_TAKEOFF) is not None  # climbs MIS_TAKEOFF_ALT, 2.5 m
        assert wait_for(lambda: server.autopilot.mode == "AUTO.LOITER" and sim.true_state().position[2] > 2.3, 10.0)
        time.sleep(1.0)
        got = []
        for _ in range(20):
            s = vehicle.state()
            if s.range_m is not None:
                truth = sim.true_state()
                got.append(s.range_m - (truth.position[2] - 0.05))  # the sensor sits 5 cm under the body
            time.sleep(0.05)
        assert len(got) >= 18  # hovering over flat ground: a reading nearly every time (1 % random dropouts)
        assert abs(np.mean(got)) < 0.05 and np.max(np.abs(got)) < 0.15
        assert server.rangefinder.stats()["readings"] > 100  # sampled at 100 Hz while flying
    finally:
        vehicle.close()
        server.stop()
