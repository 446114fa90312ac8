"""scripts/label_noise_probe.py: the true-offset classes use the +-0.25 m borders, a head fitted on noisy camera
labels does no better than one fitted on the true offsets when the features see the offset, and mirror averaging
swaps the mirrored frame's left and right."""

import numpy as np
import torch


def test_true_offset_classes_border_at_a_quarter_metre(label_noise_probe):
    got = label_noise_probe.true_offset_class(np.array([0.6, 0.26, 0.24, 0.0, -0.24, -0.26, -0.7]))
    assert got.tolist() == [0, 0, 1, 1, 1, 2, 2]


def _rig(n_poses, rng, jitter=0.12):
    """Features that carry the camera's true offset (and noise); camera labels as the rig gives them."""
    cam = np.tile([0, 1, 2], n_poses)
    offset = np.array([0.5, 0.0, -0.5])[cam] + np.repeat(np.clip(rng.normal(0, jitter, n_poses), -0.3, 0.3), 3)
    f = np.c_[offset, offset ** 2, rng.normal(0, 1, (len(cam), 6))].astype(np.float16)
    return f, cam, offset


def test_fitting_on_true_offsets_beats_noisy_camera_labels_when_the_offset_is_visible(label_noise_probe):
    P = label_noise_probe
    rng = np.random.default_rng(0)
    f, cam, offset = _rig(400, rng, jitter=0.2)  # much label noise: a fifth of poses cross a border
    fe, cam_e, _ = _rig(400, rng, jitter=0.2)
    zw, zb = torch.zeros(3, f.shape[1]), torch.zeros(3)
    heads = {arm: P.fit_head(f, None, labels, zw, zb, epochs=40, lr=3e-2, seed=0)
             for arm, labels in (("A", cam), ("B", P.true_offset_class(offset)))}
    acc = {arm: float((P.mirror_logits(fe, None, *wb).argmax(1) == cam_e).mean()) for arm, wb in heads.items()}
    # both are judged on camera labels, where the nearest-offset rule is the best any head can do
    assert acc["B"] > 0.8 and acc["B"] >= acc["A"] - 0.01


def test_mirror_averaging_swaps_the_mirror_frames_left_and_right(label_noise_probe):
    w, b = torch.eye(3), torch.zeros(3)
    f = np.array([[3.0, 1.0, 0.0]], np.float16)  # the frame says left
    m = np.array([[0.0, 1.0, 3.0]], np.float16)  # its mirror says right: that is "left" for the frame
    np.testing.assert_allclose(label_noise_probe.mirror_logits(f, m, w, b), [[3.0, 1.0, 0.0]])
    np.testing.assert_allclose(label_noise_probe.mirror_logits(f, None, w, b), [[3.0, 1.0, 0.0]])



def test_labels_come_from_the_rendered_set_in_scan_order(label_noise_probe, tmp_path):
    from trailnav.sim.dataset import DatasetConfig, write_dataset

    out = tmp_path / "lat"
    write_dataset(out, DatasetConfig(rig="lateral", trails=1, frames_per_trail=3, width=64, height=36, seed=5,
                                     world_preset="tiny"), workers=1, progress=False)
    samples, cam, offset = label_noise_probe.labelled_samples(out)
    assert len(samples) == len(cam) == len(offset) == 9
    assert cam.tolist() == [s.lo for s in samples]
    # each camera sits at its nominal offset plus the bar's walk (|walk| <= 0.3 m)
    nominal = np.array([0.5, 0.0, -0.5])[cam]
    assert np.all(np.abs(offset - nominal) <= 0.3 + 1e-3)


def test_eval_sets_are_named_and_a_repeated_name_pools(label_noise_probe):
    from pathlib import Path

    import pytest

    got = label_noise_probe.named_sets(["heldout=a/b", "choice=c", "heldout=d=e"])
    assert got == {"heldout": [Path("a/b"), Path("d=e")], "choice": [Path("c")]}
    with pytest.raises(SystemExit, match="expected NAME=DIR"):
        label_noise_probe.named_sets(["nodir"])
