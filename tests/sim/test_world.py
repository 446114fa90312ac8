import math

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.sim.trail import Trail, curvature_profile, SAMPLE_M
from trailnav.sim.world import WorldConfig, generate_world


def _signature(w):
    return (w.trail.points.tobytes(), [(o.cls, o.position.tobytes(), len(o.prims)) for o in w.objects],
            w.look.surface, w.look.sun_dir.tobytes())


def test_same_seed_same_world_and_different_seed_differs():
    cfg = WorldConfig.preset("tiny", people=1, low_branches=1)
    assert _signature(generate_world(11, cfg)) == _signature(generate_world(11, cfg))
    assert _signature(generate_world(11, cfg)) != _signature(generate_world(12, cfg))


@pytest.mark.slow
def test_generate_trail_is_the_worlds_trail_without_the_forest():
    from trailnav.sim.world import generate_trail

    for seed, cfg in ((7, WorldConfig.preset("paper250")), (8, WorldConfig(trail_kind="zigzag", hill_amplitude_m=4.0))):
        w = generate_world(seed, cfg)
        t = generate_trail(seed, cfg)
        np.testing.assert_array_equal(t.points, w.trail.points)
        np.testing.assert_array_equal(t.widths, w.trail.widths)
    assert not np.array_equal(generate_trail(9, cfg).points[-1], t.points[-1])


@pytest.mark.parametrize("kind", ["straight", "gentle", "zigzag", "mixed"])
def test_trail_kinds_have_requested_length_and_width(kind):
    w = generate_world(3, WorldConfig(length_m=80, trail_kind=kind, band_m=4, tree_density=0.01,
                                      undergrowth_density=0.05))
    assert w.trail.length == pytest.approx(80, abs=0.5)
    assert w.trail.widths.min() >= 1.2 - 1e-9 and w.trail.widths.max() <= 2.5 + 1e-9


def test_straight_is_straighter_than_zigzag():
    def total_turn(kind):
        rng = np.random.default_rng(0)
        return float(np.sum(np.abs(curvature_profile(kind, 200, rng))) * SAMPLE_M)

    assert total_turn("straight") < 0.5 < 2.0 < total_turn("zigzag")


@pytest.mark.parametrize("length", [30, 52, 250])
def test_gentle_curvature_keeps_its_scale_on_short_trails(length):
    # "gentle" bends with curvature of std 0.025 1/m (radius ~40 m). Normalising each short sample by its own
    # spread once blew its slow offset up ~10x: 7 % of 52 m trails (21 % of 30 m ones) curled into spirals
    # with |kappa| > 0.2 (radius < 5 m).
    peaks, values = [], []
    for seed in range(300):
        k = curvature_profile("gentle", length, np.random.default_rng(seed))
        peaks.append(np.abs(k).max())
        values.append(k)
    assert max(peaks) < 0.15
    assert 0.02 < np.std(np.concatenate(values)) < 0.03


def test_paper250_preset_has_six_sharp_turns():
    w = generate_world(1, WorldConfig.preset("paper250", band_m=3, tree_density=0.0, undergrowth_density=0.0))
    assert w.trail.length == pytest.approx(250, abs=0.5)
    # Heading change over 15 m windows: a sharp turn turns by more than 40 deg within one window.
    yaw = np.unwrap(w.trail.yaw)
    win = int(15 / SAMPLE_M)
    change = np.abs(yaw[win:] - yaw[:-win])
    sharp = change > math.radians(40)
    starts = np.flatnonzero(np.diff(sharp.astype(int)) == 1)
    assert len(starts) + int(sharp[0]) == 6


def test_hilly_preset_has_hills():
    w = generate_world(2, WorldConfig.preset("hilly1km", band_m=3, tree_density=0.0, undergrowth_density=0.0,
                                             rock_density=0.0, branch_density=0.0))
    z = w.trail.points[:, 2]
    assert w.trail.length == pytest.approx(1000, abs=1)
    assert z.max() - z.min() > 3.0


def _cross_section(w, s, offsets):
    p, yaw = w.trail.pose_at(s)
    n = np.array([-math.sin(yaw), math.cos(yaw)])
    q = p[:2] + np.asarray(offsets)[:, None] * n
    return w.terrain.height(q[:, 0], q[:, 1]), w.terrain.natural_height(q[:, 0], q[:, 1])


def test_hillside_trail_is_benched_level_and_blends_back_into_the_hill():
    """Across its tread a trail on a side slope is level; far off it the hillside is untouched; the cut bank
    between is continuous (no step where two legs of a corner meet)."""
    from trailnav.sim.terrain import BENCH_BLEND_M, BENCH_SHOULDER_M

    w = generate_world(5, WorldConfig.preset("hilly1km", length_m=300.0, trail_kind="zigzag", turns=6, band_m=3,
                                             tree_density=0.0, undergrowth_density=0.0, rock_density=0.0,
                                             branch_density=0.0))
    # the steepest side slope along the trail, measured on the natural ground 1 m either side of the centre
    ss = np.arange(10.0, w.trail.length - 10.0, 2.0)
    slopes = [abs(float(np.diff(_cross_section(w, s, [-1.0, 1.0])[1])[0])) / 2 for s in ss]
    s = float(ss[int(np.argmax(slopes))])
    assert max(slopes) > 0.1  # the test needs a real side slope
    half = w.trail.width_at(s) / 2
    benched, natural = _cross_section(w, s, np.linspace(-half, half, 9))
    assert np.ptp(benched) < 0.1 * np.ptp(natural)  # the tread is level ...
    assert np.ptp(natural) > 0.2  # ... where the hill falls away across it
    far = half + BENCH_SHOULDER_M + BENCH_BLEND_M + 0.6
    benched, natural = _cross_section(w, s, [-far - 3, -far, far, far + 3])
    np.testing.assert_allclose(benched, natural, atol=0.02)
    # continuity on a fine grid over the whole trail area: no step between neighbouring points 5 cm apart
    lo, hi = w.bounds
    xs, ys = np.arange(lo[0], hi[0], 0.05), np.arange(lo[1], hi[1], 0.05)
    for x in xs[::40]:
        z = w.terrain.height(np.full(len(ys), x), ys)
        assert np.abs(np.diff(z)).max() < 0.06
    # the centreline's z is the benched ground under it
    pts = w.trail.points[::20]
    np.testing.assert_allclose(pts[:, 2], w.terrain.height(pts[:, 0], pts[:, 1]), atol=1e-9)


