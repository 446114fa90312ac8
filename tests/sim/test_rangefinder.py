"""The downward range finder (Lidar Lite V3-like): range limits, noise, the tilted beam, grazing dropouts, its
rate, determinism, and the ground estimate an autopilot makes from it."""

import math

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.sim.rangefinder import (RangeFinder, RangeFinderConfig, TerrainEstimate, height_function_cast,
                                      mujoco_ground_cast, quadrotor_ground_cast)

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
EXACT = RangeFinderConfig(noise_m=0.0, resolution_m=0.0, dropout_rate=0.0)  # geometry only


def flat(x, y):
    return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)


def slope(deg):
    """A plane rising along +x at ``deg``."""
    k = math.tan(math.radians(deg))
    return lambda x, y: k * np.asarray(x, dtype=np.float64) + 0.0 * np.asarray(y, dtype=np.float64)


def quat_axis(axis, angle):
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])


def readings(rf, cast, z=2.0, n=2000, attitude=LEVEL, x=0.0):
    return [rf.measure(i / rf.cfg.rate_hz, [x, 0.0, z], attitude, cast) for i in range(n)]


def test_range_limits():
    cast = height_function_cast(flat)
    rf = RangeFinder(RangeFinderConfig(dropout_rate=0.0), seed=1)
    mount = -RangeFinderConfig().mount_m[2]
    assert rf.measure(0.0, [0, 0, mount + 0.02], LEVEL, cast).status == "out_of_range"  # under 5 cm
    r = rf.measure(0.01, [0, 0, mount + 0.30], LEVEL, cast)
    assert r.status == "ok" and r.range_m == pytest.approx(0.30, abs=0.07)
    r = rf.measure(0.02, [0, 0, mount + 39.0], LEVEL, cast)
    assert r.status == "ok" and r.range_m == pytest.approx(39.0, abs=0.07)
    for z in (41.0, 300.0):  # beyond 40 m nothing comes back
        r = rf.measure(0.03, [0, 0, mount + z], LEVEL, cast)
        assert r.range_m is None and r.status == "out_of_range"


def test_noise_level_and_resolution():
    rf = RangeFinder(RangeFinderConfig(dropout_rate=0.0), seed=3)
    got = np.array([r.range_m for r in readings(rf, height_function_cast(flat), z=5.05)])
    assert got.mean() == pytest.approx(5.0, abs=0.002)
    assert 0.010 < got.std() < 0.020  # 1 sigma about 1.5 cm
    assert np.mean(np.abs(got - 5.0) <= 0.025) > 0.85  # the datasheet's +-2.5 cm for most readings
    assert np.allclose(got * 100, np.round(got * 100))  # whole centimetres


def test_tilted_beam_reads_the_slant_range():
    cast = height_function_cast(flat)
    mount = np.array(RangeFinderConfig().mount_m)
    for axis, deg in (((1, 0, 0), 20.0), ((0, 1, 0), -25.0), ((1, 1, 0), 30.0)):
        q = quat_axis(axis, math.radians(deg))
        rf = RangeFinder(EXACT, seed=0)
        r = rf.measure(0.0, [0, 0, 2.0], q, cast)
        c = math.cos(math.radians(deg))
        sensor_z = 2.0 + mount[2] * c  # the mount is on the body's down axis too
        assert r.range_m == pytest.approx(sensor_z / c, abs=1e-3), (axis, deg)
        assert r.range_m > 2.0  # longer than the height straight down


def test_slope_under_a_level_and_a_pitched_vehicle():
    cast = height_function_cast(slope(20.0))
    rf = RangeFinder(EXACT, seed=0)
    # level over a 20 deg slope: straight down, the ground is at x tan(20)
    x = 3.0
    r = rf.measure(0.0, [x, 0, 5.0], LEVEL, cast)
    assert r.range_m == pytest.approx(5.0 - 0.05 - x * math.tan(math.radians(20)), abs=2e-3)
    # nose down by 20 deg (pitch about +y: the beam leans towards -x, downhill): sine rule in the triangle
    q = quat_axis((0, 1, 0), math.radians(20.0))
    o = np.array([x, 0.0, 5.0]) - 0.05 * np.array([math.sin(math.radians(20)), 0.0, math.cos(math.radians(20))])
    beam = np.array([-math.sin(math.radians(20)), 0.0, -math.cos(math.radians(20))])
    t = (o[2] - math.tan(math.radians(20)) * o[0]) / (-beam[2] + math.tan(math.radians(20)) * beam[0])
    r = RangeFinder(EXACT, seed=0).measure(0.0, [x, 0, 5.0], q, cast)
    assert r.range_m == pytest.approx(t, abs=2e-3)


