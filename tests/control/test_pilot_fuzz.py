"""Whatever arrives, the pilot never raises and never sends a non-finite setpoint."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trailnav.control.frames import quat_from_yaw
from trailnav.control.pilot import Pilot, PilotConfig
from trailnav.messages import Detection, Detections, Obstacles, TeleopCommand, TrailEstimate, VehicleState

weird = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-5, 5))
prob = st.one_of(st.floats(0, 1), st.just(math.nan), st.just(0.0))
modes = st.sampled_from(["OFFBOARD", "AUTO.LOITER", "POSCTL", "UNKNOWN", "AUTO.LAND"])


@st.composite
def inputs(draw, t):
    state = draw(st.one_of(st.none(), st.builds(
        lambda x, y, z, yaw, mode, armed, landed, conn, lag: VehicleState(
            t - lag, np.array([x, y, z]), np.zeros(3), quat_from_yaw(yaw) if math.isfinite(yaw) else
            np.array([math.nan, 0, 0, 0]), armed, mode, conn, landed),
        weird, weird, weird, weird, modes, st.booleans(), st.booleans(), st.booleans(), st.floats(0, 1))))
    trail = draw(st.one_of(st.none(), st.builds(lambda p, lag: TrailEstimate.from_raw(t - lag, p),
                                                st.lists(prob, min_size=6, max_size=6), st.floats(-0.1, 1))))
    det = draw(st.one_of(st.none(), st.builds(
        lambda p, h, H, name: Detections(t, (Detection(14, name, p, 0, 0, 10, h),), 640, H),
        prob, weird, st.integers(0, 720), st.sampled_from(["person", "dog", "car"]))))
    obs = draw(st.one_of(st.none(), st.builds(lambda d: Obstacles(t, d), weird)))
    tele = draw(st.one_of(st.none(), st.builds(
        lambda a, b, c, d, e, f, g: TeleopCommand(t, a, b, c, d, e, f, g), weird, weird, weird, weird,
        st.booleans(), st.booleans(), st.booleans())))
    return state, trail, det, obs, tele


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(st.data())
def test_pilot_never_crashes(data):
    p = Pilot(PilotConfig(offboard_warmup_s=0.0))
    p.start()
    for i in range(16):
        t = 0.05 * i
        if i == 10:
            p.land()
        state, trail, det, obs, tele = data.draw(inputs(t))
        sp = p.step(t, state, trail, det, obs, tele)
        if sp is not None:
            assert np.all(np.isfinite(sp.position)) and math.isfinite(sp.yaw), (sp, p.mode, p.reason)
        assert p.mode in ("idle", "arming", "takeoff", "navigate", "hover", "land", "landed")
