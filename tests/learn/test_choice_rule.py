"""scripts/choice_rule.py, the comparison the model card's ship rules run: its exact McNemar test by hand, and a
run on tiny datasets whose per-frame counts must agree with the pooled accuracies it reports."""

import json
import sys

import numpy as np
import pytest
from learn_data import make_idsia, make_lateral


def test_mcnemar_is_the_exact_two_sided_binomial_on_discordant_frames(choice_rule):
    first = np.array([True] * 5 + [False] * 8 + [True] * 2)
    second = np.array([True] * 5 + [True] * 8 + [False] * 2)  # 8 only second, 2 only first
    r = choice_rule.mcnemar(first, second)
    assert (r["only_second_right"], r["only_first_right"]) == (8, 2)
    assert r["p"] == pytest.approx(2 * (1 + 10 + 45) / 2 ** 10)  # 2 * P(X <= 2), X ~ Bin(10, 1/2)
    assert choice_rule.mcnemar(second, first)["p"] == r["p"]
    assert choice_rule.mcnemar(first, first)["p"] == 1.0  # no discordant frame


def test_named_sets_report_counts_consistent_with_accuracy_and_no_session10_verdict(choice_rule, tmp_path,
                                                                                    monkeypatch):
    from trailnav import nets
    from trailnav.deploy.weights import save_weights

    make_idsia(tmp_path / "data" / "tiny_idsia", trails=("001",), n=4)
    make_lateral(tmp_path / "data" / "tiny_lateral", n=4)
    a = save_weights(tmp_path / "a.safetensors", nets.build("trailnet", seed=1), "trailnet", provenance={})
    b = save_weights(tmp_path / "b.safetensors", nets.build("trailnet", seed=2), "trailnet", provenance={})
    out = tmp_path / "rule.json"
    monkeypatch.setattr(sys, "argv", ["choice_rule.py", "--model", f"A={a}", "--model", f"B={b}", "--data-root",
                                      str(tmp_path / "data"), "--vo-set", "tiny_idsia", "--lo-set", "tiny_lateral",
                                      "--threads", "1", "--out", str(out)])
    choice_rule.main()
    res = json.loads(out.read_text())
    assert res["baseline"] == "A"
    vs = res["against_baseline"]["B"]
    assert "ship_by_session10_rule" not in vs  # that rule is defined on its own sets only
    for head, n in (("vo", 12), ("lo", 12)):
        diff = (res["pooled"]["B"][head] - res["pooled"]["A"][head]) * n
        assert vs[head]["only_second_right"] - vs[head]["only_first_right"] == pytest.approx(diff)
        assert 0.0 < vs[head]["p"] <= 1.0
