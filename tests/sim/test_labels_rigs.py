import math

import numpy as np
import pytest

from trailnav.sim.labels import ground_truth
from trailnav.sim.rigs import camera_pose, rig_cameras, rig_poses
from trailnav.sim.trail import wrap_angle
from trailnav.sim.world import trunk_axis


def test_labels_agree_with_geometry(tiny_world):
    w = tiny_world
    p, yaw = w.trail.pose_at(10.0)
    normal = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    gt = ground_truth(w, p + 0.8 * normal + [0, 0, 1.5], yaw + 0.3)
    assert gt.yaw_error == pytest.approx(0.3, abs=0.02)  # aimed left = positive
    assert gt.lateral_offset == pytest.approx(0.8, abs=0.02)  # left of the centre line = positive
    assert gt.s == pytest.approx(10.0, abs=0.1)
    assert np.linalg.norm(gt.nearest_point[:2] - p[:2]) < 0.05
    gt = ground_truth(w, p - 0.5 * normal, yaw - 0.2)
    assert gt.yaw_error == pytest.approx(-0.2, abs=0.02) and gt.lateral_offset == pytest.approx(-0.5, abs=0.02)
    # Yaw error is wrapped to (-pi, pi].
    assert -math.pi < ground_truth(w, p, yaw + 3 * math.pi - 0.01).yaw_error <= math.pi
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)


def test_obstacle_distance_is_distance_to_nearest_trunk(tiny_world):
    w = tiny_world
    trees = w.objects_of("tree")

    def trunk_at(o, z):  # the trunk's centre at height z: trunks lean
        point, drift = trunk_axis(o)
        return point[:2] + drift * (z - point[2])

    # the tree that leans most at 1.5 m above its base: the probe is 0.7 m from its surface there
    tree = max(trees, key=lambda o: np.linalg.norm(trunk_at(o, o.position[2] + 1.5) - o.position[:2]))
    z = tree.position[2] + 1.5
    assert np.linalg.norm(trunk_at(tree, z) - tree.position[:2]) > 0.02  # a lean that matters
    probe = np.append(trunk_at(tree, z) + np.array([tree.radius + 0.7, 0.0]), z)
    d = ground_truth(w, probe, 0.0).obstacle_distance
    others = [np.linalg.norm(trunk_at(o, z) - probe[:2]) - o.radius for o in trees]
    assert d == pytest.approx(max(min(others), 0.0), abs=1e-6)
    assert d <= 0.7 + 1e-6


def test_rig_camera_geometry(tiny_world):
    rng = np.random.default_rng(0)
    pose = rig_poses(tiny_world.trail, 5, rng, jitter=False)[2]
    lat = {c.name: ground_truth(tiny_world, *camera_pose(pose, c)).lateral_offset for c in rig_cameras("lateral")}
    assert lat["left"] == pytest.approx(0.5, abs=0.03) and lat["right"] == pytest.approx(-0.5, abs=0.03)
    assert abs(lat["centre"]) < 0.03
    yaw = {c.name: ground_truth(tiny_world, *camera_pose(pose, c)).yaw_error for c in rig_cameras("idsia")}
    assert yaw["lc"] == pytest.approx(math.radians(30), abs=0.03) and yaw["rc"] == pytest.approx(-math.radians(30), abs=0.03)
    nine = rig_cameras("nine")
    assert len(nine) == 9 and {(c.vo, c.lo) for c in nine} == {(v, l) for v in range(3) for l in range(3)}


def test_rig_jitter_is_bounded_and_recorded(tiny_world):
    poses = rig_poses(tiny_world.trail, 40, np.random.default_rng(1))
    for p in poses:
        ground = tiny_world.terrain.height_at(*p.position[:2])
        assert 1.0 - 0.15 <= p.position[2] - ground <= 2.0 + 0.15
        gt = ground_truth(tiny_world, p.position, p.heading)
        assert abs(gt.lateral_offset) <= 0.31 and abs(gt.yaw_error) <= math.radians(8) + 0.02
