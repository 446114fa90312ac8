"""Metric scale by Procrustes: Umeyama against known similarities and noise; the circular buffer's rules."""

import math

import numpy as np
import pytest

from trailnav.errors import BadInputError
from trailnav.perception.scale import ScaleAligner, ScaleConfig, rotation_mean, umeyama


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_umeyama_recovers_a_known_similarity_exactly():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    R, s, t = _rot([1, 2, 3], 0.7), 3.7, np.array([1.0, -2.0, 0.5])
    sim = umeyama(src, s * src @ R.T + t)
    assert sim.scale == pytest.approx(s, rel=1e-9)
    assert np.allclose(sim.R, R, atol=1e-9) and np.allclose(sim.t, t, atol=1e-9)
    assert sim.rms_m < 1e-9


def test_umeyama_with_noise_stays_close_and_never_reflects():
    rng = np.random.default_rng(1)
    src = rng.uniform(-5, 5, size=(200, 3))
    R, s = _rot([0, 0, 1], -1.2), 0.25
    dst = s * src @ R.T + rng.normal(scale=0.02, size=src.shape)
    sim = umeyama(src, dst)
    assert sim.scale == pytest.approx(s, rel=0.02)
    assert np.linalg.det(sim.R) == pytest.approx(1.0)
    assert np.degrees(np.arccos((np.trace(sim.R.T @ R) - 1) / 2)) < 1.0


def test_umeyama_refuses_bad_input():
    with pytest.raises(BadInputError):
        umeyama(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(BadInputError):
        umeyama(np.full((5, 3), np.nan), np.zeros((5, 3)))
    with pytest.raises(BadInputError):
        umeyama(np.ones((5, 3)), np.zeros((5, 3)))


def test_rotation_mean_of_noisy_copies():
    rng = np.random.default_rng(2)
    R = _rot([1, 0, 1], 0.4)
    noisy = np.array([_rot(rng.normal(size=3), 0.02) @ R for _ in range(50)])
    M = rotation_mean(noisy)
    assert np.degrees(np.arccos(np.clip((np.trace(M.T @ R) - 1) / 2, -1, 1))) < 0.5


def _walk(n, step, curve=0.0):
    pts, yaw, p = [], 0.0, np.zeros(3)
    for _ in range(n):
        p = p + step * np.array([math.cos(yaw), math.sin(yaw), 0.02])
        yaw += curve
        pts.append(p.copy())
    return np.array(pts)


def test_aligner_gates_pairs_by_baseline_and_fits_the_scale():
    R, s = _rot([0.2, 0.1, 1], 0.9), 4.0
    veh = _walk(200, 0.05, curve=0.01)
    vo = (veh - 1.0) @ R / s  # vehicle = s R vo + 1
    al = ScaleAligner(ScaleConfig(buffer_pairs=12, min_pairs=6, min_baseline_m=0.25))
    kept = sum(al.add(a, b, epoch=1) for a, b in zip(vo, veh))
    assert kept == pytest.approx(200 * 0.05 / 0.25, abs=2)  # one pair per 0.25 m
    assert len(al.pairs) == 12  # circular
    assert al.scale == pytest.approx(s, rel=1e-6)


def test_aligner_needs_enough_pairs_and_spread_and_resets_on_a_new_epoch():
    al = ScaleAligner(ScaleConfig(min_pairs=6, min_baseline_m=0.25, min_spread_m=1.0))
    veh = _walk(40, 0.3, curve=0.05)
    for i, p in enumerate(veh[:5]):
        al.add(p / 2, p, epoch=1)
    assert al.current is None  # five pairs are not enough
    for p in veh[5:]:
        al.add(p / 2, p, epoch=1)
    assert al.scale == pytest.approx(2.0, rel=1e-6)
    al.add(veh[0], veh[0] + 100, epoch=2)  # re-initialised odometry: another frame
    assert len(al.pairs) == 1 and al.current is None


def test_collinear_positions_take_the_rotation_from_orientations():
    R = _rot([0, 0, 1], 0.5)
    veh = np.column_stack([np.linspace(0, 6, 30), np.zeros(30), np.zeros(30)])  # a straight line
    vo = veh @ R / 3.0  # vehicle = 3 R vo
    al = ScaleAligner(ScaleConfig(min_baseline_m=0.1))
    for a, b in zip(vo, veh):
        # camera orientations: the vehicle's = R @ the odometry's
        al.add(a, b, vo_R_wc=np.eye(3), vehicle_R_wc=R, epoch=1)
    assert al.current is not None and al.current.rotation_from == "orientations"
    assert al.scale == pytest.approx(3.0, rel=1e-6)
    al2 = ScaleAligner(ScaleConfig(min_baseline_m=0.1))
    for a, b in zip(vo, veh):
        al2.add(a, b, epoch=1)
    assert al2.current is None  # without orientations a line does not fix the rotation: no guess


def test_aligner_ignores_nan_pairs():
    al = ScaleAligner()
    assert not al.add([np.nan, 0, 0], [0, 0, 0])
    assert al.rejected == 1 and not al.pairs
