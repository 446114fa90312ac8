"""`sim serve`'s real-time clock (after a stall, a paused process, a starved CPU or a burst of garbage, simulated
time slips and then follows the wall clock again; it never runs ahead of it), its telemetry address and its
garbage filter."""

import time

import pytest

from udp_ports import free_udp_port
from trailnav.errors import BadInputError
from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig, parse_address
from trailnav.sim.quadrotor import QuadrotorSim


def test_after_a_stall_simulated_time_slips_and_never_runs_ahead_of_the_wall_clock():
    sim = QuadrotorSim(world=None, seed=0)
    server = MavlinkServer(sim, ServerConfig(target=f"udp:127.0.0.1:{free_udp_port()}", bind_host="127.0.0.1"))
    stalled, marks = [], {}

    def on_tick(srv):
        now = time.monotonic()
        if not stalled and sim.t >= 0.3:
            stalled.append(now)
            time.sleep(0.8)  # the process stops for 0.8 s (kill -STOP, a swap storm)
            marks["after"] = (time.monotonic(), sim.t)

    try:
        t0, s0 = time.monotonic(), sim.t
        server.run(duration=2.5, on_tick=on_tick)
        wall, simulated = time.monotonic() - t0, sim.t - s0
    finally:
        server.sock.close()
    assert stalled, "the stall never happened"
    # never ahead of the wall clock; behind it by about the stall (less what it catches up, 50 ms)
    assert simulated <= wall + 0.05, (simulated, wall)
    assert simulated >= wall - 0.8 - 0.5, (simulated, wall)  # a loaded CPU may add slips of its own
    # and after the stall it follows the wall clock (the bug ran it ~10x fast, 50 ms per 5 ms tick)
    t_after, s_after = marks["after"]
    rate = (sim.t - s_after) / (time.monotonic() - t_after)
    assert 0.7 < rate <= 1.1, rate


@pytest.mark.parametrize("address,message", [
    ("tcp:127.0.0.1:5760", "over UDP only"),
    ("udp:nosuchhost.invalid:14540", "cannot resolve 'nosuchhost.invalid'"),
    ("udp:127.0.0.1:0", "expected udp:HOST:PORT"),
])
def test_a_telemetry_address_it_cannot_send_to_is_a_one_line_error(address, message):
    with pytest.raises(BadInputError, match=message):
        parse_address(address, resolve=True)
    with pytest.raises(BadInputError, match=message):
        MavlinkServer(QuadrotorSim(world=None, seed=0), ServerConfig(target=address, bind_host="127.0.0.1"))


def test_a_host_name_is_looked_up_once():
    assert parse_address("udp:localhost:14540", resolve=True) == ("127.0.0.1", 14540)
    assert parse_address("udpout:10.0.0.2:14550") == ("10.0.0.2", 14550)


def test_garbage_that_parses_as_an_unknown_message_is_bad_data_and_makes_no_peer():
    import numpy as np
    from pymavlink.dialects.v20 import common as mavlink

    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    rng = np.random.default_rng(1)
    unknown = None
    while unknown is None:  # random bytes after a MAVLink 2 magic: now and then a frame of an unknown id
        for m in parser.parse_buffer(b"\xfd" + rng.integers(0, 256, 40, dtype=np.uint8).tobytes()) or []:
            if m.get_type().startswith("UNKNOWN_"):
                unknown = m
    server = MavlinkServer(QuadrotorSim(world=None, seed=0), ServerConfig(bind_host="127.0.0.1"))
    try:
        server._handle(unknown, ("127.0.0.1", 40000))
        assert server.counters["bad_data"] == 1 and server.counters["received"] == 0
        assert ("127.0.0.1", 40000) not in server.wire.peers  # telemetry is not sent to a garbage sender
    finally:
        server.sock.close()
