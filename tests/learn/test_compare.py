"""`trailnav model compare`, the comparison the model card's ship rules run: its exact McNemar test by hand,
per-frame counts that agree with the pooled accuracies, mirror logits that are the mirrored frame's (left / right
swapped) in fp32 and, within bf16's precision, in bf16, weight averages, cached logits reused, and one-line
errors for bad input."""

import json

import numpy as np
import pytest
import torch
from learn_data import make_idsia, make_lateral
from typer.testing import CliRunner

from trailnav import nets
from trailnav.cli import app
from trailnav.deploy.weights import save_weights
from trailnav.errors import BadInputError
from trailnav.learn import compare as C
from trailnav.learn import datasets as D

runner = CliRunner()


def _sharp_net(seed=1):
    net = nets.build("trailnet", seed=seed)
    with torch.no_grad():  # sharper heads, so that a frame and its mirror get clearly different answers
        net.head_vo.weight *= 8
        net.head_lo.weight *= 8
    return net.eval()


def _invoke(args):
    r = runner.invoke(app, ["model", "compare", "--threads", "1", *args])
    assert r.exit_code == 0, (r.output, r.exception)
    return json.loads(r.stdout[r.stdout.index("{"):])


def test_mcnemar_is_the_exact_two_sided_binomial_on_discordant_frames():
    first = np.array([True] * 5 + [False] * 8 + [True] * 2)
    second = np.array([True] * 5 + [True] * 8 + [False] * 2)  # 8 only second, 2 only first
    r = C.mcnemar(first, second)
    assert (r["only_second_right"], r["only_first_right"]) == (8, 2)
    assert r["p"] == pytest.approx(2 * (1 + 10 + 45) / 2 ** 10)  # 2 * P(X <= 2), X ~ Bin(10, 1/2)
    assert C.mcnemar(second, first)["p"] == r["p"]
    assert C.mcnemar(first, first)["p"] == 1.0  # no discordant frame


@pytest.mark.slow
def test_named_sets_report_counts_consistent_with_accuracy_and_no_ship_rule_verdict(tmp_path):
    make_idsia(tmp_path / "data" / "tiny_idsia", trails=("001",), n=4)
    make_lateral(tmp_path / "data" / "tiny_lateral", n=4)
    a = save_weights(tmp_path / "a.safetensors", nets.build("trailnet", seed=1), "trailnet", provenance={})
    b = save_weights(tmp_path / "b.safetensors", nets.build("trailnet", seed=2), "trailnet", provenance={})
    out = tmp_path / "rule.json"
    res = _invoke(["--model", f"A={a}", "--model", f"B={b}", "--data-root", str(tmp_path / "data"),
                   "--vo-set", "tiny_idsia", "--lo-set", "tiny_lateral", "--out", str(out), "--precision", "32"])
    assert json.loads(out.read_text()) == res
    assert res["baseline"] == "A"  # files without metadata run bare under --mirror auto
    vs = res["against_baseline"]["B"]
    assert "ship_by_rule" not in vs  # that rule is defined on the default sets only
    for head in ("vo", "lo"):
        diff = (res["variants"]["B"][head] - res["variants"]["A"][head]) * 12
        assert vs[head]["only_second_right"] - vs[head]["only_first_right"] == pytest.approx(diff)
        assert 0.0 < vs[head]["p"] <= 1.0


@pytest.mark.slow
def test_the_default_sets_get_the_ship_rule_verdict_and_a_copy_of_the_baseline_does_not_ship(tmp_path):
    for name in ("choice2_idsia", "diag_zz_h4_idsia"):
        make_idsia(tmp_path / name, trails=("001",), n=1)
    for name in ("choice2_lateral", "diag_zz_h4_lateral"):
        make_lateral(tmp_path / name, n=1)
    a = save_weights(tmp_path / "a.safetensors", nets.build("trailnet", seed=1), "trailnet", provenance={})
    res = _invoke(["--model", f"A={a}", "--model", f"B={a}", "--data-root", str(tmp_path), "--precision", "32"])
    assert res["sets"] == {h: list(s) for h, s in C.DEFAULT_SETS.items()}
    assert res["against_baseline"]["B"]["ship_by_rule"] is False  # no gain: lo must gain 0.5 point


