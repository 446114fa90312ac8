import numpy as np
import pytest

from trailnav.sim.quadrotor import QuadrotorSim


@pytest.fixture
def sim():
    s = QuadrotorSim(world=None, seed=0)
    s.reset(np.array([0.0, 0.0, 0.0]), 0.0)
    yield s
    s.close()
