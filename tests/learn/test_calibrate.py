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
