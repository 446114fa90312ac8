"""PX4Vehicle against `sim serve`'s MAVLink server (the real QuadrotorSim) on loopback UDP, in real time."""

import socket
import time

import numpy as np
import pytest

from udp_ports import free_udp_port
from trailnav.control.loop import PilotLoop, RateTimer
from trailnav.control.pilot import NAVIGATE, Pilot, PilotConfig
from trailnav.messages import Setpoint, TrailEstimate
from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig
from trailnav.sim.quadrotor import QuadrotorSim
from trailnav.vehicles.px4 import PX4Vehicle, TYPE_MASK_POSITION_YAW, parse_connection
from trailnav.vehicles.px4_params import encode_param_value
from pymavlink.dialects.v20 import common as mavlink

# These tests run the MAVLink link on the wall clock against PX4's real timing rules (0.5 s failsafe,
# 1 s link-loss detection); a starved CPU can miss a deadline, so a failure is retried twice.
pytestmark = pytest.mark.flaky(reruns=2, reruns_delay=1)

STRAIGHT = [0, 1, 0, 0, 1, 0]


@pytest.fixture
def link():
    port = free_udp_port()
    sim = QuadrotorSim(world=None, seed=0)
    server = MavlinkServer(sim, ServerConfig(target=f"udp:127.0.0.1:{port}", bind_host="127.0.0.1")).start()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    assert vehicle.wait_connected(5.0), "no telemetry from sim serve"
    yield server, vehicle, port
    vehicle.close()
    server.stop()


def run(loop, seconds, until=None, trail=True):
    timer = RateTimer(20)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = timer.wait()
        loop.tick(t, trail=TrailEstimate.from_raw(t, STRAIGHT) if trail else None)
        if until is not None and until():
            return True
    return until is None


def navigating(server, vehicle, **settings):
    pilot = Pilot(PilotConfig(takeoff_altitude_m=1.0, **settings))
    pilot.start()
    loop = PilotLoop(pilot, vehicle)
    assert run(loop, 15.0, until=lambda: pilot.mode == NAVIGATE), (pilot.mode, pilot.reason, list(vehicle.events))
    return pilot, loop


def test_parse_connection():
    assert parse_connection("udp:127.0.0.1:14540") == ("udpin:127.0.0.1:14540", {})
    assert parse_connection("udp::14540") == ("udpin:0.0.0.0:14540", {})
    assert parse_connection("udpout:10.0.0.2:14557") == ("udpout:10.0.0.2:14557", {})
    assert parse_connection("/dev/ttyTHS1:921600") == ("/dev/ttyTHS1", {"baud": 921600})
    assert parse_connection("/dev/ttyUSB0", baud=57600) == ("/dev/ttyUSB0", {"baud": 57600})
    from trailnav.errors import BadInputError
    for bad in ("udp:host", "bluetooth:1", "/dev/ttyS0:fast"):
        with pytest.raises(BadInputError):
            parse_connection(bad)


@pytest.mark.slow
def test_offboard_entry_sequence(link):
    server, vehicle, _ = link
    s = vehicle.state()
    assert s.mode == "AUTO.LOITER" and not s.armed and vehicle.target_system == 1
    pilot, loop = navigating(server, vehicle)
    reqs = [r for _, r, _ in loop.requests]
    assert reqs[0] == "offboard" and "arm" in reqs
    # setpoints flowed before OFFBOARD was asked for, as PX4 requires: it was never refused
    ap_events = [e for _, e in server.autopilot.events]
    assert ap_events.index("mode OFFBOARD") < ap_events.index("Armed")
    assert not any("not available" in e for e in ap_events)
    m = server.last_setpoint
    assert m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED and m.type_mask == TYPE_MASK_POSITION_YAW == 2552
    assert m.z < -0.5  # NED: up is negative
    st = vehicle.state()
    assert st.mode == "OFFBOARD" and st.armed and not st.landed
    assert st.position[2] > 0.6  # ENU again on our side
    assert vehicle.acks[mavlink.MAV_CMD_DO_SET_MODE].accepted
    assert vehicle.acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM].accepted
    assert vehicle.acks[mavlink.MAV_CMD_SET_MESSAGE_INTERVAL].accepted  # it asked for its telemetry rates
    assert server.rates_hz["LOCAL_POSITION_NED"] == pytest.approx(30.0)


