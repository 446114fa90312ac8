"""The paper's loss against the hand-computed values and gradients of the spec (section 10)."""

import math

import pytest
import torch

from trailnav.learn.loss import (IGNORE, LOSS_PRESETS, HeadLossConfig, head_loss, head_loss_terms,
                                 smoothed_targets, trailnet_loss)

SPEC = HeadLossConfig(label_eps=0.01, entropy_weight=0.01, side_swap_weight=1e-4)


def _loss_and_grad(z, label, cfg):
    z = torch.tensor([z], dtype=torch.float64, requires_grad=True)
    loss = head_loss(z, torch.tensor([label]), cfg)
    loss.backward()
    return loss.item(), z.grad[0].tolist()


@pytest.mark.parametrize("z,label,want_loss,want_grad", [
    ((2.0, 0.5, -1.0), 0, 0.257599, (-0.201419, 0.168327, 0.033092)),
    ((2.0, 0.5, -1.0), 2, 3.212674, (0.783601, 0.168314, -0.951915)),
    ((0.1, 1.2, -0.3), 1, 0.446194, (0.207538, -0.344432, 0.136895)),
])
def test_spec_values_and_gradients(z, label, want_loss, want_grad):
    loss, grad = _loss_and_grad(z, label, SPEC)
    assert loss == pytest.approx(want_loss, abs=2e-6)
    assert grad == pytest.approx(list(want_grad), abs=2e-6)


def test_stage2_setting_without_entropy_reward():
    loss, _ = _loss_and_grad((2.0, 0.5, -1.0), 0, HeadLossConfig(0.01, 0.0, 1e-4))
    assert loss == pytest.approx(0.263815, abs=2e-6)


def test_terms_match_their_definitions():
    z = torch.tensor([[2.0, 0.5, -1.0]], dtype=torch.float64)
    t = head_loss_terms(z, torch.tensor([0]), SPEC)
    s = torch.softmax(z, 1)[0]
    assert t["entropy"].item() == pytest.approx(0.621585, abs=1e-6)
    assert t["ce"].item() == pytest.approx(0.263811, abs=1e-6)
    assert t["side_swap"].item() == pytest.approx(s[2].item())  # label left -> penalty on right


def test_smoothed_targets():
    p = smoothed_targets(torch.tensor([0, 1, 2]), 0.01)
    assert p.tolist()[1] == pytest.approx([0.005, 0.99, 0.005])
    assert p.sum(1).tolist() == pytest.approx([1.0, 1.0, 1.0])


def test_batch_gradient_is_per_row_not_redtails_bug():
    # redtail subtracted row i's side-swap gradient from every row; autograd keeps rows independent:
    # the gradient of row 0 must not depend on what row 1 is.
    cfg = HeadLossConfig(0.01, 0.01, 0.5)  # a large lambda2 would make the bug visible
    z = torch.tensor([[1.0, 0.2, -0.5], [0.3, -0.2, 2.0]], requires_grad=True)
    head_loss(z, torch.tensor([0, 0]), cfg).backward()
    z1 = torch.tensor([[1.0, 0.2, -0.5], [-3.0, 1.0, 0.0]], requires_grad=True)
    head_loss(z1, torch.tensor([0, 2]), cfg).backward()
    assert torch.allclose(z.grad[0], z1.grad[0])
    # and matches the single-sample gradient divided by N
    z2 = torch.tensor([[1.0, 0.2, -0.5]], requires_grad=True)
    head_loss(z2, torch.tensor([0]), cfg).backward()
    assert torch.allclose(z.grad[0], z2.grad[0] / 2)


def test_absent_labels_are_ignored_and_heads_add_up():
    z = torch.randn(4, 6, generator=torch.Generator().manual_seed(0))
    vo = torch.tensor([0, 1, IGNORE, 2])
    lo = torch.tensor([IGNORE, IGNORE, IGNORE, IGNORE])
    cfg = LOSS_PRESETS["paper"]
    out = trailnet_loss(z, vo, lo, cfg)
    keep = vo >= 0
    assert out["loss_vo"].item() == pytest.approx(head_loss(z[keep, :3], vo[keep], cfg.vo).item())
    assert out["loss_lo"].item() == 0.0
    assert out["loss"].item() == pytest.approx(out["loss_vo"].item())


def test_presets_hold_paper_and_redtail_constants():
    paper, redtail = LOSS_PRESETS["paper"], LOSS_PRESETS["redtail"]
    assert paper.vo.side_swap_weight == 0.0 and paper.lo.side_swap_weight == 1e-4
    assert paper.vo.entropy_weight == paper.lo.entropy_weight == 0.01
    assert redtail.vo == HeadLossConfig(0.01, 0.01, 1e-4)
    assert redtail.lo == HeadLossConfig(0.01, 0.0, 1e-4)


def test_entropy_reward_lowers_confidence_at_optimum():
    # Minimising the loss over free logits: with the reward the winning probability stays below the
    # smoothed target's 0.99 -- the reason the paper added it (over-confident turns).
    def optimum(cfg):
        z = torch.zeros(1, 3, requires_grad=True)
        opt = torch.optim.LBFGS([z], max_iter=200)

        def closure():
            opt.zero_grad()
            loss = head_loss(z, torch.tensor([1]), cfg)
            loss.backward()
            return loss
        opt.step(closure)
        return torch.softmax(z, 1)[0, 1].item()

    plain = optimum(HeadLossConfig(0.01, 0.0, 0.0))
    rewarded = optimum(HeadLossConfig(0.01, 0.2, 0.0))
    assert plain == pytest.approx(0.99, abs=1e-3)
    assert rewarded < plain - 0.02
    assert math.isfinite(rewarded)
