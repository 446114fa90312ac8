import socket

import numpy as np
import pytest

from trailnav.sim.quadrotor import QuadrotorSim


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def sim():
    s = QuadrotorSim(world=None, seed=0)
    s.reset(np.array([0.0, 0.0, 0.0]), 0.0)
    yield s
    s.close()
