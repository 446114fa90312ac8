"""Monocular visual odometry on frames rendered by the simulator along a known path (a validation world), and its
behaviour on bad input: black, frozen and jumping frames, NaN vehicle poses."""

import math

import numpy as np
import pytest

from trailnav import splits
from trailnav.messages import CameraFrame, VehicleState
from trailnav.perception.awareness import Awareness, AwarenessInput
from trailnav.perception.odometry import FROZEN, LOST, OdometryConfig, VisualOdometry
from trailnav.perception.scale import umeyama
from trailnav.sim.camera import CameraConfig, camera_rotation

pytestmark = pytest.mark.slow  # renders frames with MuJoCo

CAM = CameraConfig(width=320, height=180)
FLIP = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def walk():
    """120 frames 4 cm apart, 1.5 m above a straight validation trail, looking along it, swaying gently."""
    from trailnav.flight.simlink import make_world
    from trailnav.sim.render import WorldRenderer, close_renderer

    world = make_world(splits.world_seed("val", 77), "straight", 30.0)
    r = WorldRenderer(world, CAM)
    frames, poses = [], []
    for i in range(120):
        xyz, yaw = world.trail.pose_at(3.0 + 0.04 * i)
        yaw += 0.08 * math.sin(i / 15.0)
        pos = np.asarray(xyz, float) + [0.0, 0.0, 1.5]
        R = camera_rotation(yaw, math.radians(8.0))
        frames.append(r.render(pos, R)["rgb"])
        poses.append((pos, R @ FLIP))
    r.close()
    return frames, poses


def test_odometry_tracks_a_rendered_walk(walk):
    frames, poses = walk
    vo = VisualOdometry()
    res = [vo.process(i / 30.0, f, CAM.K) for i, f in enumerate(frames)]
    ok = [i for i, r in enumerate(res) if r.ok]
    assert ok and ok[0] < 40, "initialises within 40 frames of 4 cm"
    assert len(ok) >= 0.6 * len(res)
    epoch = res[ok[-1]].epoch
    idx = [i for i in ok if res[i].epoch == epoch]
    src = np.array([res[i].position for i in idx])
    dst = np.array([poses[i][0] for i in idx])
    sim = umeyama(src, dst)
    err = np.linalg.norm(sim.apply(src) - dst, axis=1)
    length = float(np.linalg.norm(dst[-1] - dst[0]))
    # a sanity bound (broken tracking or a wrong axis gives errors of the order of the length itself); the
    # accuracy on flown trails is what `trailnav eval-odometry` measures (docs/odometry.md)
    assert math.sqrt((err ** 2).mean()) < 0.2 * length
    assert np.median([len(res[i].points_cam) for i in idx]) >= 80
    # the rotation it estimates follows the true one (relative to the first tracked frame)
    Ra, Rb = res[idx[0]].R_wc, res[idx[-1]].R_wc
    Ta, Tb = poses[idx[0]][1], poses[idx[-1]][1]
    d = (Ra.T @ Rb).T @ (Ta.T @ Tb)
    assert math.degrees(math.acos(np.clip((np.trace(d) - 1) / 2, -1, 1))) < 2.0


def test_bad_frames_say_so_and_never_raise(walk):
    frames, _ = walk
    vo = VisualOdometry()
    for i in range(60):
        vo.process(i / 30.0, frames[i], CAM.K)
    frozen = vo.process(2.0, frames[59], CAM.K)
    assert frozen.status == FROZEN and not frozen.ok and "frozen" in frozen.note
    black = vo.process(2.1, np.zeros_like(frames[0]), CAM.K)
    assert black.status == LOST and not black.ok and "texture" in black.note
    before = vo.reinits
    # back to texture: it starts again and says so
    res = [vo.process(2.2 + i / 30.0, frames[60 + i], CAM.K) for i in range(50)]
    assert vo.reinits >= before and any(r.ok for r in res)
    # a jump (the camera dropped and came back far away): lost or re-initialising, never an exception
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, frames[0].shape, dtype=np.uint8)
    r = vo.process(5.0, noise, CAM.K)
    assert r.status in ("lost", "initialising", "tracking")
    with pytest.raises(Exception):
        vo.process(5.1, np.zeros((10, 10, 3), np.float32), CAM.K)  # not an image: one clear error


def test_awareness_with_nan_vehicle_pose_reports_unknown(walk):
    frames, poses = walk
    aw = Awareness()
    outs = []
    for i, f in enumerate(frames[:60]):
        st = VehicleState(t=i / 30.0, position=np.full(3, np.nan), velocity=np.zeros(3),
                          attitude=np.array([1.0, 0, 0, 0]))
        outs.append(aw(AwarenessInput(i / 30.0, CameraFrame(t=i / 30.0, image=f, K=CAM.K), st))[0])
    assert all(o.obstacles is None for o in outs)  # no metric scale without the vehicle's pose: unknown
    assert aw.stats()["bad_vehicle_pose"] == 60 and aw.stats()["obstacles_known_pct"] == 0.0


def test_config_validation():
    from trailnav.errors import BadInputError

    with pytest.raises(BadInputError):
        OdometryConfig(width=10).validate()
