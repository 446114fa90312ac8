"""The obstacle corridor: which scaled points count, the robust nearest distance, unknown is never clear."""

import math

import numpy as np
import pytest

from trailnav.perception.obstacles import (CameraMount, CorridorConfig, ObstacleFinder, corridor_obstacles,
                                           in_corridor, yaw_level)
from trailnav.perception.odometry import OdometryResult
from trailnav.perception.scale import Similarity


def test_corridor_box():
    cfg = CorridorConfig(half_width_m=0.5, below_m=0.5, above_m=0.5, reach_m=5.0, min_range_m=0.3)
    pts = np.array([[2, 0, 0], [2, 0.6, 0], [2, 0, -0.7], [6, 0, 0], [0.1, 0, 0], [-2, 0, 0], [4.9, -0.4, 0.4]])
    assert in_corridor(pts, cfg).tolist() == [True, False, False, False, False, False, True]
    # the corridor turned 90 deg left: the point to the left is now ahead
    assert in_corridor(np.array([[0.0, 2.0, 0.0]]), cfg, direction_rad=math.pi / 2).tolist() == [True]


def test_nearest_needs_min_points_and_ignores_strays():
    cfg = CorridorConfig(min_points=5)
    wall = np.column_stack([np.full(20, 3.0), np.linspace(-0.4, 0.4, 20), np.zeros(20)])
    strays = np.array([[1.0, 0.0, 0.0], [1.2, 0.1, 0.0]])  # two stray points nearer
    obs = corridor_obstacles(1.0, np.vstack([wall, strays]), cfg)
    assert obs.in_corridor == 22
    assert obs.nearest_m == pytest.approx(3.0, abs=0.01)  # the 5th nearest: the wall, not the strays
    assert math.isinf(corridor_obstacles(1.0, strays, cfg).nearest_m)


def test_camera_mount_axes():
    m = CameraMount(offset_m=(0.0, 0.0, 0.0), pitch_deg=0.0)
    R = m.body_from_camera()
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0])  # optical axis -> body forward
    assert np.allclose(R @ [1, 0, 0], [0, -1, 0])  # image right -> body right (FLU: -y)
    assert np.allclose(R @ [0, 1, 0], [0, 0, -1])  # image down -> body down


def test_finder_scales_levels_and_reports_unknown():
    finder = ObstacleFinder(CorridorConfig(min_points=3), CameraMount(offset_m=(0, 0, 0), pitch_deg=0.0))
    pts_cam = np.column_stack([np.linspace(-0.1, 0.1, 10), np.zeros(10), np.full(10, 1.0)])  # 1 unit ahead
    vo = OdometryResult(t=2.0, status="tracking", ok=True, R_wc=np.eye(3), position=np.zeros(3),
                        points_cam=pts_cam)
    sim = Similarity(scale=2.5, R=np.eye(3), t=np.zeros(3))
    obs = finder.update(vo, sim, np.eye(3))
    assert obs.nearest_m == pytest.approx(2.5, abs=0.01) and obs.in_corridor == 10
    # a pitched-down airframe (nose 10 deg down) must not tilt the corridor into the ground: same answer
    p = math.radians(10)
    R_pitch = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    level = finder.points_level(vo, sim, R_pitch)
    assert np.allclose(level @ [0, 0, 1], level[:, 2]) and np.all(level[:, 2] < -0.3)
    assert np.allclose(yaw_level(R_pitch), np.eye(3))
    for bad in (OdometryResult(t=2.0, status="lost", ok=False, note="tracking lost"),):
        assert finder.update(bad, sim, np.eye(3)) is None and "lost" in finder.unknown_reason
    assert finder.update(vo, None, np.eye(3)) is None and "scale" in finder.unknown_reason
    assert finder.update(vo, sim, np.full((3, 3), np.nan)) is None and "attitude" in finder.unknown_reason