def test_flat_worlds_keep_the_bumps_on_the_tread():
    w = generate_world(5, WorldConfig.preset("tiny"))
    pts = w.trail.points
    np.testing.assert_array_equal(w.terrain.height(pts[:, 0], pts[:, 1]),
                                  w.terrain.natural_height(pts[:, 0], pts[:, 1]))


def test_nearest_lateral_sign_and_pose():
    pts = np.column_stack([np.linspace(0, 10, 41), np.zeros(41), np.zeros(41)])
    t = Trail(pts, np.full(41, 2.0))  # along +x
    left = t.nearest([4.0, 0.7])
    right = t.nearest([4.0, -0.3])
    assert left.lateral_offset == pytest.approx(0.7) and left.s == pytest.approx(4.0)
    assert right.lateral_offset == pytest.approx(-0.3)
    p, yaw = t.pose_at(2.5)
    assert np.allclose(p, [2.5, 0, 0]) and yaw == pytest.approx(0.0)


def test_objects_stay_off_the_trail_and_within_band():
    w = generate_world(4, WorldConfig(length_m=60, band_m=10))
    for o in w.objects_of("tree"):
        tp = w.trail.nearest(o.position[:2])
        assert abs(tp.lateral_offset) > tp.width / 2 + 0.3
        assert abs(tp.lateral_offset) <= 10.0 + 8.0 + 1e-6  # band + the tree fringe


def test_optional_figures_and_obstacles():
    w = generate_world(6, WorldConfig.preset("tiny", people=2, animals=1, vehicles=1, low_branches=2))
    counts = {c: len(w.objects_of(c)) for c in ("person", "animal", "vehicle", "obstacle")}
    assert counts == {"person": 2, "animal": 1, "vehicle": 1, "obstacle": 2}
    for o in w.objects_of("obstacle"):  # low branches hang across the trail at 1-2 m
        tp = w.trail.nearest(o.position[:2])
        assert abs(tp.lateral_offset) < 0.2
        assert 1.0 <= o.position[2] - tp.point[2] <= 2.0 + 1e-6


def _top(obj):
    return max(p.pos[2] + (p.size[0] if p.kind in ("sphere", "capsule") else p.size[2]) for p in obj.prims)


def test_people_crouch_or_stand_and_a_crouching_person_is_lower():
    w = generate_world(6, WorldConfig.preset("tiny", people=40))
    poses = [o.name.rstrip("0123456789") for o in w.objects_of("person")]
    assert set(poses) == {"standing", "crouching"} and 2 <= poses.count("crouching") <= 20
    placed = generate_world(5, WorldConfig.preset("straight", length_m=40.0, placed=(
        ("person", 20.0, 1.0, "across"), ("crouching", 20.0, -1.0, "across"))))
    stand, crouch = placed.objects_of("person")[-2:]
    assert stand.name.startswith("standing") and crouch.name.startswith("crouching")
    h_stand, h_crouch = _top(stand) - stand.position[2], _top(crouch) - crouch.position[2]
    assert 1.5 < h_stand < 2.0 and 0.45 * h_stand < h_crouch < 0.8 * h_stand


def test_animals_on_the_trail_stand_along_it_or_across_it():
    w = generate_world(8, WorldConfig.preset("tiny", animals=60))
    angles = []
    for o in w.objects_of("animal"):
        tp = w.trail.nearest(o.position[:2])
        if abs(tp.lateral_offset) > w.trail.width_at(tp.s) / 3 + 1e-6:
            continue  # beside the trail: any heading
        q = o.prims[0].quat  # the body capsule: its axis (local z) turned to the animal's heading
        w_, x, y, z = q
        axis = np.array([2 * (x * z + w_ * y), 2 * (y * z - w_ * x)])
        rel = math.atan2(axis[1], axis[0]) - tp.tangent_yaw
        angles.append(abs(math.degrees(math.atan2(math.sin(rel), math.cos(rel)))) % 180)
    folded = [min(a, 180 - a) for a in angles]  # 0: along the trail, 90: across
    assert len(folded) >= 15
    assert sum(a < 25 for a in folded) >= 0.25 * len(folded)  # some face along the trail, as before
    assert sum(a > 45 for a in folded) >= 0.15 * len(folded)  # and some stand across it (deer cross trails)


def test_bad_config_is_a_clear_error():
    with pytest.raises(BadInputError):
        generate_world(1, WorldConfig(trail_kind="spiral"))
    with pytest.raises(BadInputError):
        generate_world(-1)
    with pytest.raises(BadInputError):
        WorldConfig.preset("nope")
