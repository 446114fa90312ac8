import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from trailnav.sim.world import WorldConfig, generate_world  # noqa: E402


@pytest.fixture(scope="session")
def tiny_world():
    """A small world (30 m trail, 8 m band) shared by the rendering tests."""
    return generate_world(5, WorldConfig.preset("tiny", trail_kind="gentle"))
