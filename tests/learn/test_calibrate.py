"""Temperature scaling: recovers a known temperature and folds it into the head without changing argmax."""

import numpy as np
import pytest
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


@pytest.mark.slow
def test_model_calibrate_command_folds_the_fitted_temperature_and_keeps_every_prediction(tmp_path):
    import json
    import subprocess
    import sys

    from learn_data import make_idsia, make_lateral
    from trailnav.deploy.weights import load_weights, save_weights
    from trailnav.learn.evaluate import evaluate_model

    data = [make_idsia(tmp_path / "vo", n=3), make_lateral(tmp_path / "lo", n=3)]
    m = nets.build("trailnet", seed=1)
    apply_temperature(m, {"vo": 0.3, "lo": 0.4})  # an overconfident network
    src = save_weights(tmp_path / "w.safetensors", m, "trailnet", provenance={"test": True})
    out = tmp_path / "cal.safetensors"
    p = subprocess.run([sys.executable, "-m", "trailnav", "model", "calibrate", str(src), "--data", str(data[0]),
                        "--data", str(data[1]), "--out", str(out), "--dtype", "float32", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-1500:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert set(res["temperatures"]) == {"vo", "lo"}
    assert all(res["after"][h] < res["before"][h] for h in ("vo", "lo"))  # softened
    before = evaluate_model(load_weights(src)[0], data, workers=0)
    cal, meta = load_weights(out)
    after = evaluate_model(cal, data, workers=0)
    for h in ("vo", "lo"):
        assert after[h]["confusion"] == before[h]["confusion"]  # no prediction changes
        assert abs(after[h]["mean_max_prob"] - res["after"][h]) < 1e-3
    assert meta["provenance"]["temperature"]["values"] == res["temperatures"]


@pytest.mark.slow
def test_calibrate_to_a_target_mean_confidence(tmp_path):
    from learn_data import make_idsia
    from trailnav.deploy.weights import load_weights, save_weights
    from trailnav.learn.calibrate import calibrate_weights
    from trailnav.learn.evaluate import evaluate_model

    data = [make_idsia(tmp_path / "vo", n=3)]
    m = nets.build("trailnet", seed=2)
    apply_temperature(m, {"vo": 0.3})
    src = save_weights(tmp_path / "w.safetensors", m, "trailnet", provenance={})
    res = calibrate_weights(src, data, tmp_path / "c.safetensors", target_confidence=0.7, dtype="float32", workers=0)
    assert set(res["temperatures"]) == {"vo"}  # no lateral labels: the lo head is left alone
    cal, meta = load_weights(tmp_path / "c.safetensors")
    after = evaluate_model(cal, data, workers=0)
    assert abs(after["vo"]["mean_max_prob"] - 0.7) < 0.01
    assert meta["provenance"]["temperature"]["fit"] == "mean winning probability 0.7"


@pytest.mark.slow
def test_calibrate_keeps_or_sets_the_mirror_averaging_flag(tmp_path):
    from learn_data import make_idsia
    from trailnav.deploy.weights import read_header, save_weights
    from trailnav.learn.calibrate import calibrate_weights

    data = [make_idsia(tmp_path / "vo", n=2)]
    m = nets.build("giusti", seed=0)
    plain = save_weights(tmp_path / "p.safetensors", m, "giusti", provenance={})
    flagged = save_weights(tmp_path / "f.safetensors", m, "giusti", provenance={}, inference={"mirror_average": True})
    flag = lambda path: read_header(path)[1].get("inference", {}).get("mirror_average")  # noqa: E731
    calibrate_weights(plain, data, tmp_path / "p1.safetensors", dtype="float32", workers=0)
    calibrate_weights(plain, data, tmp_path / "p2.safetensors", dtype="float32", workers=0, mirror_average=True)
    calibrate_weights(flagged, data, tmp_path / "f1.safetensors", dtype="float32", workers=0)
    calibrate_weights(flagged, data, tmp_path / "f2.safetensors", dtype="float32", workers=0, mirror_average=False)
    assert [flag(tmp_path / f"{n}.safetensors") for n in ("p1", "p2", "f1", "f2")] == [None, True, True, False]


def test_fit_to_another_models_probabilities_recovers_their_temperature():
    # soft targets (an int8 model matched to its float network): no labels, the KL fit finds the ratio
    g = torch.Generator().manual_seed(2)
    logits = torch.randn(1000, 3, generator=g) * 3
    reference = torch.softmax(logits, 1).numpy()
    softened = torch.softmax(logits / 1.5, 1).numpy()  # what quantization noise does to the confidence
    assert abs(fit_temperature(softened, reference) - 1 / 1.5) < 1e-3
    assert abs(fit_temperature(reference, reference) - 1.0) < 1e-3