def test_refusal_without_setpoints(link):
    server, vehicle, _ = link
    assert vehicle.set_offboard(wait_s=2.0) is False
    ack = vehicle.acks[mavlink.MAV_CMD_DO_SET_MODE]
    assert ack.name == "TEMPORARILY_REJECTED"
    time.sleep(1.2)  # a heartbeat later
    assert vehicle.state().mode == "AUTO.LOITER"
    assert any("Offboard is currently not available" in text for _, _, text in vehicle.statustext)


@pytest.mark.slow
def test_failsafe_on_silence(link):
    server, vehicle, _ = link
    navigating(server, vehicle)
    before = vehicle.state().position.copy()
    t_stop = time.monotonic()
    while server.autopilot.mode == "OFFBOARD" and time.monotonic() - t_stop < 3.0:
        time.sleep(0.01)
    waited = time.monotonic() - t_stop
    assert server.autopilot.mode == "AUTO.LOITER" and 0.4 <= waited <= 1.5, waited  # 0.5 s after the last
    deadline = time.monotonic() + 2.5
    while vehicle.state().mode != "AUTO.LOITER" and time.monotonic() < deadline:
        time.sleep(0.05)
    st = vehicle.state()
    assert st.mode == "AUTO.LOITER" and st.armed and not st.landed
    assert np.linalg.norm(st.position - before) < 1.5  # held near where the stream stopped
    assert any("offboard signal lost" in text for _, _, text in vehicle.statustext)


@pytest.mark.slow
def test_link_loss_noticed_and_survived(link):
    """With reclaim_offboard_after_link_loss asked for, the pilot takes OFFBOARD back after the link returns
    (by default PX4's failsafe keeps the vehicle: tests/vehicles/test_sim_serve*.py)."""
    server, vehicle, _ = link
    pilot, loop = navigating(server, vehicle, reclaim_offboard_after_link_loss=True)
    server.set_link(False)  # the radio goes quiet both ways
    t_cut = time.monotonic()
    assert run(loop, 3.0, until=lambda: not vehicle.connected)
    noticed = time.monotonic() - t_cut
    assert noticed <= 1.0, noticed
    assert any(e.startswith("link lost") for _, e in vehicle.events)
    run(loop, 0.3)
    assert pilot.fault == "vehicle link lost"
    time.sleep(0.5)  # PX4's failsafe takes over (no setpoints arrive)
    server.set_link(True)
    assert run(loop, 3.0, until=lambda: vehicle.connected)
    # asked to, the pilot takes OFFBOARD back from the link-loss failsafe and flies on
    assert run(loop, 6.0, until=lambda: pilot.mode == NAVIGATE and vehicle.state().mode == "OFFBOARD"
               and pilot.fault is None)
    assert [r for _, r, _ in loop.requests].count("offboard") >= 2
    assert vehicle.counters["link_losses"] == 1


def test_reconnects_to_a_restarted_autopilot(link):
    server, vehicle, port = link
    server.stop()
    deadline = time.monotonic() + 2.0
    while vehicle.connected and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not vehicle.connected
    # a fresh autopilot (new process, new source port, its clock restarted at 0)
    sim2 = QuadrotorSim(world=None, seed=1)
    sim2.reset(np.array([5.0, 0.0, 0.0]))
    server2 = MavlinkServer(sim2, ServerConfig(target=f"udp:127.0.0.1:{port}", bind_host="127.0.0.1")).start()
    try:
        assert vehicle.wait_connected(3.0)
        time.sleep(0.3)
        assert vehicle.state().position[0] == pytest.approx(5.0, abs=0.3)  # new data despite older timestamps
        vehicle.send(Setpoint(0.0, np.array([5.0, 0.0, 1.0]), 0.0))
        time.sleep(0.2)
        assert server2.counters["setpoints"] >= 1  # our packets reach the new peer
    finally:
        server2.stop()


