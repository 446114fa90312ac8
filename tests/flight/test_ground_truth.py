"""The ground truth the safety pilot acts on matches the physics: obstacle distances at flight height are
measured against the trunk geoms MuJoCo collides with (its own ray caster), including leaning trunks."""

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from trailnav.control.frames import quat_rotate  # noqa: E402
from trailnav.flight import simlink  # noqa: E402
from trailnav.sim.world import trunk_axis  # noqa: E402
from trailnav.messages import VehicleState  # noqa: E402


def _vehicle_at(position, velocity=(0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(t=0.0, position=np.asarray(position, dtype=np.float64),
                        velocity=np.asarray(velocity, dtype=np.float64), attitude=np.array([1.0, 0.0, 0.0, 0.0]))


def _most_leaning_tree(world, height_m: float):
    """(shift, tree, its trunk axis point at ``height_m`` above its base): of the trees standing alone, the one
    whose trunk there is furthest from its base point."""
    best = None
    trees = world.objects_of("tree")
    for o in trees:
        if any(0 < np.hypot(*(t.position[:2] - o.position[:2])) < 2.5 for t in trees):
            continue  # only a tree standing alone, so the nearest obstacle is unambiguous
        trunk = o.prims[0]
        axis = quat_rotate(trunk.quat, [0.0, 0.0, 1.0])
        z = o.position[2] + height_m
        at = trunk.pos + axis * (z - trunk.pos[2]) / axis[2]
        shift = float(np.hypot(*(at[:2] - o.position[:2])))
        if best is None or shift > best[0]:
            best = (shift, o, at)
    return best


def _ray_distance(link, start, heading) -> float:
    """MuJoCo's distance from ``start`` along the horizontal ``heading`` to the first geom (the vehicle excluded)."""
    sim = link.sim
    geomid = np.zeros(1, dtype=np.int32)
    d = mujoco.mj_ray(sim.model, sim.data, np.asarray(start, dtype=np.float64),
                      np.array([math.cos(heading), math.sin(heading), 0.0]), None, 1, sim._quad_body, geomid)
    return d if d >= 0 else math.inf


def test_trunks_lean_from_their_foot():
    world = simlink.make_world(900_001, "zigzag", 60.0)
    _, tree, _ = _most_leaning_tree(world, 2.0)
    trunk = tree.prims[0]
    axis = quat_rotate(trunk.quat, [0.0, 0.0, 1.0])
    foot = trunk.pos - axis * trunk.size[1]  # a MuJoCo cylinder's size is (radius, half-height)
    assert np.allclose(foot, tree.position - [0.0, 0.0, 0.1], atol=1e-9)  # sunk 0.1 m into the ground
    for o in world.objects_of("tree"):  # so at flight height no trunk is more than ~0.3 m from its place
        point, drift = trunk_axis(o)
        at = point[:2] + drift * (o.position[2] + 2.0 - point[2])
        assert np.hypot(*(at - o.position[:2])) < 0.3


def test_obstacle_distance_follows_leaning_trunks_at_flight_height():
    world = simlink.make_world(900_001, "zigzag", 60.0)
    link = simlink.SimLink(world, seed=0, with_camera=False)
    shift, tree, at = _most_leaning_tree(world, 2.0)
    assert shift > 0.05  # the case that matters: at 2 m the trunk is off the point where it stands
    trunk_r = float(tree.prims[0].size[0])
    for bearing in np.radians([0.0, 90.0, 200.0]):
        # 0.8 m from the trunk's surface at flight height, on several sides of it
        pos = at + (trunk_r + 0.8) * np.array([math.cos(bearing), math.sin(bearing), 0.0])
        d, heading = link.nearest_obstacle(_vehicle_at(pos))
        assert d == pytest.approx(0.8, abs=0.02)
        assert _ray_distance(link, pos, heading) == pytest.approx(d, abs=0.03)
        # flying straight at it at 1 m/s: contact (vehicle radius) in (0.8 - radius) s
        ttc = link.time_to_collision(_vehicle_at(pos, velocity=(math.cos(heading), math.sin(heading), 0.0)))
        assert ttc == pytest.approx(0.8 - link.vehicle_radius, abs=0.03)
        # and the way towards it is blocked where MuJoCo says the trunk is
        assert link.clearance(pos, heading) == pytest.approx(0.8 - link.vehicle_radius, abs=0.03)
