"""redtail's APM rover RC drive against an ArduPilot-speaking peer on loopback (real MAVLink on the wire)."""

import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from udp_ports import free_udp_port
from trailnav.control.loop import PilotLoop, RateTimer
from trailnav.control.pilot import NAVIGATE, Pilot, PilotConfig
from trailnav.control.rover import PRESETS
from trailnav.control.steering import SteeringConfig
from trailnav.messages import TrailEstimate
from trailnav.vehicles.apm_rover import APMRoverRC

# These tests run the MAVLink link on the wall clock against PX4's real timing rules (0.5 s failsafe,
# 1 s link-loss detection); a starved CPU can miss a deadline, so a failure is retried twice.
pytestmark = pytest.mark.flaky(reruns=2, reruns_delay=1)

ROT_L = [0.932, 0.060, 0.006, 0.080, 0.848, 0.071]


class FakeArduRover:
    """Heartbeats as an ArduPilot Rover, answers parameter reads and mode/arm commands, records overrides."""

    def __init__(self, port, params):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.dest = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.params, self.set_params, self.overrides = dict(params), {}, []
        self.mode, self.armed = 4, False  # HOLD, disarmed
        self.stop = False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def send(self, msg):
        self.sock.sendto(msg.pack(self.mav), self.dest)

    def run(self):
        t0, next_hb = time.monotonic(), 0.0
        while not self.stop:
            now = time.monotonic()
            ms = int((now - t0) * 1000)
            if now >= next_hb:
                self.send(self.mav.heartbeat_encode(10, 3, 1 | (128 if self.armed else 0), self.mode, 4))
                next_hb = now + 0.2
            self.send(self.mav.local_position_ned_encode(ms, 0, 0, 0, 0, 0, 0))
            self.send(self.mav.attitude_encode(ms, 0, 0, 0, 0, 0, 0))
            try:
                data, _ = self.sock.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            for m in self.parser.parse_buffer(data) or []:
                t = m.get_type()
                if t == "PARAM_REQUEST_READ" and m.param_id in self.params:
                    self.send(self.mav.param_value_encode(m.param_id.encode(), self.params[m.param_id], 6, 4, 0))
                elif t == "PARAM_SET":
                    self.set_params[m.param_id] = m.param_value
                elif t == "RC_CHANNELS_OVERRIDE":
                    self.overrides.append((m.chan1_raw, m.chan2_raw, m.chan3_raw))
                elif t == "COMMAND_LONG":
                    if m.command == mavlink.MAV_CMD_DO_SET_MODE:
                        self.mode = int(m.param2)
                    elif m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                        self.armed = m.param1 > 0.5
                    self.send(self.mav.command_ack_encode(m.command, 0, 0, 0, 255, 191))

    def close(self):
        self.stop = True
        self.thread.join(2)
        self.sock.close()


@pytest.fixture
def rover():
    port = free_udp_port()
    vehicle = APMRoverRC(f"udp:127.0.0.1:{port}", rc=PRESETS["nomad"])
    fake = FakeArduRover(port, {"RC1_TRIM": 1510.0, "RC1_DZ": 30.0, "RC3_TRIM": 1500.0, "RC3_DZ": 30.0})
    yield vehicle, fake
    vehicle.close()
    fake.close()


def test_rover_rc_override_drive(rover):
    vehicle, fake = rover
    assert vehicle.wait_connected(5.0)
    assert vehicle.state().mode == "HOLD"
    pilot = Pilot(PilotConfig(control_mode="MANUAL", takeoff_altitude_m=0.0,
                              steering=SteeringConfig(beta1_deg=15, beta2_deg=15)))
    pilot.start()
    loop = PilotLoop(pilot, vehicle)
    timer = RateTimer(20)
    end = time.monotonic() + 6.0
    while time.monotonic() < end and not (pilot.mode == NAVIGATE and len(fake.overrides) > 5):
        t = timer.wait()
        loop.tick(t, trail=TrailEstimate.from_raw(t, ROT_L))
    assert pilot.mode == NAVIGATE and fake.mode == 0 and fake.armed  # MANUAL, armed: redtail's sequence
    assert fake.set_params.get("SYSID_MYGCS") == 255.0
    assert vehicle.rc_config().steer_trim == 1510  # trims read from the autopilot
    # nomad, beta 15, rot_l: (1578, 1762) with trim 1500; the FCU's trim 1510 shifts steering by 10
    assert fake.overrides[-1] == (1588, 65535, 1762)
    # a stop sends the trims
    loop.tick(timer.wait(), trail=None)  # the estimate is now stale...
    time.sleep(0.6)
    loop.tick(timer.wait(), trail=None)  # ...for over 0.5 s: fault, stop
    time.sleep(0.1)
    assert pilot.fault.startswith("no trail estimate") and fake.overrides[-1] == (1510, 65535, 1500)


def test_rover_end_of_run_holds(rover):
    vehicle, fake = rover
    assert vehicle.wait_connected(5.0)
    assert vehicle.state().landed  # always on the ground
    vehicle.land(wait_s=2.0)
    time.sleep(0.3)
    assert fake.mode == 4  # HOLD


def test_rover_releases_the_sticks_when_the_mode_changes(rover):
    vehicle, fake = rover
    assert vehicle.wait_connected(5.0)
    fake.mode = 0
    time.sleep(0.5)
    vehicle.send_command((1.0, 0.0), True)
    time.sleep(0.1)
    assert fake.overrides[-1] == (1510, 65535, 1770)  # straight: the trim only; throttle 1500 + 30 + 240
    fake.mode = 4  # the operator switched to HOLD
    time.sleep(0.5)
    vehicle.send_command((1.0, 0.0), True)
    vehicle.send_command((1.0, 0.0), True)
    time.sleep(0.1)
    assert fake.overrides[-1] == (0, 0, 0) and len([o for o in fake.overrides if o == (0, 0, 0)]) == 1
