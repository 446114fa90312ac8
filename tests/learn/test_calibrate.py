"""Temperature scaling: recovers a known temperature and folds it into the head without changing argmax."""

import numpy as np
import torch

from trailnav import nets
from trailnav.learn.calibrate import apply_temperature, fit_temperature


def test_fit_recovers_the_temperature_of_overconfident_probabilities():
    g = torch.Generator().manual_seed(0)
    true_logits = torch.randn(4000, 3, generator=g) * 2
    labels = torch.distributions.Categorical(logits=true_logits).sample()
    overconfident = torch.softmax(true_logits * 3.0, 1).numpy()  # logits 3x too large
    t = fit_temperature(overconfident, labels.numpy())
    assert abs(t - 3.0) < 0.3


def test_apply_temperature_scales_head_logits_only():
    m = nets.build("giusti", seed=0)
    x = torch.rand(2, 3, 180, 320) * 255
    before = m(x)
    apply_temperature(m, {"vo": 2.0})
    after = m(x)
    assert torch.allclose(after, before / 2.0, atol=1e-5)
    assert torch.equal(after.argmax(1), before.argmax(1))
    assert np.isfinite(after.detach().numpy()).all()


def test_temperature_for_a_target_mean_confidence():
    from trailnav.learn.calibrate import temperature_for_mean_confidence

    g = torch.Generator().manual_seed(1)
    probs = torch.softmax(torch.randn(500, 3, generator=g) * 4, 1).numpy()
    assert probs.max(1).mean() > 0.85
    t = temperature_for_mean_confidence(probs, 0.75)
    soft = torch.softmax(torch.log(torch.as_tensor(probs)) / t, 1)
    assert t > 1 and abs(soft.max(1).values.mean().item() - 0.75) < 1e-3
    assert torch.equal(soft.argmax(1), torch.as_tensor(probs).argmax(1))
