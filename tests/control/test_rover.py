"""redtail's rover RC override against the spec's worked values (section 10, beta = 15)."""

import pytest

from trailnav.control.rover import CHAN_NOCHANGE, PRESETS, rc_channels, rc_override
from trailnav.control.steering import SteeringConfig, body_command, turn_angle
from trailnav.messages import TrailEstimate

VECTORS = {
    "rot_l": [0.932, 0.060, 0.006, 0.080, 0.848, 0.071],
    "rot_c": [0.040, 0.958, 0.001, 0.488, 0.375, 0.135],
    "rot_r": [0.000, 0.027, 0.971, 0.036, 0.407, 0.555],
    "tran_l": [0.011, 0.988, 0.000, 0.981, 0.008, 0.009],
    "tran_r": [0.000, 0.855, 0.144, 0.013, 0.031, 0.954],
}
EXPECT = {  # (steer ch1, throttle ch3): nomad / aion
    "rot_l": ((1578, 1762), (1590, 1704)), "rot_c": ((1550, 1768), (1555, 1709)),
    "rot_r": ((1394, 1751), (1375, 1696)), "tran_l": ((1581, 1762), (1593, 1704)),
    "tran_r": ((1414, 1760), (1400, 1702)),
}


@pytest.mark.parametrize("name", list(VECTORS))
def test_presets(name):
    a = turn_angle(TrailEstimate.from_raw(0.0, VECTORS[name]), SteeringConfig(beta1_deg=15, beta2_deg=15))
    lin, ang = body_command(a)
    assert rc_override(lin, ang, PRESETS["nomad"]) == EXPECT[name][0]
    assert rc_override(lin, ang, PRESETS["aion"]) == EXPECT[name][1]


def test_zero_command_is_trim():
    assert rc_override(0.0, 0.0) == (1500, 1500)
    ch = rc_channels(0.0, 0.0)
    assert ch[0] == 1500 and ch[2] == 1500 and ch[1] == ch[3] == CHAN_NOCHANGE and len(ch) == 8
