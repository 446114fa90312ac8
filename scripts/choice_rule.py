"""Compare TrailNet candidates on the choice sets, frame by frame, as the model card's ship rules do.

    .venv/bin/python scripts/choice_rule.py --model v6=models/trailnet.safetensors \
        --model v12=runs/v12/joint/model.safetensors --out runs/s12/rule12.json

Each model is run (bf16 autocast, as every choice since session 8) on the orientation and lateral choice sets
(default: the 40-world choice2 sets and the 20 hillside zigzags with 4 m hills). It prints and writes, per
model, the pooled and per-set accuracies, and for every later model against the first an exact two-sided
McNemar test on the frames one gets right and the other wrong, and the session-10 ship rule's verdict
(pooled lo >= first + 0.005, pooled vo >= first - 0.01, choice2 lo >= first - 0.005) when the sets are
the defaults. ``--vo-set``/``--lo-set`` (repeatable) name other sets under ``--data-root``, e.g. the fresh
choice3 worlds of the second v13 test (docs/training.md). ``--mirror on|off`` runs every model with or without
test-time mirror averaging (default: as each weights file says; the shipped model says on).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from scipy.stats import binomtest

from trailnav.deploy.weights import load_for_inference
from trailnav.learn import datasets as D
from trailnav.learn import evaluate as E

SETS = {"vo": ["choice2_idsia", "diag_zz_h4_idsia"], "lo": ["choice2_lateral", "diag_zz_h4_lateral"]}


def mcnemar(first_right: np.ndarray, second_right: np.ndarray) -> dict:
    """Exact two-sided binomial test on the discordant frames."""
    only_second = int((~first_right & second_right).sum())
    only_first = int((first_right & ~second_right).sum())
    n = only_second + only_first
    p = float(binomtest(only_second, n, 0.5).pvalue) if n else 1.0
    return {"only_second_right": only_second, "only_first_right": only_first, "p": p}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", required=True, help="NAME=WEIGHTS; the first is the baseline")
    ap.add_argument("--data-root", default="data/sim")
    ap.add_argument("--out", type=Path, help="write the JSON here too")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--vo-set", action="append", help="orientation set(s) instead of the defaults")
    ap.add_argument("--lo-set", action="append", help="lateral set(s) instead of the defaults")
    ap.add_argument("--mirror", choices=("auto", "on", "off"), default="auto",
                    help="test-time mirror averaging for every model (auto: as each file's metadata says; the "
                         "shipped model asks for it, freshly trained weights do not, so compare like with like)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    sets_by_head = {"vo": args.vo_set or SETS["vo"], "lo": args.lo_set or SETS["lo"]}
    models = dict(m.split("=", 1) for m in args.model)
    right: dict[tuple[str, str], np.ndarray] = {}
    for name, path in models.items():
        net, _ = load_for_inference(path, {"auto": None, "on": True, "off": False}[args.mirror])
        for head, sets in sets_by_head.items():
            for d in sets:
                samples = D.scan(Path(args.data_root) / d)
                probs, vo, lo, _ = E.predict(net, samples, precision="bf16", workers=1)
                y, sl = (vo, slice(0, 3)) if head == "vo" else (lo, slice(3, 6))
                right[(name, d)] = probs[:, sl].argmax(1) == y
                print(name, d, round(float(right[(name, d)].mean()), 4), len(y), flush=True)

    def cat(name: str, sets: list[str]) -> np.ndarray:
        return np.concatenate([right[(name, d)] for d in sets])

    pooled = {n: {"vo": float(cat(n, sets_by_head["vo"]).mean()), "lo": float(cat(n, sets_by_head["lo"]).mean()),
                  **{d: float(right[(n, d)].mean()) for s in sets_by_head.values() for d in s}} for n in models}
    base = next(iter(models))
    result = {"pooled": pooled, "baseline": base, "against_baseline": {}}
    for n in list(models)[1:]:
        a, b = pooled[base], pooled[n]
        verdict = {}
        if sets_by_head == SETS:  # the session-10 rule is defined on its own sets only
            verdict["ship_by_session10_rule"] = (b["lo"] >= a["lo"] + 0.005 and b["vo"] >= a["vo"] - 0.01
                                                 and b["choice2_lateral"] >= a["choice2_lateral"] - 0.005)
        result["against_baseline"][n] = {**verdict,
                                         **{h: mcnemar(cat(base, s), cat(n, s)) for h, s in sets_by_head.items()}}
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