def test_grazing_dropouts_on_steep_ground():
    cfg = RangeFinderConfig()  # returns start failing at 55 deg incidence, none beyond 70 deg

    def no_return_share(deg, attitude=LEVEL):
        rf = RangeFinder(cfg, seed=7)
        rs = readings(rf, height_function_cast(slope(deg)), z=3.0, n=1000, attitude=attitude)
        return np.mean([r.range_m is None for r in rs]), rf

    gentle, _ = no_return_share(10.0)
    assert 0.0 < gentle < 0.03  # only the small random rate
    mid, rf = no_return_share(62.5)  # half-way through the grazing ramp
    assert 0.4 < mid < 0.62 and rf.counts["grazing"] > 350
    steep, rf = no_return_share(72.0)
    assert steep == 1.0 and rf.counts["grazing"] == 1000
    # a vehicle tilted towards the slope's normal sees the same steep ground at a kinder angle
    tilted, _ = no_return_share(62.5, attitude=quat_axis((0, 1, 0), math.radians(-30.0)))
    assert tilted < 0.05


def test_rate_holds_samples_between_updates():
    rf = RangeFinder(RangeFinderConfig(), seed=0)
    cast = height_function_cast(flat)
    seen = []
    for k in range(500):  # one second of 2 ms physics steps
        r = rf.update(k * 0.002, [0, 0, 1.5 + k * 0.001], LEVEL, cast)
        seen.append(r)
    times = sorted({r.t for r in seen})
    assert len(times) == 100 and np.allclose(np.diff(times), 0.01)
    assert seen[1] is seen[0] and seen[4] is seen[0] and seen[5] is not seen[0]  # held for 10 ms
    assert rf.counts["samples"] == 100


def test_deterministic_from_the_seed():
    cast = height_function_cast(slope(60.0))

    def run(seed):
        rf = RangeFinder(RangeFinderConfig(), seed=seed)
        return [(r.range_m, r.status) for r in readings(rf, cast, z=4.0, n=300)]

    assert run(11) == run(11)
    assert run(11) != run(12)


def test_counters_and_longest_gap():
    rf = RangeFinder(RangeFinderConfig(dropout_rate=0.0), seed=0)
    cast = height_function_cast(flat)
    for k in range(50):
        rf.measure(k * 0.01, [0, 0, 2.0], LEVEL, cast, in_flight=k >= 10)  # the first 10 on the ground: not counted
    for k in range(50, 80):
        rf.measure(k * 0.01, [0, 0, 50.0], LEVEL, cast)  # 0.3 s out of range
    for k in range(80, 90):
        rf.measure(k * 0.01, [0, 0, 2.0], LEVEL, cast)
    s = rf.stats()
    assert s["samples"] == 80 and s["readings"] == 50 and s["out_of_range"] == 30 and s["dropouts"] == 0
    assert s["longest_gap_s"] == pytest.approx(0.30, abs=1e-6)


def test_terrain_estimate_corrects_tilt_and_holds_through_dropouts():
    mount = RangeFinderConfig().mount_m
    est = TerrainEstimate(0.0, mount)
    q = quat_axis((1, 0, 0), math.radians(25.0))
    rf = RangeFinder(EXACT, seed=0)
    ground = 1.3
    r = rf.measure(0.0, [0, 0, ground + 2.0], q, height_function_cast(lambda x, y: flat(x, y) + ground))
    assert est.update([0, 0, ground + 2.0], q, r.range_m) == pytest.approx(ground, abs=1e-3)
    assert est.update([5, 0, 9.0], q, None) == pytest.approx(ground, abs=1e-3)  # no return: held
    assert (est.updates, est.held) == (2, 1)


def test_physics_ground_agrees_with_the_terrain_function():
    from trailnav.flight import simlink
    from trailnav.sim.quadrotor import QuadrotorSim

    world = simlink.make_world(5, "long", 60.0)
    sim = QuadrotorSim(world=world, seed=0)
    fast, exact = quadrotor_ground_cast(sim), height_function_cast(world.terrain.height)
    rng = np.random.default_rng(0)
    diffs = []
    for s in rng.uniform(5, 55, 40):
        p, _ = world.trail.pose_at(float(s))
        o = p + [rng.uniform(-3, 3), rng.uniform(-3, 3), 0.0]
        o[2] = world.terrain.height_at(o[0], o[1]) + rng.uniform(0.5, 4.0)
        a, b = rng.uniform(0, 0.5), rng.uniform(0, 2 * math.pi)
        v = np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), -math.cos(a)])
        diffs.append(fast(o, v)[0] - exact(o, v)[0])
    assert np.median(np.abs(diffs)) < 0.01 and np.max(np.abs(diffs)) < 0.1  # the height field's 1 m grid
    flat_sim = QuadrotorSim(world=None, seed=0)
    cast = mujoco_ground_cast(flat_sim.model, flat_sim.data, flat_sim._ground_geom)
    assert cast(np.array([3.0, -2.0, 2.0]), np.array([0.0, 0.0, -1.0]))[0] == pytest.approx(2.0)


@pytest.mark.parametrize("bad", [dict(min_range_m=5.0, max_range_m=1.0), dict(rate_hz=0.0), dict(noise_m=-1.0),
                                 dict(dropout_rate=1.5), dict(grazing_start_deg=80.0, grazing_limit_deg=70.0),
                                 dict(max_range_m=math.inf), dict(mount_m=(0.0, math.nan, 0.0))])
def test_bad_settings_are_refused(bad):
    with pytest.raises(BadInputError):
        RangeFinder(RangeFinderConfig(**bad))
