"""PX4's custom-mode encoding, checked against pymavlink's own PX4 table."""

import pytest
from pymavlink import mavutil

from trailnav.vehicles.px4_modes import base_mode, custom_mode, decode_custom_mode, encode_mode


def test_offboard_main_mode_in_bits_16_to_23():
    assert encode_mode("OFFBOARD") == (6, 0)
    assert custom_mode("OFFBOARD") == 6 << 16 == 393216
    assert custom_mode("AUTO.LOITER") == (4 << 16) | (3 << 24)
    assert custom_mode("AUTO.LAND") == (4 << 16) | (6 << 24)


@pytest.mark.parametrize("name,ours", [("MANUAL", "MANUAL"), ("POSCTL", "POSCTL"), ("ALTCTL", "ALTCTL"),
                                       ("OFFBOARD", "OFFBOARD"), ("LOITER", "AUTO.LOITER"), ("LAND", "AUTO.LAND"),
                                       ("TAKEOFF", "AUTO.TAKEOFF"), ("RTL", "AUTO.RTL"), ("MISSION", "AUTO.MISSION")])
def test_agrees_with_pymavlink(name, ours):
    flags, main, sub = mavutil.px4_map[name]
    assert encode_mode(ours) == (main, sub)
    assert decode_custom_mode((main << 16) | (sub << 24)) == ours
    assert base_mode(ours, armed=False) & 1  # custom mode flag
    assert bool(base_mode(ours, armed=True) & 128)
    assert not base_mode(ours, armed=False) & 128


def test_unknown():
    with pytest.raises(ValueError):
        encode_mode("WARP")
    assert decode_custom_mode(99 << 16).startswith("UNKNOWN")


def test_body_frame_velocity_flies_along_the_true_nose_with_a_drifted_heading():
    """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED: PX4 rotates it by its estimated heading into its
    (estimated) local frame; flown on that estimate, 'forward' is where the nose really points, whatever the
    heading error. Without the estimate in the rotation the vehicle would fly 0.5 rad off its nose."""
    import math

    import numpy as np
    from pymavlink.dialects.v20 import common as mavlink

    from trailnav.sim.mavlink_server import MavlinkServer, ServerConfig
    from trailnav.sim.quadrotor import QuadrotorConfig, QuadrotorSim

    sim = QuadrotorSim(world=None, config=QuadrotorConfig(pos_drift_mps=0.0, yaw_drift_rad_per_s=0.0), seed=0)
    sim.reset(np.zeros(3), 0.0)
    sim._odo_yaw_err = 0.5  # the estimated heading is 0.5 rad left of the true one
    server = MavlinkServer(sim, ServerConfig(bind_host="127.0.0.1"))  # not started: messages are handed to it
    ap = server.autopilot
    try:
        def send(frame, mask, pos=(0, 0, 0), vel=(0, 0, 0)):
            server._setpoint(mavlink.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, *pos, *vel, 0, 0, 0, 0, 0))

        # type_mask bits: 1-4 position, 8-32 velocity, 64-256 acceleration, 1024 yaw, 2048 yaw rate (set = ignore);
        # both setpoints give a yaw rate of 0: keep the heading
        position_only, velocity_only = 8 | 16 | 32 | 448 | 1024, 1 | 2 | 4 | 448 | 1024
        for _ in range(10):
            send(mavlink.MAV_FRAME_LOCAL_NED, position_only, pos=(0, 0, -2.0))
            ap.step(0.05)
        assert ap.command_mode("OFFBOARD")[0] == 0 and ap.command_arm(True)[0] == 0
        for _ in range(100):  # climb to 2 m
            send(mavlink.MAV_FRAME_LOCAL_NED, position_only, pos=(0, 0, -2.0))
            ap.step(0.05)
        for _ in range(100):  # 5 s forward at 1 m/s, FRD
            send(mavlink.MAV_FRAME_BODY_NED, velocity_only, vel=(1.0, 0, 0))
            ap.step(0.05)
        st = sim.true_state()
        course = math.atan2(st.velocity[1], st.velocity[0])
        assert np.linalg.norm(st.velocity[:2]) > 0.7
        assert abs(course - st.yaw) < math.radians(6)
    finally:
        server.sock.close()
        sim.close()
