"""``trailnav model compare``: candidates against a baseline on the choice sets, frame by frame.

This is the computation the model card's ship rules name: every candidate runs once on every frame of the
orientation and lateral choice sets (never the held-out sets) and on its left-right mirror, and each *variant*
is scored on the same frames: ``NAME`` is the bare network, ``NAME+mirror`` the mirror-averaged one (the
mirror's logits with left and right swapped, added to the frame's), as the shipped model runs. Every later
variant gets an exact two-sided McNemar test against the baseline on the frames one gets right and the other
wrong; on the default sets also the ship rule's verdict (``ship_by_rule``: pooled lo >= baseline + 0.005, pooled
vo >= baseline - 0.01, choice2 lo >= baseline - 0.005). The rule is written for those sets (it names
choice2_lateral), so other sets get no verdict, only the McNemar tests.

A candidate is a weights file or ``PATH+PATH+...``, the uniform average of several files of one architecture (a
weight "soup"). With ``logits_dir`` the plain and mirrored logits are kept per model and set
(``NAME__SET.npz``: ``plain``, ``mirror``, ``vo``, ``lo``), so a rerun, or another baseline, costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from .. import nets
from ..cpu import warn_if_bf16_emulated
from ..errors import BadInputError
from . import datasets as D
from .evaluate import HEAD_SLICES

DEFAULT_SETS = {"vo": ("choice2_idsia", "diag_zz_h4_idsia"), "lo": ("choice2_lateral", "diag_zz_h4_lateral")}
MIRROR_MODES = ("auto", "on", "off", "both")
PRECISIONS = ("bf16", "32")


def mcnemar(first_right: np.ndarray, second_right: np.ndarray) -> dict:
    """Exact two-sided binomial test on the discordant frames (p = 1 when there are none)."""
    from scipy.stats import binomtest

    only_second = int((~first_right & second_right).sum())
    only_first = int((first_right & ~second_right).sum())
    n = only_second + only_first
    p = float(binomtest(only_second, n, 0.5).pvalue) if n else 1.0
    return {"only_second_right": only_second, "only_first_right": only_first, "p": p}


def parse_models(specs: Sequence[str]) -> dict[str, str]:
    """``NAME=PATH[+PATH...]`` strings -> {name: spec}, in order; one-line errors for a malformed or repeated
    name."""
    models: dict[str, str] = {}
    for text in specs:
        name, sep, spec = text.partition("=")
        name, spec = name.strip(), spec.strip()
        if not sep or not name or not spec:
            raise BadInputError(f"--model {text!r}: expected NAME=WEIGHTS or NAME=WEIGHTS+WEIGHTS+...")
        if "+" in name or "/" in name:
            raise BadInputError(f"--model {text!r}: a name may not hold '+' or '/' (it names variants and files)")
        if name in models:
            raise BadInputError(f"--model {name!r} is given twice")
        models[name] = spec
    if not models:
        raise BadInputError("give at least one --model NAME=WEIGHTS")
    return models


def load_candidate(spec: str) -> tuple[torch.nn.Module, dict]:
    """A weights file, or the uniform average of ``PATH+PATH+...`` (all of one architecture) -> (bare network,
    the first file's metadata)."""
    from ..deploy.weights import load_weights

    paths = [p for p in spec.split("+") if p]
    net, meta = load_weights(paths[0])
    if len(paths) > 1:
        states = [net.state_dict()]
        for p in paths[1:]:
            other, other_meta = load_weights(p)
            if other_meta.get("arch") != meta.get("arch") or other.state_dict().keys() != states[0].keys():
                raise BadInputError(f"{spec}: cannot average {meta.get('arch')} and {other_meta.get('arch')} weights")
            states.append(other.state_dict())
        net.load_state_dict({k: sum(s[k].float() for s in states) / len(states) for k in states[0]})
    return net.eval(), meta


@torch.inference_mode()
def set_logits(net: torch.nn.Module, root: Path, precision: str = "bf16", batch_size: int = 32,
               workers: int = 1) -> dict[str, np.ndarray]:
    """The bare network on every readable frame of ``root`` (``datasets.scan`` order) and on its mirror image, in
    one batch of 2N -> {plain, mirror (columns in the frame's order: left and right swapped back), vo, lo}."""
    loader = torch.utils.data.DataLoader(D.FrameDataset(D.scan(root)), batch_size=batch_size, num_workers=workers,
                                         collate_fn=D.collate)
    perm = nets.mirror_permutation(net.outputs)
    bf16 = precision == "bf16"
    plain, mirror, vo, lo = [], [], [], []
    for b in loader:
        x = b["image"]
        if not len(x):
            continue
        both = torch.cat([x, x.flip(-1)])
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            y = net(both.contiguous(memory_format=torch.channels_last) if bf16 else both).float()
        plain.append(y[:len(x)])
        mirror.append(y[len(x):][:, perm])
        vo.append(b["vo"])
        lo.append(b["lo"])
    if not plain:
        raise BadInputError(f"{root}: no readable frames")
    return {"plain": torch.cat(plain).numpy(), "mirror": torch.cat(mirror).numpy(),
            "vo": torch.cat(vo).numpy(), "lo": torch.cat(lo).numpy()}


def _cached_logits(name: str, spec: str, root: Path, precision: str, logits_dir: Path | None,
                   get_net: Callable[[], torch.nn.Module]) -> dict[str, np.ndarray]:
    f = logits_dir / f"{name}__{root.name}.npz" if logits_dir is not None else None
    if f is not None and f.exists():
        z = dict(np.load(f))
        made = (str(z.pop("spec", "")), str(z.pop("precision", "")))
        if made != (spec, precision):
            raise BadInputError(f"{f}: holds the logits of {made[0]} ({made[1]}), not of {spec} ({precision}); "
                                f"give another --logits folder or another name")
        return z
    z = set_logits(get_net(), root, precision)
    if f is not None:
        f.parent.mkdir(parents=True, exist_ok=True)
        tmp = f.with_name(f.name + ".part.npz")
        np.savez(tmp, spec=spec, precision=precision, **z)
        tmp.replace(f)  # a run killed mid-write leaves no half file that a rerun would trust
    return z


def compare(models: Mapping[str, str], data_root: str | Path = "data/sim",
            sets: Mapping[str, Sequence[str]] | None = None, *, mirror: str = "auto", baseline: str | None = None,
            precision: str = "bf16", logits_dir: str | Path | None = None,
            log: Callable[[str], None] | None = None) -> dict:
    """Score every variant of ``models`` ({name: PATH or PATH+PATH...}) on ``sets`` ({"vo": [...], "lo": [...]},
    folders under ``data_root``; an empty list or an empty name skips a head) -> the result (JSON-ready).

    ``mirror``: ``auto`` one variant per model, as its file's metadata asks (the shipped model: ``NAME+mirror``);
    ``on`` / ``off`` every model mirror-averaged / bare; ``both`` both variants of every model. ``baseline``: a
    variant name (default: the first model's first variant)."""
    from ..deploy.weights import mirror_average_of, read_header

    if mirror not in MIRROR_MODES:
        raise BadInputError(f"--mirror {mirror!r}: expected one of {', '.join(MIRROR_MODES)}")
    if precision not in PRECISIONS:
        raise BadInputError(f"--precision {precision!r}: expected one of {', '.join(PRECISIONS)}")
    sets = DEFAULT_SETS if sets is None else sets
    sets_by_head = {h: [d for d in sets.get(h) or () if d] for h in HEAD_SLICES}
    sets_by_head = {h: s for h, s in sets_by_head.items() if s}
    if not sets_by_head:
        raise BadInputError("no set to measure on: give --vo-set or --lo-set")
    root = Path(data_root)
    for d in (d for s in sets_by_head.values() for d in s):
        if not (root / d).is_dir():
            raise BadInputError(f"{root / d}: no such set (render it with `trailnav sim dataset`, or give "
                                f"--data-root)")
    if precision == "bf16":
        warn_if_bf16_emulated("model compare --precision bf16", "--precision 32 is faster here")
    log = log or (lambda _line: None)
    logits_dir = Path(logits_dir) if logits_dir is not None else None

    variants: list[tuple[str, str, bool]] = []  # (variant, model, mirror-averaged)
    for name, spec in models.items():
        if mirror == "auto":
            _, meta = read_header(spec.split("+")[0])
            on = (mirror_average_of(meta),)
        else:
            on = {"on": (True,), "off": (False,), "both": (False, True)}[mirror]
        variants += [(name + "+mirror" if m else name, name, m) for m in on]
    names = [v for v, _, _ in variants]
    base = baseline if baseline is not None else names[0]
    if base not in names:
        raise BadInputError(f"--baseline {base!r} is not one of the variants measured: {', '.join(names)}")

    right: dict[tuple[str, str], np.ndarray] = {}
    for name, spec in models.items():
        net = None

        def get_net():
            nonlocal net
            if net is None:
                net = load_candidate(spec)[0]
            return net

        for head, head_sets in sets_by_head.items():
            for d in head_sets:
                z = _cached_logits(name, spec, root / d, precision, logits_dir, get_net)
                sl = HEAD_SLICES[head]
                if z["plain"].shape[1] < sl.stop:
                    raise BadInputError(f"--model {name}: a {z['plain'].shape[1]}-output network has no {head} "
                                        f"head; leave out the {head} sets (--{head}-set '' skips them)")
                for variant, model, m in variants:
                    if model == name:
                        logits = z["plain"] + z["mirror"] if m else z["plain"]
                        right[(variant, d)] = logits[:, sl].argmax(1) == z[head]
                        log(f"{variant} {d} {float(right[(variant, d)].mean()):.4f} {len(z[head])}")

    def pooled(variant: str, head: str) -> np.ndarray:
        return np.concatenate([right[(variant, d)] for d in sets_by_head[head]])

    scores = {v: {**{h: float(pooled(v, h).mean()) for h in sets_by_head},
                  "sets": {d: float(right[(v, d)].mean()) for s in sets_by_head.values() for d in s}}
              for v in names}
    against = {}
    default_sets = {h: list(s) for h, s in sets_by_head.items()} == {h: list(s) for h, s in DEFAULT_SETS.items()}
    for v in names:
        if v == base:
            continue
        entry = {}
        for h in sets_by_head:
            a, b = pooled(base, h), pooled(v, h)
            if len(a) != len(b):  # the same folders always give the same frames; a changed folder does not
                raise BadInputError(f"{v} and {base} were scored on different frames of the {h} sets "
                                    f"({len(b)} against {len(a)}): a set changed between runs, or cached logits "
                                    f"are of another set of that name")
            entry[h] = mcnemar(a, b)
        if default_sets:  # the ship rule is defined on the default sets only
            a, b = scores[base], scores[v]
            entry["ship_by_rule"] = bool(
                b["lo"] >= a["lo"] + 0.005 and b["vo"] >= a["vo"] - 0.01
                and b["sets"]["choice2_lateral"] >= a["sets"]["choice2_lateral"] - 0.005)
        against[v] = entry
    return {"baseline": base, "precision": precision, "mirror": mirror, "models": dict(models),
            "sets": sets_by_head, "variants": scores, "against_baseline": against}
