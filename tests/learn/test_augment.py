"""Augmentation: label swaps, parameter ranges, and what each operation does to pixels."""

import dataclasses
import math

import pytest
import torch

from trailnav.learn import augment as A
from trailnav.learn.loss import IGNORE


def _identity(n):
    p = A.sample_params(n, A.AUGMENT_PRESETS["none"])
    assert bool((p.scale == 1).all()) and not bool(p.flip.any())
    return p


def _img(n=4, h=36, w=64, seed=0):
    return torch.rand(n, 3, h, w, generator=torch.Generator().manual_seed(seed)) * 255


def test_none_preset_is_identity():
    x = _img()
    vo, lo = torch.tensor([0, 1, 2, 0]), torch.tensor([2, 1, 0, IGNORE])
    y, vo2, lo2 = A.apply(x, vo, lo, _identity(4))
    assert torch.equal(y, x) and torch.equal(vo2, vo) and torch.equal(lo2, lo)


def test_flip_mirrors_exactly_and_swaps_both_heads():
    x = _img()
    vo = torch.tensor([0, 1, 2, 0])
    lo = torch.tensor([2, 1, IGNORE, 0])
    p = _identity(4)
    p.flip = torch.tensor([True, True, True, False])
    y, vo2, lo2 = A.apply(x, vo, lo, p)
    assert torch.equal(y[:3], x[:3].flip(-1)) and torch.equal(y[3], x[3])
    assert vo2.tolist() == [2, 1, 0, 0]
    assert lo2.tolist() == [0, 1, IGNORE, 0]  # absent labels stay absent


def test_swap_sides_maps_six_outputs_like_redtail():
    assert A.swap_sides(torch.tensor([0, 1, 2, IGNORE])).tolist() == [2, 1, 0, IGNORE]


@pytest.mark.parametrize("preset", ["paper", "redtail"])
def test_parameter_ranges(preset):
    cfg = A.AUGMENT_PRESETS[preset]
    p = A.sample_params(20000, cfg, torch.Generator().manual_seed(1))
    assert p.scale.min() >= 0.9 and p.scale.max() <= 1.2 and p.scale.std() > 0.05  # jitter is ON
    assert p.offset.abs().max() > 0.05  # random crops are ON (redtail's bug switched both off)
    assert bool(((p.offset.abs() <= (1 - 1 / p.scale).abs()[:, None] + 1e-6)).all())
    if cfg.integer_angles:
        assert bool((p.angle_deg == p.angle_deg.round()).all())
        assert p.angle_deg.min() == -15 and p.angle_deg.max() == 14
    else:
        assert p.angle_deg.abs().max() <= 15 and p.angle_deg.abs().max() > 14.5
    for name, r in [("brightness", 0.2), ("contrast", 0.2), ("saturation", cfg.saturation), ("sharpness", 0.3)]:
        f = p.factors[name]
        assert f.min() >= 1 - r and f.max() <= 1 + r
        assert f.min() < 1 - 0.95 * r and f.max() > 1 + 0.95 * r
    assert p.flip.float().mean().item() == pytest.approx(0.5, abs=0.02)
    assert p.blur.float().mean().item() == pytest.approx(0.1, abs=0.01)


def test_norotate_preset_is_the_paper_without_rotation():
    cfg = A.AUGMENT_PRESETS["paper-norotate"]
    assert dataclasses.replace(cfg, rotate_deg=15.0) == A.AUGMENT_PRESETS["paper"]
    p = A.sample_params(2000, cfg, torch.Generator().manual_seed(2))
    assert bool((p.angle_deg == 0).all())
    assert p.scale.std() > 0.05 and p.offset.abs().max() > 0.05 and p.flip.any()  # the rest still varies


def test_photometric_preset_keeps_the_geometry_and_the_paper_colours():
    cfg = A.AUGMENT_PRESETS["photometric"]
    paper = dataclasses.replace(cfg, scale_min=0.9, scale_max=1.2, crop=True, rotate_deg=15.0)
    assert paper == A.AUGMENT_PRESETS["paper"]
    g = torch.Generator().manual_seed(5)
    x = torch.rand(64, 3, 18, 32, generator=g) * 255
    vo, lo = torch.randint(0, 3, (64,), generator=g), torch.randint(0, 3, (64,), generator=g)
    p = A.sample_params(64, cfg, torch.Generator().manual_seed(6))
    assert p.flip.any() and not p.flip.all() and p.factors["contrast"].std() > 0.05
    ident = dataclasses.replace(p, flip=torch.zeros_like(p.flip), blur=torch.zeros_like(p.blur),
                                factors={k: torch.ones_like(f) for k, f in p.factors.items()})
    assert torch.equal(A.apply(x, vo, lo, ident)[0], x)  # no geometric change at all, not even resampling
    y, vo2, lo2 = A.apply(x, vo, lo, dataclasses.replace(ident, flip=p.flip))
    assert torch.equal(y[p.flip], x[p.flip].flip(-1)) and torch.equal(lo2[p.flip], 2 - lo[p.flip])


def test_presets_saturation_paper_vs_redtail():
    assert A.AUGMENT_PRESETS["paper"].saturation == 0.4
    assert A.AUGMENT_PRESETS["redtail"].saturation == 0.3


def test_enhancer_order_is_random_per_batch():
    g = torch.Generator().manual_seed(3)
    orders = {A.sample_params(2, A.AUGMENT_PRESETS["paper"], g).order for _ in range(200)}
    assert len(orders) > 10 and all(sorted(o) == sorted(A.ENHANCERS) for o in orders)


