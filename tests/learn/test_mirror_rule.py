"""scripts/mirror_rule.py: saved mirror logits are the mirrored frame's (left / right swapped), a soup of a file
with itself is that file, the printed accuracies are the saved logits', and a finished set is not run again."""

import json
import sys

import numpy as np
import torch
from learn_data import make_idsia, make_lateral


def test_logits_soups_accuracies_and_resume(mirror_rule, tmp_path, monkeypatch):
    from trailnav import nets
    from trailnav.deploy.weights import save_weights
    from trailnav.learn import datasets as D

    make_idsia(tmp_path / "data" / "tiny_idsia", trails=("001",), n=4)
    make_lateral(tmp_path / "data" / "tiny_lateral", n=4)
    net = nets.build("trailnet", seed=1)
    with torch.no_grad():  # sharper heads, so that a frame and its mirror get clearly different answers
        net.head_vo.weight *= 8
        net.head_lo.weight *= 8
    a = save_weights(tmp_path / "a.safetensors", net, "trailnet", provenance={})
    out = tmp_path / "logits"
    argv = ["mirror_rule.py", "--model", f"A={a}", "--model", f"AA={a}+{a}", "--baseline", "A+mirror",
            "--data-root", str(tmp_path / "data"), "--vo-set", "tiny_idsia", "--lo-set", "tiny_lateral",
            "--threads", "1", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    mirror_rule.main()
    z = np.load(out / "A__tiny_lateral.npz")
    x = D.collate([D.FrameDataset(D.scan(tmp_path / "data" / "tiny_lateral"))[i] for i in range(2)])["image"]
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        mirrored = net.eval()(x.flip(-1)).float().numpy()[:, nets.mirror_permutation(6)]
    assert np.abs(z["mirror"][:2] - mirrored).max() < 0.1 and np.abs(z["mirror"] - z["plain"]).max() > 0.5
    assert np.array_equal(np.load(out / "AA__tiny_lateral.npz")["plain"], z["plain"])  # mean of a file and itself
    res = json.loads((out / "rule.json").read_text())
    assert res["A+mirror"]["lo"]["accuracy"] == round(float(((z["plain"] + z["mirror"])[:, 3:].argmax(1)
                                                              == z["lo"]).mean()), 4)
    assert res["A+mirror"]["lo"]["p"] == 1.0  # the baseline against itself
    stamp = (out / "A__tiny_lateral.npz").stat().st_mtime_ns
    mirror_rule.main()
    assert (out / "A__tiny_lateral.npz").stat().st_mtime_ns == stamp


def test_an_empty_set_name_skips_that_head(mirror_rule, tmp_path, monkeypatch):
    from trailnav import nets
    from trailnav.deploy.weights import save_weights

    make_lateral(tmp_path / "data" / "tiny_lateral", n=4)
    a = save_weights(tmp_path / "a.safetensors", nets.build("trailnet", seed=1), "trailnet", provenance={})
    out = tmp_path / "logits"
    monkeypatch.setattr(sys, "argv", ["mirror_rule.py", "--model", f"A={a}", "--baseline", "A", "--vo-set", "",
                                      "--lo-set", "tiny_lateral", "--data-root", str(tmp_path / "data"),
                                      "--threads", "1", "--out", str(out)])
    mirror_rule.main()
    assert sorted(p.name for p in out.glob("*.npz")) == ["A__tiny_lateral.npz"]
    assert set(json.loads((out / "rule.json").read_text())["A+mirror"]) == {"lo"}
