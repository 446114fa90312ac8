"""Is the lateral offset in the shipped trunk's features but not linearly readable? (session 25 diagnostic)

    .venv/bin/python scripts/mlp_readout_probe.py      # needs session 21's cached features, runs/s21/feats

A linear head and MLP heads (16384 -> 512 or 2048 -> 3, ReLU, dropout 0.3) fitted on exactly the same cached
trunk features of the bare frames (scripts/label_noise_probe.py made them: probe_lateral trails 1-100, 12,000
frames), with the same optimiser (AdamW 3e-4, cosine, batch 256, label smoothing 0.01) and seed, judged bare on
camera labels on choice8 (10,800 fresh frames) and the 13 held-out worlds. ~15 minutes on the 2-core EPYC.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from trailnav.learn import datasets as D

FEATS, DATA = Path("runs/s21/feats"), Path("data/sim")


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


yaw_confound = _script("yaw_confound")


def camera_labels(root: Path) -> np.ndarray:
    return yaw_confound.frame_labels(root)[0]  # the camera class of each frame, in scan order


def fit(x, y, evals, kind: str, hidden: int = 512, epochs: int = 8, lr: float = 3e-4, seed: int = 0) -> dict:
    """{eval set: per-frame correctness} of one head fitted on (x, y)."""
    torch.manual_seed(seed)
    mu, sd = x.float().mean(0), x.float().std(0) + 1e-3
    if kind == "linear":
        net = torch.nn.Linear(x.shape[1], 3)
    else:
        net = torch.nn.Sequential(torch.nn.Dropout(0.3), torch.nn.Linear(x.shape[1], hidden), torch.nn.ReLU(),
                                  torch.nn.Dropout(0.3), torch.nn.Linear(hidden, 3))
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, epochs * ((len(x) + 255) // 256))
    g = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        net.train()
        for idx in torch.randperm(len(x), generator=g).split(256):
            loss = F.cross_entropy(net((x[idx].float() - mu) / sd), y[idx], label_smoothing=0.01)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    net.eval()
    right = {}
    with torch.no_grad():
        for name, (f, labels) in evals.items():
            pred = torch.cat([net((torch.from_numpy(f[i:i + 2000]).float() - mu) / sd).argmax(1)
                              for i in range(0, len(f), 2000)]).numpy()
            right[name] = pred == labels
    return right


def main() -> None:
    torch.set_num_threads(1)
    samples = D.scan(DATA / "probe_lateral")
    first = sorted({s.trail for s in samples})[:100]
    keep = np.array([s.trail in first for s in samples])
    y = torch.from_numpy(camera_labels(DATA / "probe_lateral")[keep]).long()
    x = torch.from_numpy(np.load(FEATS / "train__probe_lateral-100.npz")["f"])
    assert len(x) == len(y), (len(x), len(y))
    evals = {
        "choice8": (np.load(FEATS / "eval__choice8_lateral.npz")["f"], camera_labels(DATA / "choice8_lateral")),
        "heldout": (np.concatenate([np.load(FEATS / f"eval__{n}.npz")["f"] for n in ("heldout_lateral",
                                                                                     "heldout6_lateral")]),
                    np.concatenate([camera_labels(DATA / n) for n in ("heldout_lateral", "heldout6_lateral")])),
    }
    arms = {"linear": dict(kind="linear"), "mlp512": dict(kind="mlp"), "mlp512_e16": dict(kind="mlp", epochs=16),
            "mlp2048": dict(kind="mlp", hidden=2048)}
    res = {}
    for name, kw in arms.items():
        t0 = time.time()
        res[name] = fit(x, y, evals, **kw)
        print(name, {k: round(float(v.mean()), 4) for k, v in res[name].items()}, f"{time.time() - t0:.0f} s",
              flush=True)
    for name in list(arms)[1:]:
        for k in evals:
            a, b = res[name][k], res["linear"][k]
            print(f"{name} vs linear on {k}: only it {int((a & ~b).sum())}, only linear {int((~a & b).sum())}")


if __name__ == "__main__":
    main()
