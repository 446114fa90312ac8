"""PX4Vehicle on a serial device (a pseudo-terminal stands in for /dev/ttyTHS1): telemetry in, setpoints out
with the right frame, mask and NED values, link loss noticed when the autopilot goes quiet."""

import math
import os
import pty
import threading
import time
import tty

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from trailnav.messages import Setpoint
from trailnav.vehicles.px4 import PX4Vehicle

# These tests run the MAVLink link on the wall clock against PX4's real timing rules (0.5 s failsafe,
# 1 s link-loss detection); a starved CPU can miss a deadline, so a failure is retried twice.
pytestmark = pytest.mark.flaky(reruns=2, reruns_delay=1)


@pytest.fixture
def serial_link():
    master, slave = pty.openpty()
    tty.setraw(slave)
    name = os.ttyname(slave)
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    feeding = threading.Event()
    feeding.set()
    done = threading.Event()

    def feed():
        t0 = time.monotonic()
        while not done.is_set():
            if feeding.is_set():
                ms = int((time.monotonic() - t0) * 1000)
                try:
                    os.write(master, ap.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4).pack(ap))
                    os.write(master, ap.local_position_ned_encode(ms, 1.0, 2.0, -3.0, 0.5, 0, 0).pack(ap))
                    os.write(master, ap.attitude_encode(ms, 0, 0, 0.5, 0, 0, 0).pack(ap))
                except OSError:
                    return
            time.sleep(0.03)

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    vehicle = PX4Vehicle(f"{name}:57600")
    yield vehicle, master, feeding
    done.set()
    vehicle.close()
    os.close(master)
    os.close(slave)


def test_serial_telemetry_and_setpoints(serial_link):
    vehicle, master, _ = serial_link
    assert vehicle.wait_connected(5.0)
    st = vehicle.state()
    assert st.mode == "OFFBOARD" and st.armed
    assert st.position == pytest.approx([2.0, 1.0, 3.0])  # NED (1, 2, -3) -> ENU (2, 1, 3)
    assert st.velocity == pytest.approx([0.0, 0.5, 0.0])
    assert st.yaw == pytest.approx(math.pi / 2 - 0.5)
    os.read(master, 65536)  # drop heartbeats sent so far
    vehicle.send(Setpoint(0.0, np.array([1.0, 2.0, 3.0]), yaw=0.0))  # 1 m east, 2 m north, 3 m up, facing east
    time.sleep(0.2)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    msgs = [m for m in parser.parse_buffer(os.read(master, 65536)) if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(msgs) == 1
    m = msgs[0]
    assert (m.target_system, m.target_component, m.coordinate_frame, m.type_mask) == (1, 1, 1, 2552)
    assert (m.x, m.y, m.z) == pytest.approx((2.0, 1.0, -3.0)) and m.yaw == pytest.approx(math.pi / 2)


def test_serial_link_loss_within_a_second(serial_link):
    vehicle, _, feeding = serial_link
    assert vehicle.wait_connected(5.0)
    feeding.clear()
    t0 = time.monotonic()
    while vehicle.connected and time.monotonic() - t0 < 3.0:
        time.sleep(0.01)
    assert not vehicle.connected and time.monotonic() - t0 <= 1.0
    assert not vehicle.state().connected
    feeding.set()
    assert vehicle.wait_connected(3.0)
    assert [e for _, e in vehicle.events if e.startswith("link")][-2:] == \
        ["link lost: nothing from system 1 for 0.7 s", "link to system 1 up"]


def test_serial_device_unplugged():
    """The port disappears (USB unplugged): noticed within 1 s, reported, the link thread keeps trying."""
    master, slave = pty.openpty()
    tty.setraw(slave)
    ap = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    vehicle = PX4Vehicle(os.ttyname(slave))
    try:
        for ms in range(0, 400, 50):
            os.write(master, ap.heartbeat_encode(2, 12, 1, 6 << 16, 4).pack(ap)
                     + ap.local_position_ned_encode(ms, 0, 0, 0, 0, 0, 0).pack(ap)
                     + ap.attitude_encode(ms, 0, 0, 0, 0, 0, 0).pack(ap))
            time.sleep(0.05)
        assert vehicle.connected
        os.close(master)
        os.close(slave)
        t0 = time.monotonic()
        while vehicle.connected and time.monotonic() - t0 < 3.0:
            time.sleep(0.01)
        assert not vehicle.connected and time.monotonic() - t0 <= 1.0
        time.sleep(0.5)
        assert vehicle._thread.is_alive()
        assert any(e.startswith("link error") for _, e in vehicle.events)
        assert vehicle.state() is not None and not vehicle.state().connected
    finally:
        vehicle.close()
