"""The forest-trail simulator: procedural worlds, MuJoCo rendering, camera rigs, datasets and a quadrotor.

Modules: ``world`` (WorldConfig, generate_world), ``trail``, ``render`` (WorldRenderer), ``camera``, ``labels``
(ground_truth), ``rigs``, ``dataset``, ``quadrotor`` (QuadrotorSim), ``controller``, ``env`` (Gymnasium),
``preview``, ``bench``. Importing this package registers the Gymnasium id "trailnav/TrailFollow-v0".
"""

import os

# Headless rendering unless the user chose a GL platform (MuJoCo reads this when first imported).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

ENV_ID = "trailnav/TrailFollow-v0"


def _register_env() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is a dependency, but the simulator works without it
        return
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="trailnav.sim.env:TrailFollowEnv")


_register_env()
