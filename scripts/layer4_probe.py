"""Can re-tuning the trunk's last stage for the lateral head alone lower its error? (session 22 diagnostic)

    .venv/bin/python scripts/layer4_probe.py --train data/sim/probe_lateral --train-trails 150 \
        --eval choice8=data/sim/choice8_lateral --eval heldout=data/sim/heldout_lateral \
        --eval heldout=data/sim/heldout6_lateral --out runs/s22/layer4.json

A linear lateral head refitted on the shipped trunk's features does no better than the shipped one (sessions 6,
16, 21), so the features limit it. This asks whether the last stage's features do: the shipped network's maps
after ``layer3`` are computed once (OpenVINO f32) and cached, then two arms are fine-tuned on them with the same
data, loss (the paper's, lateral head), optimiser, schedule and seed:

- ``L4``: a copy of ``layer4`` and ``head_lo``, both trained (the orientation head would read the old layer4:
  this is a diagnostic of capacity, not a deployable network);
- ``H``: ``head_lo`` alone on the frozen ``layer4`` (the control: what refitting the head on this data gives).

Both are judged bare (no mirror averaging) on camera labels, with an exact McNemar test of L4 against H, and the
shipped head is scored on the same maps as a check that they are right (it must give `trailnav eval --no-mirror`).
No augmentation: the cached maps are of the frames as rendered.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from trailnav.deploy.weights import load_weights
from trailnav.learn import datasets as D
from trailnav.learn.loss import LossConfig, head_loss

sys.path.insert(0, str(Path(__file__).resolve().parent))  # scripts/ is not a package
import label_noise_probe as lnp  # noqa: E402  (compile_openvino, named_sets; its choice_rule.mcnemar)


class Stem(torch.nn.Module):
    """The shipped network up to and including layer3."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        n = self.net
        x = n.maxpool(n.act1(n.bn1(n.conv1(n.input_norm(x)))))
        return n.layer3(n.layer2(n.layer1(x)))


class Top(torch.nn.Module):
    """layer4, the deploy average pool and a lateral head: the part the arms tune."""

    def __init__(self, net):
        super().__init__()
        self.layer4 = copy.deepcopy(net.layer4)
        self.avgpool = copy.deepcopy(net.avgpool)
        self.head = copy.deepcopy(net.head_lo)

    def forward(self, maps):
        return self.head(torch.flatten(self.avgpool(self.layer4(maps)), 1))


def openvino_stem(net, threads: int):
    """One network input (3, 180, 320) -> its layer3 maps, by OpenVINO f32."""
    run = lnp.compile_openvino(Stem(net), threads)
    return lambda x: run(torch.from_numpy(x[None]))[0].numpy()


def cached_maps(stem, samples: list[D.Sample], cache: Path) -> np.ndarray:
    """layer3 maps (N, 256, 11, 20) float16, cached as .npy (memory-mapped when read back)."""
    if cache.exists():
        maps = np.load(cache, mmap_mode="r")
        if len(maps) == len(samples):
            return maps
    cache.parent.mkdir(parents=True, exist_ok=True)
    out = None
    t0 = time.time()
    for i, s in enumerate(samples):
        x = D.load_network_input(s.path)
        if x is None:
            raise SystemExit(f"unreadable image {s.path}")
        y = stem(x)
        if out is None:  # the maps' shape comes from the first frame
            out = np.lib.format.open_memmap(cache.with_suffix(".part.npy"), mode="w+", dtype=np.float16,
                                            shape=(len(samples), *y.shape))
        out[i] = y
        if i % 2000 == 0:
            print(f"  {cache.stem}: {i}/{len(samples)} frames, {time.time() - t0:.0f} s", flush=True)
    out.flush()
    del out
    cache.with_suffix(".part.npy").rename(cache)
    return np.load(cache, mmap_mode="r")


def train_arm(top: Top, maps: np.ndarray, labels: np.ndarray, tune_layer4: bool, epochs: int, lr: float,
              batch: int, seed: int, loss_cfg=LossConfig().lo) -> Top:
    """AdamW with a cosine schedule on the paper's lateral loss; layer4 frozen unless ``tune_layer4``."""
    top = copy.deepcopy(top)
    for p in top.layer4.parameters():
        p.requires_grad_(tune_layer4)
    params = [p for p in top.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)
    per_epoch = len(labels) // batch  # whole batches only
    steps = epochs * per_epoch
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(steps, 1))
    g = torch.Generator().manual_seed(seed)
    y_all = torch.from_numpy(labels).long()
    top.train()
    t0, k = time.time(), 0
    for _ in range(epochs):
        for idx in torch.randperm(len(labels), generator=g)[:per_epoch * batch].split(batch):
            idx_sorted = np.sort(idx.numpy())
            x = torch.from_numpy(np.asarray(maps[idx_sorted], dtype=np.float32))
            loss = head_loss(top(x), y_all[idx_sorted], loss_cfg)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            k += 1
            if k % 100 == 0:
                print(f"  {'L4' if tune_layer4 else 'H'}: step {k}/{steps}, loss {loss.item():.4f}, "
                      f"{time.time() - t0:.0f} s", flush=True)
    return top.eval()


@torch.no_grad()
def predict(top: Top, maps: np.ndarray, batch: int = 64) -> np.ndarray:
    out = []
    for i in range(0, len(maps), batch):
        out.append(top(torch.from_numpy(np.asarray(maps[i:i + batch], dtype=np.float32))).argmax(1).numpy())
    return np.concatenate(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/trailnet.safetensors")
    ap.add_argument("--train", type=Path, required=True)
    ap.add_argument("--train-trails", type=int, default=0, help="use only the first N trails (0: all)")
    ap.add_argument("--eval", action="append", required=True, help="NAME=DIR (a name may repeat: pooled)")
    ap.add_argument("--cache", type=Path, default=Path("runs/s22/maps"))
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    net, _ = load_weights(args.model)
    net.eval()
    stem = openvino_stem(net, args.threads)

    samples = D.scan(args.train)
    if args.train_trails:
        keep = set(sorted({s.trail for s in samples})[:args.train_trails])
        samples = [s for s in samples if s.trail in keep]
    maps = cached_maps(stem, samples, args.cache / f"train__{args.train.name}-{args.train_trails or 'all'}.npy")
    labels = np.array([s.lo for s in samples])
    shipped = Top(net)
    arms = {"shipped": shipped}
    for name, tune in (("H", False), ("L4", True)):
        t0 = time.time()
        arms[name] = train_arm(shipped, maps, labels, tune, args.epochs, args.lr, args.batch, args.seed)
        print(f"trained {name} in {time.time() - t0:.0f} s", flush=True)

    evals = lnp.named_sets(args.eval)
    result = {"train": str(args.train), "train_trails": args.train_trails, "n_train": len(samples),
              "epochs": args.epochs, "lr": args.lr, "batch": args.batch, "seed": args.seed, "sets": {}}
    for name, dirs in evals.items():
        right = {k: [] for k in arms}
        for d in dirs:
            s = D.scan(d)
            m = cached_maps(stem, s, args.cache / f"eval__{d.name}.npy")
            lab = np.array([x.lo for x in s])
            for k, top in arms.items():
                right[k].append(predict(top, m) == lab)
        right = {k: np.concatenate(v) for k, v in right.items()}
        result["sets"][name] = {"n": int(len(right["H"])), **{k: float(v.mean()) for k, v in right.items()},
                                "L4_vs_H": lnp.choice_rule.mcnemar(right["H"], right["L4"])}
        print(json.dumps({name: result["sets"][name]}), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
