"""`trailnav sim serve` as a subprocess: PX4's telemetry rates and mode encoding, seen by a plain pymavlink
ground client, and the clear error for a bad address."""

import os
import subprocess
import sys
import time

import pytest

from pymavlink import mavutil

from udp_ports import free_udp_port

# These tests run the MAVLink link on the wall clock against PX4's real timing rules (0.5 s failsafe,
# 1 s link-loss detection); a starved CPU can miss a deadline, so a failure is retried twice.
pytestmark = pytest.mark.flaky(reruns=2, reruns_delay=1)


@pytest.mark.slow
def test_serve_speaks_px4_at_px4_rates():
    port = free_udp_port()
    env = {**os.environ, "MAVLINK20": "1"}
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    proc = subprocess.Popen([sys.executable, "-m", "trailnav", "sim", "serve", "--mavlink", f"udp:127.0.0.1:{port}",
                             "--bind-host", "127.0.0.1", "--duration", "30", "--quiet"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=30)
        assert hb is not None, proc.stderr.read() if proc.poll() is not None else "no heartbeat"
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert (hb.custom_mode >> 16) & 0xFF == 4 and (hb.custom_mode >> 24) == 3  # AUTO.LOITER (Hold)
        assert gcs.flightmode == "LOITER"  # pymavlink's own PX4 decoding agrees
        for _ in range(10000):  # drain what queued up while we waited, so the window below counts live traffic
            if gcs.recv_match(blocking=False) is None:
                break
        stamps = {"ATTITUDE": [], "LOCAL_POSITION_NED": []}
        heartbeats = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            m = gcs.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            if m.get_type() in stamps:
                stamps[m.get_type()].append(m.time_boot_ms)
            heartbeats += m.get_type() == "HEARTBEAT"
        # rates from the sender's own clock (time_boot_ms), immune to our reading delays
        rate = {k: (len(v) - 1) / ((v[-1] - v[0]) / 1000.0) for k, v in stamps.items()}
        assert 2 <= heartbeats <= 4  # 1 Hz
        assert 35 <= rate["ATTITUDE"] <= 52
        assert 22 <= rate["LOCAL_POSITION_NED"] <= 31
        # a ground tool can change a stream's rate (MAV_CMD_SET_MESSAGE_INTERVAL, microseconds)
        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, 100000, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack is not None and ack.command == 511 and ack.result == 0
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 2.0:
            m = gcs.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
            n += m is not None
        assert 7 <= n / 2.0 <= 12
        # a ground tool's arming request is answered (on the ground in Hold: allowed)
        gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert ack is not None and ack.command == 400 and ack.result == 0
    finally:
        proc.terminate()
        proc.wait(10)
        gcs.close()


@pytest.mark.slow
def test_serve_bad_address():
    r = subprocess.run([sys.executable, "-m", "trailnav", "sim", "serve", "--mavlink", "udp:nowhere",
                        "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1].startswith("error: --mavlink 'udp:nowhere'")


@pytest.mark.slow
@pytest.mark.parametrize("args,message", [
    (["--duration", "-5"], "error: --duration must be >= 0 s"),
    (["--mavlink", "tcp:127.0.0.1:5760", "--duration", "1"], "error: --mavlink 'tcp:127.0.0.1:5760': the simulator"),
])
def test_serve_bad_options_are_one_line_errors(args, message):
    r = subprocess.run([sys.executable, "-m", "trailnav", "sim", "serve", *args], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith(message), r.stderr[-500:]