def hostile_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


@pytest.mark.slow
def test_garbage_wrong_system_and_out_of_order_never_crash(link):
    server, vehicle, port = link
    pilot, loop = navigating(server, vehicle)
    rng = np.random.default_rng(0)
    evil = hostile_socket()
    impostor = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    old_clock = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # spoofs the autopilot with old timestamps

    def attack():
        evil.sendto(rng.integers(0, 256, 300, dtype=np.uint8).tobytes(), ("127.0.0.1", port))
        evil.sendto(b"\xfd" + rng.integers(0, 256, 40, dtype=np.uint8).tobytes(), ("127.0.0.1", port))
        evil.sendto(impostor.local_position_ned_encode(server._ms() + 10, 99, 99, -50, 0, 0, 0).pack(impostor),
                    ("127.0.0.1", port))
        evil.sendto(impostor.heartbeat_encode(2, 12, 129, 0, 4).pack(impostor), ("127.0.0.1", port))
        evil.sendto(old_clock.local_position_ned_encode(max(0, server._ms() - 2000), -77, -77, -30, 0, 0, 0)
                    .pack(old_clock), ("127.0.0.1", port))
        # and at the autopilot: garbage and commands for another system
        evil.sendto(rng.integers(0, 256, 200, dtype=np.uint8).tobytes(), ("127.0.0.1", server.port))
        evil.sendto(impostor.command_long_encode(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0,
                                                 0, 0).pack(impostor), ("127.0.0.1", server.port))

    timer = RateTimer(20)
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        t = timer.wait()
        attack()
        loop.tick(t, trail=TrailEstimate.from_raw(t, STRAIGHT))
        st = vehicle.state()
        assert abs(st.position[0]) < 30 and st.position[2] < 10  # never the impostor's or the stale numbers
    evil.close()
    assert vehicle.counters["wrong_system"] > 0 and vehicle.counters["out_of_order"] > 0
    assert vehicle.counters["bad_data"] > 0
    assert server.counters["wrong_system"] > 0 and server.counters["bad_data"] > 0
    assert server.autopilot.armed  # the disarm for system 7 was not obeyed
    assert pilot.mode == NAVIGATE and pilot.fault is None and vehicle.connected
    assert vehicle._thread.is_alive() and server._thread.is_alive()