@pytest.mark.slow
def test_mirror_logits_soups_accuracies_and_cached_logits(tmp_path):
    make_idsia(tmp_path / "data" / "tiny_idsia", trails=("001",), n=4)
    make_lateral(tmp_path / "data" / "tiny_lateral", n=4)
    net = _sharp_net()
    a = save_weights(tmp_path / "a.safetensors", net, "trailnet", provenance={})
    logits = tmp_path / "logits"
    args = ["--model", f"A={a}", "--model", f"AA={a}+{a}", "--baseline", "A+mirror", "--mirror", "both",
            "--precision", "32", "--data-root", str(tmp_path / "data"), "--vo-set", "tiny_idsia",
            "--lo-set", "tiny_lateral", "--logits", str(logits)]
    res = _invoke(args)
    z = np.load(logits / "A__tiny_lateral.npz")
    x = D.collate([D.FrameDataset(D.scan(tmp_path / "data" / "tiny_lateral"))[i] for i in range(12)])["image"]
    with torch.no_grad():
        mirrored = net(x.flip(-1)).numpy()
    perm = nets.mirror_permutation(6)
    # fp32 in a batch of 2N against a batch of N: the same sums in another blocking, so float32 rounding only.
    np.testing.assert_allclose(z["mirror"], mirrored[:, perm], rtol=0, atol=1e-4 * np.abs(mirrored).max())
    assert np.abs(z["mirror"] - z["plain"]).max() > 0.5  # and a frame and its mirror do differ
    assert np.allclose(np.load(logits / "AA__tiny_lateral.npz")["plain"], z["plain"], atol=1e-5)  # mean of a file and itself
    assert res["variants"]["A+mirror"]["lo"] == pytest.approx(
        float(((z["plain"] + z["mirror"])[:, 3:].argmax(1) == z["lo"]).mean()))
    assert set(res["variants"]) == {"A", "A+mirror", "AA", "AA+mirror"} and "A+mirror" not in res["against_baseline"]
    assert res["against_baseline"]["AA+mirror"]["lo"]["p"] == 1.0  # the same network as the baseline
    stamp = (logits / "A__tiny_lateral.npz").stat().st_mtime_ns
    assert _invoke(args) == res
    assert (logits / "A__tiny_lateral.npz").stat().st_mtime_ns == stamp  # read back, not run again
    # Cached logits under a name are of that name's weights: another file under the same name is refused.
    b = save_weights(tmp_path / "b.safetensors", nets.build("trailnet", seed=2), "trailnet", provenance={})
    r = runner.invoke(app, ["model", "compare", "--model", f"A={b}", "--precision", "32", "--data-root",
                            str(tmp_path / "data"), "--lo-set", "tiny_lateral", "--vo-set", "", "--logits",
                            str(logits)])
    assert isinstance(r.exception, BadInputError) and "not of" in str(r.exception)


@pytest.mark.slow
def test_bf16_logits_are_the_fp32_ones_within_bf16_precision(tmp_path):
    """bf16 keeps 8 significant bits, so every rounding of a weight or an activation is off by at most
    u = 2**-8 of its size. Through the network these errors partly cancel; the logits moved by ~2u of the
    largest logit here, on an AVX2 CPU (emulated bf16) and an AVX-512 one alike (0.12 at |z| ~ 15). The bound,
    4u of the largest logit, leaves a factor two for other kernels; a wrong mirror (no left / right swap, or the
    frame itself instead of its mirror) moves the logits by the gap between classes, checked to exceed it."""
    root = make_lateral(tmp_path / "tiny_lateral", n=2)
    net = _sharp_net()
    bf16 = C.set_logits(net, root, "bf16", workers=0)
    fp32 = C.set_logits(net, root, "32", workers=0)
    tol = 4 * 2.0 ** -8 * np.abs(fp32["plain"]).max()
    for k in ("plain", "mirror"):
        assert np.abs(bf16[k] - fp32[k]).max() <= tol, (k, np.abs(bf16[k] - fp32[k]).max(), tol)
    perm = nets.mirror_permutation(6)
    assert np.abs(bf16["mirror"] - fp32["mirror"][:, perm]).max() > 2 * tol  # a missed swap is caught
    assert np.abs(bf16["mirror"] - fp32["plain"][:, perm]).max() > 2 * tol  # a missed flip is caught
    assert np.array_equal(bf16["lo"], fp32["lo"])


@pytest.mark.slow
def test_an_empty_set_name_skips_that_head(tmp_path):
    make_lateral(tmp_path / "data" / "tiny_lateral", n=4)
    a = save_weights(tmp_path / "a.safetensors", nets.build("trailnet", seed=1), "trailnet", provenance={},
                     inference={"mirror_average": True})
    logits = tmp_path / "logits"
    res = _invoke(["--model", f"A={a}", "--vo-set", "", "--lo-set", "tiny_lateral", "--precision", "32",
                   "--data-root", str(tmp_path / "data"), "--logits", str(logits)])
    assert sorted(p.name for p in logits.glob("*.npz")) == ["A__tiny_lateral.npz"]
    assert res["baseline"] == "A+mirror"  # as the file asks
    assert set(res["variants"]["A+mirror"]) == {"lo", "sets"} and res["sets"] == {"lo": ["tiny_lateral"]}


@pytest.mark.parametrize("args, says", [
    (["--model", "A"], "NAME=WEIGHTS"),
    (["--model", "A=x.safetensors", "--model", "A=y.safetensors"], "twice"),
    (["--model", "A=WEIGHTS", "--lo-set", "missing", "--vo-set", ""], "no such set"),
    (["--model", "A=WEIGHTS", "--lo-set", "tiny_lateral", "--vo-set", "", "--baseline", "B"], "not one of"),
    (["--model", "A=WEIGHTS", "--lo-set", "tiny_lateral", "--vo-set", "", "--mirror", "maybe"], "--mirror"),
    (["--model", "A=WEIGHTS", "--lo-set", "", "--vo-set", ""], "no set"),
    (["--model", "A=WEIGHTS", "--lo-set", "tiny_lateral", "--vo-set", ""], "no lo head"),  # giusti: 3 outputs
])
def test_bad_input_is_one_clear_error(tmp_path, args, says):
    make_lateral(tmp_path / "data" / "tiny_lateral", n=1)
    a = save_weights(tmp_path / "a.safetensors", nets.build("giusti", seed=1), "giusti", provenance={})
    args = [f"A={a}" if s == "A=WEIGHTS" else s for s in args]
    r = runner.invoke(app, ["model", "compare", "--data-root", str(tmp_path / "data"), "--precision", "32", *args])
    assert isinstance(r.exception, BadInputError) and says in str(r.exception), (r.output, r.exception)
