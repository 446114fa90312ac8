"""Does the lateral rig's walking jitter, as label noise, hold the lateral head back? (session 21 diagnostic)

    .venv/bin/python scripts/label_noise_probe.py --train data/sim/probe_lateral \
        --eval choice8=data/sim/choice8_lateral --eval heldout=data/sim/heldout_lateral \
        --eval heldout=data/sim/heldout6_lateral --out runs/s21/probe.json

A lateral-rig frame's label is its camera (left / centre / right of a bar whose centre walks N(0, 0.12 m) about
the trail centre), so a "centre" frame can lie 0.3 m off the centre line and a "left" one only 0.2 m. With a
perfect read-out of the true offset the best guess for the camera is the nearest nominal offset (borders at
+-0.25 m), which is what the true-offset labels below are.

The shipped trunk's features (frame and left-right mirror, the vector the heads read) are extracted once and
cached; two linear lateral heads are then fitted on exactly the same features with exactly the same optimiser and
seed, one on the camera labels (arm A, the recipe's) and one on the true-offset classes (arm B). Both are judged,
mirror-averaged as shipped, against the **camera** labels (what `trailnav eval` scores) on every --eval set,
with an exact McNemar test of B against A. The shipped head is scored on the same features as a check that the
features are right (it must reproduce `trailnav eval`).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from trailnav.deploy.weights import load_weights
from trailnav.learn import datasets as D


def _script(name: str):
    """A sibling script as a module (scripts/ is not a package), as mirror_rule.py loads choice_rule.py."""
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


choice_rule = _script("choice_rule")  # mcnemar
yaw_confound = _script("yaw_confound")  # frame_labels: class and true offset per frame, in scan order

BORDER_M = 0.25  # half the rig's 0.5 m camera spacing
SWAP = torch.tensor([2, 1, 0])


def true_offset_class(offset_m: np.ndarray) -> np.ndarray:
    """Nearest nominal camera offset: > +0.25 m left (0), < -0.25 m right (2), else centre (1)."""
    return np.where(offset_m > BORDER_M, 0, np.where(offset_m < -BORDER_M, 2, 1))


def labelled_samples(root: Path) -> tuple[list[D.Sample], np.ndarray, np.ndarray]:
    """(samples, camera class, true offset m) of a lateral-rig set, in scan order."""
    cam, offset, _, _ = yaw_confound.frame_labels(root)
    return D.scan(root), cam, offset


class Trunk(torch.nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, x):
        return self.model.features(x)


def openvino_trunk(model, threads: int):
    """The trunk (features() only) compiled by OpenVINO f32, one frame per call (on the 2-core AVX2 EPYC:
    20 img/s at batch 1 with the latency hint, 17 at batch 8, 10 with the throughput hint; torch 9)."""
    return compile_openvino(Trunk(model), threads)


def compile_openvino(module: torch.nn.Module, threads: int):
    """A module taking network input, compiled by OpenVINO f32: batch tensor -> output tensor, one frame per
    call (the fastest way on the 2-core EPYC; see ``openvino_trunk``)."""
    import openvino as ov

    example = torch.zeros(1, 3, 180, 320)
    ov_model = ov.convert_model(module.eval(), example_input=example)
    compiled = ov.Core().compile_model(ov_model, "CPU", {"INFERENCE_PRECISION_HINT": "f32",
                                                         "INFERENCE_NUM_THREADS": threads,
                                                         "PERFORMANCE_HINT": "LATENCY"})
    request = compiled.create_infer_request()

    def run(x: torch.Tensor) -> torch.Tensor:
        xs = x.numpy()
        return torch.from_numpy(np.concatenate([request.infer({0: xs[i:i + 1]})[0].copy() for i in range(len(xs))]))
    return run


@torch.no_grad()
def features(model, samples: list[D.Sample], cache: Path, mirror: bool, batch: int = 32):
    """(frame features, mirror features or None), float16, cached as npz. ``model``: batch -> features."""
    if cache.exists():
        z = np.load(cache)
        if len(z["f"]) == len(samples) and (not mirror or "m" in z):
            return z["f"], (z["m"] if mirror else None)
    f_all, m_all = [], []
    t0 = time.time()
    for i in range(0, len(samples), batch):
        xs = [D.load_network_input(s.path) for s in samples[i:i + batch]]
        if any(x is None for x in xs):
            raise SystemExit(f"unreadable image among {samples[i].path} ..")
        x = torch.from_numpy(np.stack(xs))
        y = model(torch.cat([x, x.flip(-1)]) if mirror else x).numpy().astype(np.float16)
        f_all.append(y[:len(xs)])
        m_all.append(y[len(xs):])
        if (i // batch) % 50 == 0:
            print(f"  {cache.stem}: {i + len(xs)}/{len(samples)} frames, {time.time() - t0:.0f} s", flush=True)
    f = np.concatenate(f_all)
    m = np.concatenate(m_all) if mirror else None
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, f=f, **({"m": m} if mirror else {}))
    return f, m


def fit_head(f: np.ndarray, m: np.ndarray, labels: np.ndarray, init_w: torch.Tensor, init_b: torch.Tensor,
             epochs: int, lr: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A linear 3-way head on frames and their mirrors (labels swapped), the paper's label smoothing, AdamW."""
    x = torch.from_numpy(np.concatenate([f, m]) if m is not None else f)
    y = torch.from_numpy(np.concatenate([labels, 2 - labels]) if m is not None else labels).long()
    w = init_w.clone().requires_grad_(True)
    b = init_b.clone().requires_grad_(True)
    opt = torch.optim.AdamW([w, b], lr=lr, weight_decay=1e-4)
    g = torch.Generator().manual_seed(seed)
    steps = epochs * ((len(x) + 255) // 256)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(epochs):
        for idx in torch.randperm(len(x), generator=g).split(256):
            loss = F.cross_entropy(x[idx].float() @ w.T + b, y[idx], label_smoothing=0.01)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    return w.detach(), b.detach()


def mirror_logits(f: np.ndarray, m: np.ndarray | None, w: torch.Tensor, b: torch.Tensor) -> np.ndarray:
    zf = torch.from_numpy(f).float() @ w.T + b
    if m is None:
        return zf.numpy()
    zm = torch.from_numpy(m).float() @ w.T + b
    return ((zf + zm.index_select(1, SWAP)) / 2).numpy()


def named_sets(specs: list[str]) -> dict[str, list[Path]]:
    """--eval NAME=DIR arguments -> {name: folders}; a name given twice pools its folders."""
    evals: dict[str, list[Path]] = {}
    for spec in specs:
        name, sep, d = spec.partition("=")
        if not sep or not name or not d:
            raise SystemExit(f"--eval {spec!r}: expected NAME=DIR")
        evals.setdefault(name, []).append(Path(d))
    return evals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/trailnet.safetensors")
    ap.add_argument("--train", type=Path, required=True)
    ap.add_argument("--eval", action="append", required=True, help="NAME=DIR (a name may repeat: pooled)")
    ap.add_argument("--cache", type=Path, default=Path("runs/s21/feats"))
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runtime", choices=("openvino", "torch"), default="openvino")
    ap.add_argument("--train-trails", type=int, default=0, help="use only the first N trails (0: all)")
    ap.add_argument("--mirror", action=argparse.BooleanOptionalAction, default=False,
                    help="also the mirror images: flipped training frames, mirror-averaged judging (2x the passes)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    net, _ = load_weights(args.model)
    net.eval()
    shipped_w, shipped_b = net.head_lo.weight.detach().float(), net.head_lo.bias.detach().float()
    model = openvino_trunk(net, args.threads) if args.runtime == "openvino" else net.features

    samples, cam, offset = labelled_samples(args.train)
    if args.train_trails:
        keep = sorted({s.trail for s in samples})[:args.train_trails]
        sel = np.array([s.trail in keep for s in samples])
        samples, cam, offset = [s for s, k in zip(samples, sel) if k], cam[sel], offset[sel]
    tag = f"{args.train.name}-{args.train_trails or 'all'}"
    f, m = features(model, samples, args.cache / f"train__{tag}.npz", args.mirror)
    tclass = true_offset_class(offset)
    print(f"train: {len(samples)} frames; true-offset class differs from the camera label on "
          f"{(tclass != cam).mean():.4f} of them", flush=True)
    # Both arms start from zero, not from the shipped head (which was fitted on camera labels).
    zeros_w, zeros_b = torch.zeros_like(shipped_w), torch.zeros_like(shipped_b)
    heads = {"shipped": (shipped_w, shipped_b)}
    for arm, labels in (("A_camera", cam), ("B_true_offset", tclass)):
        t0 = time.time()
        heads[arm] = fit_head(f, m, labels, zeros_w, zeros_b, args.epochs, args.lr, args.seed)
        print(f"fitted {arm} in {time.time() - t0:.0f} s", flush=True)

    evals = named_sets(args.eval)
    result = {"train": str(args.train), "train_trails": args.train_trails, "mirror": args.mirror,
              "n_train": len(samples), "label_disagreement": float((tclass != cam).mean()),
              "epochs": args.epochs, "lr": args.lr, "seed": args.seed, "sets": {}}
    for name, dirs in evals.items():
        fs, ms, labs = [], [], []
        for d in dirs:
            s, c, _ = labelled_samples(d)
            fe, me = features(model, s, args.cache / f"eval__{d.name}.npz", args.mirror)
            fs.append(fe), ms.append(me), labs.append(c)
        fe, lab = np.concatenate(fs), np.concatenate(labs)
        me = np.concatenate(ms) if args.mirror else None
        right = {k: mirror_logits(fe, me, *wb).argmax(1) == lab for k, wb in heads.items()}
        result["sets"][name] = {"n": int(len(lab)), **{k: float(v.mean()) for k, v in right.items()},
                                "B_vs_A": choice_rule.mcnemar(right["A_camera"], right["B_true_offset"])}
        print(json.dumps({name: result["sets"][name]}), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