def test_parameters_for_ground_stations(link):
    server, vehicle, _ = link
    vehicle._send(lambda m: m.param_request_list_send(1, 1))
    deadline = time.monotonic() + 2.0
    while len(vehicle.params) < len(server.PARAMS) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert vehicle.params["COM_OF_LOSS_T"] == pytest.approx(0.5) and vehicle.params["SYSID_THISMAV"] == 1
    vehicle._send(lambda m: m.param_set_send(1, 1, b"COM_OF_LOSS_T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    four = encode_param_value(4, mavlink.MAV_PARAM_TYPE_INT32)  # PX4 carries integers bytewise
    vehicle._send(lambda m: m.param_set_send(1, 1, b"COM_OBL_RC_ACT", four, mavlink.MAV_PARAM_TYPE_INT32))
    deadline = time.monotonic() + 2.0
    while vehicle.params.get("COM_OF_LOSS_T") != 1.0 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert server.autopilot.config.offboard_loss_timeout_s == 1.0 and server.autopilot.config.failsafe == "land"
    assert vehicle.params["COM_OF_LOSS_T"] == 1.0


def test_ground_station_handshake(link):
    server, vehicle, _ = link
    t = vehicle.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert vehicle.wait_ack(mavlink.MAV_CMD_REQUEST_MESSAGE, t, 2.0).accepted
    t = vehicle.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999.0)
    assert vehicle.wait_ack(mavlink.MAV_CMD_REQUEST_MESSAGE, t, 2.0).name == "UNSUPPORTED"
    t = vehicle.command(mavlink.MAV_CMD_DO_ORBIT, 0.0)  # something PX4 does but the simulator does not
    assert vehicle.wait_ack(mavlink.MAV_CMD_DO_ORBIT, t, 2.0).name == "UNSUPPORTED"
    t = vehicle.command(mavlink.MAV_CMD_DO_REPOSITION, 0.0)  # on the ground: refused, as PX4 refuses it
    assert vehicle.wait_ack(mavlink.MAV_CMD_DO_REPOSITION, t, 2.0).name == "DENIED"


@pytest.mark.slow
def test_a_stranger_that_sends_to_our_port_gets_none_of_our_setpoints(link):
    """pymavlink, listening, answers every address that ever sent it a datagram; ours answers the autopilot."""
    server, vehicle, port = link
    pilot, loop = navigating(server, vehicle)
    stranger = hostile_socket()
    stranger.settimeout(0.05)
    stranger.sendto(np.random.default_rng(1).integers(0, 256, 64, dtype=np.uint8).tobytes(), ("127.0.0.1", port))
    impostor = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
    stranger.sendto(impostor.heartbeat_encode(2, 12, 129, 0, 4).pack(impostor), ("127.0.0.1", port))
    sent_before = server.counters["setpoints"]
    received = 0
    timer = RateTimer(20)
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        t = timer.wait()
        loop.tick(t, trail=TrailEstimate.from_raw(t, STRAIGHT))
        try:
            while stranger.recv(2048):
                received += 1
        except (socket.timeout, BlockingIOError):
            pass
    stranger.close()
    assert server.counters["setpoints"] - sent_before > 20  # the autopilot still gets them all
    assert received == 0 and pilot.mode == NAVIGATE


@pytest.mark.slow
@pytest.mark.parametrize("attack", ["fragments", "spoofed_id"])
def test_fragments_or_a_spoofed_autopilot_id_neither_starve_the_state_nor_draw_our_setpoints(link, attack):
    """MAVLink never spans datagrams, but pymavlink's parser joined a stranger's 2-byte fragment to the
    autopilot's next datagram (the pilot hovered: "no vehicle state"); and a stranger speaking as system 1
    drew our setpoints to itself (the autopilot's offboard-loss failsafe would fire)."""
    server, vehicle, port = link
    pilot, loop = navigating(server, vehicle)
    stranger = hostile_socket()
    stranger.setblocking(False)
    spoof = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    got = 0
    sent_before = server.counters["setpoints"]
    timer = RateTimer(20)
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        t = timer.wait()
        for _ in range(5):  # spread over the tick, so that some land just before the autopilot's datagrams
            stranger.sendto(b"\xfd\x10" if attack == "fragments" else
                            spoof.statustext_encode(6, b"hi").pack(spoof), ("127.0.0.1", port))
            time.sleep(0.008)
        loop.tick(t, trail=TrailEstimate.from_raw(t, STRAIGHT))
        try:
            while stranger.recv(4096):
                got += 1
        except BlockingIOError:
            pass
    stranger.close()
    assert got == 0 and server.counters["setpoints"] - sent_before >= 30
    assert pilot.mode == NAVIGATE and pilot.fault is None and vehicle.connected


def test_each_message_is_credited_to_the_datagram_it_came_in():
    """pymavlink reads the next datagram before it parses the rest of the last one: the autopilot's second
    message of a datagram was credited to whoever sent next, who then got our setpoints."""
    port = free_udp_port()
    vehicle = PX4Vehicle(f"udp:127.0.0.1:{port}")
    ap, stranger = hostile_socket(), hostile_socket()
    m = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        peers = set()
        for i in range(60):
            ap.sendto(m.heartbeat_encode(2, 12, 129, 0, 4).pack(m) + m.attitude_encode(i, 0, 0, 0, 0, 0, 0).pack(m),
                      ("127.0.0.1", port))
            stranger.sendto(b"hello garbage", ("127.0.0.1", port))
            time.sleep(0.01)
            peers.add(vehicle._peer)
        assert peers - {None} == {ap.getsockname()}
        assert vehicle.counters["received"] >= 100  # both messages of each datagram were read
    finally:
        vehicle.close()
        ap.close()
        stranger.close()
