"""`trailnav odometry-video`: the odometry on a video file, its outputs, and a clear error for a bad file."""

import csv
import json
import math

import imageio
import numpy as np
import pytest

from trailnav import splits
from trailnav.deploy.odometry_video import odometry_video
from trailnav.errors import BadInputError
from trailnav.sim.camera import CameraConfig, camera_rotation

pytestmark = pytest.mark.slow  # renders frames with MuJoCo


@pytest.fixture(scope="module")
def walk_video(tmp_path_factory):
    from trailnav.flight.simlink import make_world
    from trailnav.sim.render import WorldRenderer

    cam = CameraConfig(width=320, height=180)
    world = make_world(splits.world_seed("val", 78), "straight", 20.0)
    r = WorldRenderer(world, cam)
    frames = []
    for i in range(75):
        xyz, yaw = world.trail.pose_at(3.0 + 0.05 * i)
        frames.append(r.render(np.asarray(xyz, float) + [0, 0, 1.5], camera_rotation(yaw, math.radians(8)))["rgb"])
    r.close()
    path = tmp_path_factory.mktemp("video") / "walk.mp4"
    imageio.mimwrite(path, frames, fps=30, macro_block_size=1)
    return path


def test_odometry_video_writes_its_outputs(walk_video, tmp_path):
    s = odometry_video(walk_video, tmp_path / "o", hfov_deg=60.0, progress=False)
    assert s["frames"] == 75 and s["tracking_pct"] > 30 and "odometry units" in s["scale"]
    rows = list(csv.DictReader(open(tmp_path / "o" / "trajectory.csv")))
    assert len(rows) == 75 and {r["status"] for r in rows} >= {"initialising", "tracking"}
    z = [float(r["z"]) for r in rows if r["status"] == "tracking"]
    assert z[-1] > z[0]  # walking forward: the camera moves along its optical axis
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["frames"] == 75
    assert (tmp_path / "o" / "depth.mp4").stat().st_size > 0 and (tmp_path / "o" / "trajectory.png").is_file()


def test_odometry_video_bad_input(walk_video, tmp_path):
    bad = tmp_path / "not.mp4"
    bad.write_text("no video")
    with pytest.raises(BadInputError):
        odometry_video(bad, tmp_path / "o", progress=False)
    with pytest.raises(BadInputError, match="field of view"):
        odometry_video(walk_video, tmp_path / "o", hfov_deg=5.0, progress=False)
