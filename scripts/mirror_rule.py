"""Session 14's rule (b33f319): candidates with and without test-time mirror averaging, and weight averages
("soups"), against a baseline on the choice sets, frame by frame.

    .venv/bin/python scripts/mirror_rule.py --out runs/s14/logits --baseline v13 \
        --model v13=runs/v13/joint/model.safetensors \
        --model soup3=runs/v12/joint/model.safetensors+runs/v13/joint/model.safetensors+runs/v14/joint/model.safetensors

Each model (``PATH`` or ``PATH+PATH+...`` for a uniform weight average) runs once, bf16, on every frame and its
mirror; the plain and mirrored logits (left / right swapped) are saved per set as npz, so that the mirror-averaged
variant costs nothing more. Printed per variant (``NAME`` and ``NAME+mirror``): accuracy per head and the exact
McNemar test against the bare baseline (``scripts/choice_rule.py``'s ``mcnemar``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from trailnav import nets
from trailnav.deploy.weights import load_weights
from trailnav.learn import datasets as D

_spec = importlib.util.spec_from_file_location("choice_rule", Path(__file__).with_name("choice_rule.py"))
choice_rule = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(choice_rule)


def load(spec: str) -> torch.nn.Module:
    paths = spec.split("+")
    net, _ = load_weights(paths[0])
    if len(paths) > 1:
        states = [load_file(p) for p in paths]
        net.load_state_dict({k: sum(s[k].float() for s in states) / len(states) for k in states[0]})
    return net.eval()


def logits(net: torch.nn.Module, root: Path) -> dict:
    loader = torch.utils.data.DataLoader(D.FrameDataset(D.scan(root)), batch_size=32, num_workers=1,
                                         collate_fn=D.collate)
    perm = nets.mirror_permutation(net.outputs)
    plain, mirror, vo, lo = [], [], [], []
    with torch.no_grad():
        for b in loader:
            x = b["image"]
            if not len(x):
                continue
            with torch.autocast("cpu", dtype=torch.bfloat16):
                y = net(torch.cat([x, x.flip(-1)]).contiguous(memory_format=torch.channels_last)).float()
            plain.append(y[:len(x)])
            mirror.append(y[len(x):][:, perm])
            vo.append(b["vo"])
            lo.append(b["lo"])
    return {"plain": torch.cat(plain).numpy(), "mirror": torch.cat(mirror).numpy(),
            "vo": torch.cat(vo).numpy(), "lo": torch.cat(lo).numpy()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", required=True, help="NAME=PATH or NAME=PATH+PATH+...")
    ap.add_argument("--baseline", required=True, help="the NAME whose bare network is the baseline")
    ap.add_argument("--out", type=Path, required=True, help="folder for the npz logits and rule.json")
    ap.add_argument("--data-root", type=Path, default=Path("data/sim"))
    ap.add_argument("--vo-set", default="choice3_idsia", help="'' skips the orientation head")
    ap.add_argument("--lo-set", default="choice3_lateral", help="'' skips the lateral head")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    sets = {head: d for head, d in (("vo", args.vo_set), ("lo", args.lo_set)) if d}
    if not sets:
        raise SystemExit("mirror_rule: give --vo-set or --lo-set")
    models = dict(m.split("=", 1) for m in args.model)
    right = {}
    for name, spec in models.items():
        net = None
        for head, d in sets.items():
            f = args.out / f"{name}__{d}.npz"
            if not f.exists():  # resumable: a finished set is not run again
                net = net or load(spec)
                np.savez(f, **logits(net, args.data_root / d))
                print(name, d, "done", flush=True)
            z = np.load(f)
            sl = slice(0, 3) if head == "vo" else slice(3, 6)
            right[(name, head)] = z["plain"][:, sl].argmax(1) == z[head]
            right[(name + "+mirror", head)] = (z["plain"] + z["mirror"])[:, sl].argmax(1) == z[head]
    result = {}
    for variant in [v for n in models for v in (n, n + "+mirror")]:
        result[variant] = {h: {"accuracy": round(float(right[(variant, h)].mean()), 4),
                               **choice_rule.mcnemar(right[(args.baseline, h)], right[(variant, h)])}
                           for h in sets}
        print(variant, json.dumps(result[variant]), flush=True)
    (args.out / "rule.json").write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
