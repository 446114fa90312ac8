"""docs/simulator.md against the code: the defaults and signatures a new user copies from it."""

import inspect
import re
from pathlib import Path

from trailnav.config import override
from trailnav.sim.camera import camera_rotation
from trailnav.sim.env import TrailFollowEnv
from trailnav.sim.world import WorldConfig

DOC = (Path(__file__).resolve().parents[2] / "docs" / "simulator.md").read_text()


def test_world_defaults_in_the_table_match_the_config():
    # The table once said undergrowth_density 0.9 (the code's default is 1.6).
    cfg = WorldConfig()
    rows = 0
    for line in DOC.splitlines():
        m = re.match(r"\| (`\w+`(?:, `\w+`)*) \| ([^|]+) \|", line)
        if not m:
            continue
        names = re.findall(r"`(\w+)`", m.group(1))
        if not all(hasattr(cfg, n) for n in names):
            continue
        values = [v.strip() for v in m.group(2).split("(")[0].split(",")]
        if len(values) == 1:
            values *= len(names)
        for n, v in zip(names, values, strict=True):
            want = getattr(cfg, n)
            if isinstance(want, bool) or want is None or isinstance(want, str):
                assert v == str(want), (n, v, want)
            else:
                assert float(v) == want, (n, v, want)
            rows += 1
    assert rows >= 15
    # Where a user types the default of turns, the doc's spelling works.
    assert "`--set turns=null`" in DOC and override(WorldConfig(turns=3), ["turns=null"]).turns is None


def test_camera_rotation_keywords_in_the_doc_exist():
    # The prose once said camera_rotation(yaw, pitch_down, roll); the keyword is pitch.
    params = set(inspect.signature(camera_rotation).parameters)
    calls = re.findall(r"camera_rotation\(([^)]*)\)", DOC)
    assert calls
    for args in calls:
        for a in args.split(","):
            name = a.split("=")[0].strip()
            if name.isidentifier():  # a keyword or a parameter's name (not an expression)
                assert name in params, (name, args)


def test_env_section_states_the_default_camera_and_episode_end():
    env = TrailFollowEnv()
    sec = DOC.split("## Gymnasium environment")[1].split("\n## ")[0]
    assert f"camera {env.camera.width}x{env.camera.height}" in sec
    assert f"`max_offset_m` ({env.max_offset:g} m)" in sec and f"`max_steps` ({env.max_steps}" in sec
    assert "within 3 m of the trail's end" in sec
