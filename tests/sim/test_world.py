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


def test_bad_config_is_a_clear_error():
    with pytest.raises(BadInputError):
        generate_world(1, WorldConfig(trail_kind="spiral"))
    with pytest.raises(BadInputError):
        generate_world(-1)
    with pytest.raises(BadInputError):
        WorldConfig.preset("nope")
