"""scripts/yaw_confound.py: the fit recovers a known yaw term, the pose ordering counts triplets, and removing
the yaw term by oracle repairs frames that only the yaw pushed across a border."""

import numpy as np
import pytest


def _poses(n_poses, rng, yaw_gain):
    label = np.tile([0, 1, 2], n_poses)
    offset = np.array([0.5, 0.0, -0.5])[label] + np.repeat(rng.normal(0, 0.1, n_poses), 3)
    yaw = np.repeat(rng.normal(0, 0.05, n_poses), 3)
    s = 12.0 * offset + yaw_gain * yaw
    logits = np.c_[s / 2, np.zeros_like(s), -s / 2] + np.array([0.0, 2.5, 0.0])  # centre wins for |s| < 5
    poses = [(f"{i // 3:03d}", i // 3) for i in range(len(label))]
    return logits, label, offset, yaw, poses


def test_fit_recovers_the_offset_and_yaw_gains(yaw_confound):
    logits, label, offset, yaw, poses = _poses(400, np.random.default_rng(0), yaw_gain=40.0)
    r = yaw_confound.confound(logits, label, offset, yaw, poses)
    assert r["per_metre"] == pytest.approx(12.0, abs=1e-6) and r["per_radian_yaw"] == pytest.approx(40.0, abs=1e-6)
    assert r["r2"] == pytest.approx(1.0) and r["poses"] == 400 and r["ordered_poses"] == 1.0


def test_oracle_removal_of_the_yaw_term_repairs_yaw_errors_only(yaw_confound):
    logits, label, offset, yaw, poses = _poses(400, np.random.default_rng(1), yaw_gain=40.0)
    r = yaw_confound.confound(logits, label, offset, yaw, poses, oracle_k=(40.0,))
    clean = yaw_confound.confound(*_poses(400, np.random.default_rng(1), yaw_gain=0.0), oracle_k=(40.0,))
    assert r["accuracy"] < clean["accuracy"]  # the yaw term costs frames
    assert r["accuracy_without_yaw_term"]["40"] == clean["accuracy"]  # and removing it gives them back
    assert clean["accuracy_without_yaw_term"]["40"] < clean["accuracy"]  # removing a term that is not there hurts


def test_a_swapped_triplet_is_not_ordered(yaw_confound):
    logits, label, offset, yaw, poses = _poses(10, np.random.default_rng(2), yaw_gain=0.0)
    logits[[0, 2]] = logits[[2, 0]]  # pose 0: left and right cameras swapped
    assert yaw_confound.confound(logits, label, offset, yaw, poses)["ordered_poses"] == 0.9


def test_frame_labels_follow_scan_order_and_group_the_rig_cameras_by_pose(yaw_confound, tmp_path):
    from learn_data import make_lateral, write_geometry_labels

    from trailnav.learn import datasets as D

    root = make_lateral(tmp_path / "lat", n=3)
    write_geometry_labels(root)
    label, offset_m, yaw_rad, poses = yaw_confound.frame_labels(root)
    samples = D.scan(root)
    assert label.tolist() == [s.lo for s in samples]
    assert offset_m.tolist() == [{0: 0.5, 1: 0.0, 2: -0.5}[c] for c in label]
    assert len(set(poses)) == 3 and all(poses.count(p) == 3 for p in set(poses))  # one per camera per pose
    assert set(np.round(yaw_rad, 4)) <= {-0.02, -0.01, 0.0, 0.01, 0.02}
