"""``trailnav eval``: per-head accuracy, confusion, mean winning-class probability, and a calibration plot.

The folder is scanned like training data; whatever heads it has labels for are reported (IDSIA-layout
orientation data -> "vo", lateral-rig data -> "lo", nine-view data -> both). No balancing: every frame counts.
The result's ``splits`` says where each folder's trails come from (``trailnav.learn.origins``: train, val or
test worlds, or real / video footage), so a number is never quoted without the worlds it was measured on.
The paper found 0.9-0.99 winning-class probability made the drone turn too late; the target is 0.6-0.85.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from .. import nets
from ..cpu import warn_if_bf16_emulated
from ..errors import BadInputError
from . import datasets as D
from . import origins as O
from .breakdown import breakdown as error_breakdown, read_frame_labels
from .loss import HEAD_SLICES, IGNORE


@torch.inference_mode()
def predict(model, samples: Sequence[D.Sample], batch_size: int = 32, workers: int = 2,
            precision: str = "32", progress: bool = False):
    """Run the model over samples -> (probs (N, outputs) float32, vo, lo labels (N,), bad sample indices).
    ``model``: a torch network, or a deployment backend (``trailnav.deploy.backends``: its ``infer`` on the same
    preprocessed frames, e.g. to measure what int8 quantization costs)."""
    backend = None if isinstance(model, torch.nn.Module) else model
    if backend is None:
        model = model.eval()
    loader = torch.utils.data.DataLoader(D.FrameDataset(samples), batch_size=batch_size, shuffle=False,
                                         num_workers=workers, collate_fn=D.collate)
    probs, vo, lo, bad = [], [], [], []
    it = loader
    if progress:
        from tqdm import tqdm

        it = tqdm(loader, desc="eval", unit="batch")
    use_bf16 = precision.startswith("bf16") and backend is None
    if use_bf16:
        warn_if_bf16_emulated("--precision bf16", "--precision 32 is faster here")
    for batch in it:
        bad.extend(batch["bad"].tolist())
        x = batch["image"]
        if x.shape[0] == 0:
            continue
        if backend is not None:
            probs.append(torch.from_numpy(np.asarray(backend.infer(x.numpy()), np.float32)))
        else:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=use_bf16):
                logits = model(x.contiguous(memory_format=torch.channels_last) if use_bf16 else x)
            probs.append(nets.probabilities(logits.float()))
        vo.append(batch["vo"])
        lo.append(batch["lo"])
    if not probs:
        first = f" (first: {samples[bad[0]].path})" if bad and bad[0] < len(samples) else ""
        raise BadInputError(f"none of the {len(samples)} images to evaluate could be read{first}")
    return torch.cat(probs).numpy(), torch.cat(vo).numpy(), torch.cat(lo).numpy(), bad


def head_report(probs: np.ndarray, labels: np.ndarray, bins: int = 10) -> dict:
    """accuracy, confusion (rows = true left/centre/right, columns = predicted), mean_max_prob, n, ECE,
    and the reliability curve (per confidence bin: mean confidence, accuracy, count)."""
    keep = labels != IGNORE
    p, y = probs[keep], labels[keep]
    pred = p.argmax(1)
    conf = p.max(1)
    confusion = np.zeros((3, 3), dtype=int)
    np.add.at(confusion, (y, pred), 1)
    edges = np.linspace(0, 1, bins + 1)
    curve = []
    ece = 0.0
    for lo_, hi in zip(edges[:-1], edges[1:]):
        m = (conf > lo_) & (conf <= hi)
        if m.any():
            acc_b, conf_b = float((pred[m] == y[m]).mean()), float(conf[m].mean())
            ece += m.mean() * abs(acc_b - conf_b)
            curve.append({"conf": round(conf_b, 4), "accuracy": round(acc_b, 4), "n": int(m.sum())})
    return {"accuracy": round(float((pred == y).mean()), 4), "confusion": confusion.tolist(),
            "mean_max_prob": round(float(conf.mean()), 4), "n": int(keep.sum()), "ece": round(float(ece), 4),
            "reliability": curve}


def evaluate_model(model, data: Sequence[str | Path], *, trails: Sequence[str] | None = None,
                   filelist: dict | None = None, batch_size: int = 32, workers: int = 2, precision: str = "32",
                   max_per_class: int | None = None, seed: int = 0, progress: bool = False,
                   breakdown: bool = False, ray: str | None = None, ray_model: dict | None = None) -> dict:
    """Evaluate on folders; returns {"vo": report, "lo": report, "bad_images": k, "splits": {folder: {origin:
    trails}}} for the heads present (origins: ``trailnav.learn.origins``).
    ``breakdown`` adds ``result["breakdown"]``: error rates by the frames' continuous labels (simulator
    datasets; see trailnav.learn.breakdown). ``ray``: a Ray address (``trailnav.cluster``): the frames are
    predicted there in shards (``predict_on_ray``; ``ray_model``: how each task loads the model), the same
    numbers as here."""
    samples = D.scan_many(list(data), trails=trails, filelist=filelist)
    splits = O.data_splits(list(data), trails)
    if max_per_class:
        samples = _subsample(samples, max_per_class, seed)
    outputs = int(getattr(model, "outputs", 6))
    label_table = None
    if breakdown:  # read (and check) every labels.csv before the inference pass, not after it
        label_table = read_frame_labels(list(data))
    if ray is not None:
        probs, vo, lo, bad = predict_on_ray(ray, ray_model or {}, samples, batch_size, precision, progress)
    else:
        probs, vo, lo, bad = predict(model, samples, batch_size, workers, precision, progress)
    result: dict = {}
    for head, labels in (("vo", vo), ("lo", lo)):
        if (labels != IGNORE).any():
            if head == "lo" and outputs < 6:
                continue
            result[head] = head_report(probs[:, HEAD_SLICES[head]], labels)
    if not result:
        raise BadInputError(f"{', '.join(map(str, data))}: no labels this model has a head for")
    result["bad_images"] = len(bad)
    result["splits"] = splits
    if breakdown:
        dropped = set(bad)
        kept = [s for i, s in enumerate(samples) if i not in dropped]
        heads = {h: y for h, y in (("vo", vo), ("lo", lo)) if h in result}
        result["breakdown"] = error_breakdown(kept, probs, heads, list(data), table=label_table)
    return result


SHARD_BATCHES = 16  # batches per Ray task: seconds of work each, so a task's ~15 ms overhead is lost in it


def predict_on_ray(address: str, spec: dict, samples: Sequence[D.Sample], batch_size: int = 32,
                   precision: str = "32", progress: bool = False):
    """``predict`` in Ray tasks of ``SHARD_BATCHES`` batches each, put back in order. A shard starts at a
    multiple of the batch size, so every batch is the one a local run makes and the numbers are the same.
    ``spec``: {"weights": path, "mirror": bool or None, "backend": name or None, "calib": folder or None}."""
    from .. import cluster

    if not spec.get("weights"):
        raise BadInputError("eval --ray needs the weights' path (each task loads the model itself)")
    step = SHARD_BATCHES * batch_size
    shards = [(spec, list(samples[i:i + step]), batch_size, precision, i) for i in range(0, len(samples), step)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(samples), desc="eval (ray)", unit="frame")
    try:
        parts = cluster.run_tasks(address, _predict_shard, shards,
                                  on_done=(lambda r: bar.update(r[4])) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    got = [p for p in parts if p[0] is not None]
    if not got:
        raise BadInputError(f"none of the {len(samples)} images to evaluate could be read")
    bad = [i for p in parts for i in p[3]]
    return (np.concatenate([p[0] for p in got]), np.concatenate([p[1] for p in got]),
            np.concatenate([p[2] for p in got]), bad)


def load_model(weights, mirror: bool | None = None, backend: str | None = None, calib=None,
               threads: int | None = None):
    """The network ``trailnav eval`` scores: torch (mirror-averaged as the weights say, or as ``mirror``), or a
    deployment ``backend`` (``calib``: openvino-int8's frames). Returns (model, whether it mirror-averages)."""
    if backend:
        from ..deploy.backends import create_backend

        net = create_backend(backend, weights, mirror=mirror, calib=calib, threads=threads)
        return net, net.mirror
    from ..deploy.weights import load_for_inference

    net, _ = load_for_inference(weights, mirror)
    return net, isinstance(net, nets.MirrorAveraged)


def _predict_shard(spec: dict, samples: list, batch_size: int, precision: str, start: int):
    """One Ray task of ``predict_on_ray``: (probs, vo, lo, bad indices in the whole list, frames) or Nones when
    none of its images could be read."""
    torch.set_num_threads(1)  # one CPU per task, as Ray counts it
    model, _ = load_model(spec["weights"], spec.get("mirror"), spec.get("backend"), spec.get("calib"), threads=1)
    try:
        probs, vo, lo, bad = predict(model, samples, batch_size, 0, precision)
    except BadInputError:  # every image of this shard unreadable: the others may still be
        return None, None, None, [start + i for i in range(len(samples))], len(samples)
    return probs, vo, lo, [start + i for i in bad], len(samples)


def _subsample(samples, max_per_class: int, seed: int):
    """At most ``max_per_class`` frames per (rig, vo, lo) class, evenly spread (a quicker evaluation)."""
    from collections import defaultdict

    groups = defaultdict(list)
    for s in samples:
        groups[(s.rig, s.key)].append(s)
    out = []
    for k in sorted(groups):
        g = groups[k]
        if len(g) > max_per_class:
            idx = np.linspace(0, len(g) - 1, max_per_class).round().astype(int)
            g = [g[i] for i in idx]
        out.extend(g)
    return out


def calibration_plot(result: dict, path: str | Path, title: str = "") -> Path:
    """Reliability diagram per head: accuracy vs confidence per bin, plus the confidence histogram."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heads = [h for h in ("vo", "lo") if h in result]
    fig, axes = plt.subplots(1, len(heads), figsize=(4.5 * len(heads), 4.2), squeeze=False)
    for ax, head in zip(axes[0], heads):
        r = result[head]
        curve = r["reliability"]
        conf = [c["conf"] for c in curve]
        acc = [c["accuracy"] for c in curve]
        ax.plot([0, 1], [0, 1], "k--", lw=1, label="perfect calibration")
        ax.plot(conf, acc, "o-", label="model")
        ax.axvspan(0.6, 0.85, color="green", alpha=0.08, label="target mean prob 0.6-0.85")
        ax2 = ax.twinx()
        ax2.bar(conf, [c["n"] for c in curve], width=0.05, alpha=0.25, color="grey")
        ax2.set_ylabel("frames")
        ax.set_xlim(0.3, 1.0)
        ax.set_ylim(0.0, 1.02)
        ax.set_xlabel("winning-class probability")
        ax.set_ylabel("accuracy")
        ax.set_title(f"{head}: acc {r['accuracy']:.3f}, mean p {r['mean_max_prob']:.3f}, ECE {r['ece']:.3f}, "
                     f"n {r['n']}", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@torch.inference_mode()
def predict_files(model: torch.nn.Module, paths: Sequence[str | Path]) -> dict[str, list[float]]:
    """Probabilities (redtail's 6-vector order) for image files, preprocessed as redtail's node does."""
    out = {}
    for p in paths:
        x = D.load_network_input(p)
        if x is None:
            raise BadInputError(f"{p}: cannot read image")
        probs = nets.probabilities(model.eval()(torch.from_numpy(x)[None]).float())[0]
        out[Path(p).name] = [round(float(v), 4) for v in probs]
    return out