def test_brightness_and_saturation_semantics():
    x = _img(2)
    assert torch.allclose(A.brightness(x, torch.tensor([0.8, 1.2])),
                          torch.stack([x[0] * 0.8, (x[1] * 1.2).clamp(max=255)]))
    grey = A.saturation(x, torch.tensor([0.0, 1.0]))
    assert torch.allclose(grey[0, 0], grey[0, 1]) and torch.allclose(grey[0, 1], grey[0, 2])
    assert torch.allclose(grey[1], x[1], atol=1e-3)


def test_contrast_zero_gives_the_mean_grey():
    x = _img(1)
    y = A.contrast(x, torch.tensor([0.0]))
    assert y.std() < 1e-3 and y.mean().item() == pytest.approx(A.luma(x).mean().item(), rel=1e-4)


def test_sharpness_leaves_flat_images_and_border_alone_but_changes_edges():
    flat = torch.full((1, 3, 20, 30), 100.0)
    assert torch.allclose(A.sharpness(flat, torch.tensor([1.3])), flat)
    x = _img(1)
    y = A.sharpness(x, torch.tensor([0.0]))  # fully smoothed inside, border kept
    assert torch.equal(y[..., 0, :], x[..., 0, :])
    assert (y[..., 1:-1, 1:-1] - x[..., 1:-1, 1:-1]).abs().mean() > 1.0


def test_rotation_fills_corners_with_content_not_black():
    x = torch.full((1, 3, 36, 64), 200.0)
    p = _identity(1)
    p.angle_deg = torch.tensor([15.0])
    y, _, _ = A.apply(x, torch.tensor([1]), torch.tensor([1]), p)
    assert y.shape == x.shape
    assert y.min() > 199.0  # reflection, no black corners


def test_rotation_turns_a_vertical_line():
    x = torch.zeros(1, 1, 61, 61)
    x[..., :, 30] = 1.0
    y = A._affine(x, torch.ones(1), torch.zeros(1, 2), torch.tensor([10.0]))
    top, bottom = y[0, 0, 5].argmax().item(), y[0, 0, 55].argmax().item()
    assert abs(top - bottom) == pytest.approx(50 * 0.1763, abs=1.5)  # tan(10 deg) over 50 rows


def test_zoom_in_widens_a_centred_stripe_and_crop_shifts_it():
    x = torch.zeros(1, 1, 40, 80)
    x[..., 30:50] = 255.0
    zoom = A._affine(x, torch.tensor([1.2]), torch.zeros(1, 2), torch.zeros(1))
    width = (zoom[0, 0, 20] > 127).sum().item()
    assert width == pytest.approx(24, abs=1)
    shifted = A._affine(x, torch.tensor([1.2]), torch.tensor([[0.1, 0.0]]), torch.zeros(1))
    c0 = (zoom[0, 0, 20] > 127).nonzero().float().mean()
    c1 = (shifted[0, 0, 20] > 127).nonzero().float().mean()
    assert c1 < c0 - 3  # offset moves the window right, so the content moves left


def test_blur_smooths():
    x = _img(1)
    y = A.gaussian_blur(x, 1.0)
    assert y.shape == x.shape and y.std() < x.std() * 0.7


def test_full_batch_is_reproducible_and_in_range():
    x = _img(8)
    vo, lo = torch.randint(0, 3, (8,)), torch.randint(0, 3, (8,))
    a = A.augment(x, vo, lo, A.AUGMENT_PRESETS["paper"], torch.Generator().manual_seed(5))
    b = A.augment(x, vo, lo, A.AUGMENT_PRESETS["paper"], torch.Generator().manual_seed(5))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert a[0].min() >= 0 and a[0].max() <= 255 and a[0].shape == x.shape


def test_yaw6_preset_draws_the_paper_parameters_plus_a_yaw():
    cfg = A.AUGMENT_PRESETS["paper-yaw6"]
    assert dataclasses.replace(cfg, lateral_yaw_deg=0.0) == A.AUGMENT_PRESETS["paper"]
    a = A.sample_params(5000, cfg, torch.Generator().manual_seed(3))
    b = A.sample_params(5000, A.AUGMENT_PRESETS["paper"], torch.Generator().manual_seed(3))
    assert torch.equal(a.scale, b.scale) and torch.equal(a.offset, b.offset) and torch.equal(a.flip, b.flip)
    assert b.yaw_deg is None
    assert a.yaw_deg.abs().max() <= 6.0 and a.yaw_deg.abs().max() > 0.95 * 6.0


def test_yaw_shift_moves_only_frames_without_an_orientation_label():
    x = torch.zeros(2, 1, 40, 80)
    x[..., 30:50] = 255.0
    p = _identity(2)
    p.yaw_deg = torch.full((2,), math.degrees(math.atan(0.2 * math.tan(math.radians(30)))))  # a 0.2 shift
    vo, lo = torch.tensor([1, IGNORE]), torch.tensor([IGNORE, 1])
    y, vo2, lo2 = A.apply(x, vo, lo, p)
    assert torch.equal(y[0], x[0])  # an IDSIA frame: a yaw would change its label, so it is left alone
    c0 = (x[1, 0, 20] > 127).nonzero().float().mean()
    c1 = (y[1, 0, 20] > 127).nonzero().float().mean()
    assert c1 == pytest.approx(c0 - 0.2 * 40, abs=1)  # content moves by the shift (half-width 40 px)
    assert torch.equal(vo2, vo) and torch.equal(lo2, lo)
